"""Dijkstra distances, the expert and shortest paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import ndimage

from gridnav_env import generate_maps, vin_author_test_set
from gridnav_env.grid import ACTION_COSTS, COST_TOLERANCE, GridMap, move, path_cost, with_border
from gridnav_env.planning import distances_to_goal, distances_to_goal_batch, expert_actions, expert_actions_batch
from gridnav_env.rollouts import shortest_path

SQRT2 = math.sqrt(2.0)


def open_map(size: int) -> np.ndarray:
    return with_border(np.zeros((size, size), dtype=bool))


def bellman_violations(obstacles: np.ndarray, goal: tuple[int, int], dist: np.ndarray) -> list[str]:
    """Check ``dist`` against the Bellman equation of the move rule; return the failures."""
    problems = []
    h, w = obstacles.shape
    labels, _ = ndimage.label(~obstacles, structure=np.ones((3, 3), bool))
    reachable = labels == labels[goal]
    if dist[goal] != 0:
        problems.append(f"d(goal) = {dist[goal]}")
    if not np.array_equal(np.isfinite(dist), reachable):
        problems.append("finite distances do not match the goal's connected component")
    for r, c in np.argwhere(reachable):
        if (r, c) == goal:
            continue
        cells = np.repeat([[r, c]], 8, axis=0)
        nxt = move(obstacles, cells, np.arange(8))
        moved = (nxt != cells).any(axis=1)
        best = min(ACTION_COSTS[a] + dist[tuple(nxt[a])] for a in range(8) if moved[a])
        if abs(dist[r, c] - best) > COST_TOLERANCE:
            problems.append(f"d{(r, c)} = {dist[r, c]} but min_a cost + d(next) = {best}")
    return problems


# -- hand-made maps ------------------------------------------------------------


def test_open_map_distances_are_octile():
    obstacles = open_map(8)
    goal = (3, 4)
    dist = distances_to_goal(obstacles, goal)
    for r in range(1, 7):
        for c in range(1, 7):
            dr, dc = abs(r - goal[0]), abs(c - goal[1])
            expected = SQRT2 * min(dr, dc) + abs(dr - dc)
            assert dist[r, c] == pytest.approx(expected, abs=1e-12)
    assert np.isinf(dist[obstacles]).all()


def test_wall_with_gap_forces_a_detour():
    obstacles = open_map(7)
    obstacles[1:5, 3] = True  # wall down column 3 with a gap at row 5
    m = GridMap.create(obstacles, (1, 1), (1, 5))
    path = shortest_path(m)
    assert path[0] == (1, 1) and path[-1] == (1, 5)
    assert any(r == 5 and c == 3 for r, c in path)
    assert path_cost(path) == pytest.approx(distances_to_goal(obstacles, m.goal)[m.start], abs=COST_TOLERANCE)


def test_unreachable_cells_are_inf_and_expert_is_minus_one():
    obstacles = open_map(7)
    obstacles[:, 3] = True
    dist = distances_to_goal(obstacles, (2, 5))
    assert np.isinf(dist[:, :3]).all()
    assert np.isfinite(dist[1:-1, 4:6]).all()
    labels = expert_actions(GridMap.create(obstacles, (2, 4), (2, 5)))
    assert (labels[:, :3] == -1).all()
    assert labels[2, 5] == -1  # goal
    assert labels[obstacles].max() == -1
    with pytest.raises(ValueError, match="cannot be reached"):
        shortest_path(GridMap.create(obstacles, (2, 1), (2, 5), check_reachable=False))


def test_distance_through_a_diagonal_pinch():
    # A wall down column 3 (free only at row 1) and an obstacle at (1, 2): the
    # left side reaches (1, 3) only by the NE move from (2, 2), which passes
    # between the obstacles (1, 2) and (2, 3).
    obstacles = open_map(6)
    obstacles[2:, 3] = True
    obstacles[1, 2] = True
    m = GridMap.create(obstacles, (2, 2), (1, 4))
    assert shortest_path(m) == [(2, 2), (1, 3), (1, 4)]
    assert distances_to_goal(obstacles, (1, 4))[2, 2] == pytest.approx(1 + SQRT2)


def test_expert_prefers_diagonals_on_ties():
    obstacles = open_map(6)
    # From (3, 1) to (1, 3): two diagonal steps; from (1, 1) to (1, 2): one straight step.
    labels = expert_actions(GridMap(obstacles, (3, 1), (1, 3)))
    assert labels[3, 1] == 4  # NE
    labels = expert_actions(GridMap(obstacles, (2, 1), (1, 3)))
    # (2, 1) -> (1, 3) costs 1 + sqrt2, via NE first or E first; the diagonal wins.
    assert labels[2, 1] == 4


def test_path_cost():
    assert path_cost([(1, 1)]) == 0.0
    assert path_cost([(1, 1), (1, 2), (2, 3), (2, 3)]) == pytest.approx(1 + SQRT2)
    with pytest.raises(ValueError):
        path_cost([(1, 1), (1, 3)])


def test_batch_rejects_mismatched_shapes():
    with pytest.raises(ValueError):
        distances_to_goal_batch(np.ones((2, 5, 5), bool), np.zeros((3, 2), int))
    with pytest.raises(ValueError):
        distances_to_goal_batch(np.ones((5, 5), bool), np.zeros((1, 2), int))


# -- generated maps ------------------------------------------------------------


@pytest.mark.parametrize("size, n", [(8, 200), (16, 100), (28, 50)])
def test_expert_path_cost_equals_distance_on_generated_maps(size, n):
    maps = generate_maps(n, size=size, seed=1)
    dist = distances_to_goal_batch(maps.obstacles, maps.goals)
    labels = expert_actions_batch(maps.obstacles, maps.goals, dist)
    for i, m in enumerate(maps):
        path = shortest_path(m)
        assert path[0] == m.start and path[-1] == m.goal
        cells = np.array(path)
        # every step is a legal, unblocked move under the move rule
        step_actions = labels[i][cells[:-1, 0], cells[:-1, 1]]
        np.testing.assert_array_equal(move(m.obstacles, cells[:-1], step_actions), cells[1:])
        assert abs(path_cost(path) - dist[i][m.start]) <= COST_TOLERANCE


def test_batch_matches_single_map_and_chunking():
    maps = generate_maps(70, size=8, seed=3)  # more than one Dijkstra chunk
    batch = distances_to_goal_batch(maps.obstacles, maps.goals)
    for i in (0, 31, 32, 33, 69):
        np.testing.assert_array_equal(batch[i], distances_to_goal(maps.obstacles[i], maps.goals[i]))


def test_bellman_equation_on_generated_maps():
    maps = generate_maps(30, size=16, seed=2)
    dist = distances_to_goal_batch(maps.obstacles, maps.goals)
    for i in range(len(maps)):
        assert bellman_violations(maps.obstacles[i], tuple(maps.goals[i]), dist[i]) == []


# -- the authors' test set -----------------------------------------------------


def test_author_28x28_trajectories_are_shortest_paths():
    data = vin_author_test_set(28)
    assert len(data) == 1000
    dist = distances_to_goal_batch(data.obstacles, data.goals)
    optimal = dist[np.arange(len(data)), data.starts[:, 0], data.starts[:, 1]]
    assert np.isfinite(optimal).all()
    lengths = np.array([len(t) for t in data.trajectories])
    cells = np.concatenate(data.trajectories)
    steps = np.abs(np.diff(cells, axis=0))
    # Drop the differences that span two trajectories.
    within = np.ones(len(steps), dtype=bool)
    within[np.cumsum(lengths)[:-1] - 1] = False
    steps = steps[within]
    assert steps.max() <= 1 and (steps.sum(axis=1) >= 1).all()  # neighbours, never a stay
    per_step = np.where(steps.sum(axis=1) == 2, SQRT2, 1.0)
    owner = np.repeat(np.arange(len(data)), lengths - 1)
    costs = np.bincount(owner, weights=per_step, minlength=len(data))
    np.testing.assert_allclose(costs, optimal, rtol=0, atol=COST_TOLERANCE)
    # and the trajectories only visit free cells
    map_of_cell = np.repeat(np.arange(len(data)), lengths)
    assert not data.obstacles[map_of_cell, cells[:, 0], cells[:, 1]].any()


# -- property ------------------------------------------------------------------


@st.composite
def small_problems(draw):
    h = draw(st.integers(4, 9))
    w = draw(st.integers(4, 9))
    interior = draw(hnp.arrays(np.bool_, (h - 2, w - 2), elements=st.booleans()))
    obstacles = np.ones((h, w), dtype=bool)
    obstacles[1:-1, 1:-1] = interior
    free = np.argwhere(~obstacles)
    if len(free) == 0:
        obstacles[1, 1] = False
        free = np.argwhere(~obstacles)
    goal = tuple(int(v) for v in free[draw(st.integers(0, len(free) - 1))])
    return obstacles, goal


@settings(max_examples=50, deadline=None)
@given(small_problems())
def test_property_bellman_equation(problem):
    obstacles, goal = problem
    dist = distances_to_goal(obstacles, goal)
    assert bellman_violations(obstacles, goal, dist) == []
