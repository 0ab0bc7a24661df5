"""Property tests (hypothesis): the move rule and the environment on random small maps."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from gridnav_env import GridMap, GridNavEnv
from gridnav_env.grid import ACTION_COSTS, ACTIONS, COST_TOLERANCE, move
from gridnav_env.planning import distances_to_goal

PROPERTY_SETTINGS = settings(max_examples=50, deadline=None)


@st.composite
def grids(draw, min_side: int = 3, max_side: int = 9, border: bool = True):
    h = draw(st.integers(min_side, max_side))
    w = draw(st.integers(min_side, max_side))
    obstacles = draw(hnp.arrays(np.bool_, (h, w), elements=st.booleans()))
    if border:
        obstacles[0] = obstacles[-1] = True
        obstacles[:, 0] = obstacles[:, -1] = True
    return obstacles


@st.composite
def agents_on(draw, obstacles: np.ndarray, n: int):
    h, w = obstacles.shape
    rows = draw(hnp.arrays(np.int64, n, elements=st.integers(0, h - 1)))
    cols = draw(hnp.arrays(np.int64, n, elements=st.integers(0, w - 1)))
    actions = draw(hnp.arrays(np.int64, n, elements=st.integers(0, 7)))
    return np.stack([rows, cols], axis=1), actions


@st.composite
def move_cases(draw):
    # Grids without a forced border too, so that moves can try to leave the grid.
    obstacles = draw(grids(min_side=1, max_side=8, border=draw(st.booleans())))
    n = draw(st.integers(1, 12))
    cells, actions = draw(agents_on(obstacles, n))
    return obstacles, cells, actions


@PROPERTY_SETTINGS
@given(move_cases())
def test_move_never_enters_an_obstacle_or_leaves_the_grid(case):
    obstacles, cells, actions = case
    h, w = obstacles.shape
    out = move(obstacles, cells, actions)
    assert out.shape == cells.shape
    assert ((out[:, 0] >= 0) & (out[:, 0] < h) & (out[:, 1] >= 0) & (out[:, 1] < w)).all()
    moved = (out != cells).any(axis=1)
    # a move lands on a free cell, exactly at the target
    assert not obstacles[out[moved, 0], out[moved, 1]].any()
    np.testing.assert_array_equal(out[moved], (cells + ACTIONS[actions])[moved])
    # and it is refused exactly when the target is outside or an obstacle
    target = cells + ACTIONS[actions]
    inside = (target[:, 0] >= 0) & (target[:, 0] < h) & (target[:, 1] >= 0) & (target[:, 1] < w)
    free = np.zeros(len(cells), dtype=bool)
    free[inside] = ~obstacles[target[inside, 0], target[inside, 1]]
    np.testing.assert_array_equal(moved, free)
    # per-agent maps give the same answer as the shared map
    stacked = np.broadcast_to(obstacles, (len(cells), h, w))
    np.testing.assert_array_equal(move(stacked, cells, actions), out)


@st.composite
def problems(draw, max_side: int = 9):
    obstacles = draw(grids(min_side=4, max_side=max_side))
    free = np.argwhere(~obstacles)
    if len(free) < 2:
        obstacles[1, 1] = obstacles[1, 2] = False
        free = np.argwhere(~obstacles)
    goal = tuple(int(v) for v in free[draw(st.integers(0, len(free) - 1))])
    dist = distances_to_goal(obstacles, goal)
    reachable = np.argwhere(np.isfinite(dist) & (dist > 0))
    if len(reachable) == 0:  # the goal is alone: open its right-hand neighbour
        r, c = goal
        nc = c + 1 if c + 1 < obstacles.shape[1] - 1 else c - 1
        obstacles[r, nc] = False
        reachable = np.array([[r, nc]])
    start = tuple(int(v) for v in reachable[draw(st.integers(0, len(reachable) - 1))])
    return GridMap.create(obstacles, start, goal)


@PROPERTY_SETTINGS
@given(problems())
def test_bellman_equation(grid_map):
    obstacles, goal = grid_map.obstacles, grid_map.goal
    dist = distances_to_goal(obstacles, goal)
    assert dist[goal] == 0.0
    assert np.isinf(dist[obstacles]).all()
    for r, c in np.argwhere(np.isfinite(dist)):
        if (r, c) == goal:
            continue
        cells = np.repeat([[r, c]], 8, axis=0)
        nxt = move(obstacles, cells, np.arange(8))
        values = [ACTION_COSTS[a] + dist[tuple(nxt[a])] for a in range(8) if tuple(nxt[a]) != (r, c)]
        assert abs(dist[r, c] - min(values)) <= COST_TOLERANCE
    # a free cell with a finite neighbour is itself finite (moves are symmetric)
    for r, c in np.argwhere(~obstacles & ~np.isfinite(dist)):
        cells = np.repeat([[r, c]], 8, axis=0)
        nxt = move(obstacles, cells, np.arange(8))
        assert not np.isfinite(dist[nxt[:, 0], nxt[:, 1]]).any()


def _pad_to(grid_map: GridMap, size: int) -> GridMap:
    """Embed a small map in the top-left corner of a ``size`` x ``size`` map."""
    h, w = grid_map.shape
    obstacles = np.ones((size, size), dtype=bool)
    obstacles[:h, :w] = grid_map.obstacles
    return GridMap(obstacles, grid_map.start, grid_map.goal)


@PROPERTY_SETTINGS
@given(problems(max_side=8), st.lists(st.integers(0, 7), min_size=1, max_size=40))
def test_env_steps_respect_the_move_rule_and_bellman(grid_map, actions):
    env = GridNavEnv(size=8)
    grid_map = _pad_to(grid_map, 8)
    obs, info = env.reset(options={"map": grid_map})
    dist = distances_to_goal(grid_map.obstacles, grid_map.goal)
    for a in actions:
        before = env.agent
        obs, reward, terminated, truncated, info = env.step(a)
        after = env.agent
        assert not grid_map.obstacles[after]
        assert obs[2].sum() == 1 and obs[2][after] == 1
        assert tuple(move(grid_map.obstacles, np.array([before]), np.array([a]))[0]) == after
        assert info["blocked"] == (before == after)
        # Bellman inequality along the agent's moves: d(s) <= cost(a) + d(s')
        if not info["blocked"]:
            assert dist[before] <= ACTION_COSTS[a] + dist[after] + COST_TOLERANCE
        assert info["distance_to_goal"] == dist[after]
        assert terminated == (after == grid_map.goal)
        if terminated or truncated:
            break
