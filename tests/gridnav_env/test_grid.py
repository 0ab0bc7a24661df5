"""The action table, the move rule and ``GridMap`` validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gridnav_env.grid import (
    ACTION_COSTS,
    ACTION_NAMES,
    ACTIONS,
    NUM_ACTIONS,
    GridMap,
    move,
    validate_obstacles,
    with_border,
)


def open_map(size: int = 6) -> np.ndarray:
    """Obstacles of a ``size`` x ``size`` map with only the border blocked."""
    return with_border(np.zeros((size, size), dtype=bool))


def move1(obstacles: np.ndarray, cell, action: int) -> tuple[int, int]:
    out = move(obstacles, np.array([cell]), np.array([action]))[0]
    return int(out[0]), int(out[1])


# -- action table --------------------------------------------------------------


def test_action_table_matches_the_authors_order():
    assert ACTION_NAMES == ("N", "S", "E", "W", "NE", "NW", "SE", "SW")
    expected = [(-1, 0), (1, 0), (0, 1), (0, -1), (-1, 1), (-1, -1), (1, 1), (1, -1)]
    assert ACTIONS.tolist() == [list(d) for d in expected]
    assert NUM_ACTIONS == 8
    np.testing.assert_allclose(ACTION_COSTS, [1, 1, 1, 1] + [math.sqrt(2)] * 4)
    assert not ACTIONS.flags.writeable and not ACTION_COSTS.flags.writeable


# -- move rule -------------------------------------------------------------------


@pytest.mark.parametrize("action", range(8))
def test_free_move_goes_to_the_target(action):
    obstacles = open_map(7)
    dr, dc = ACTIONS[action]
    assert move1(obstacles, (3, 3), action) == (3 + dr, 3 + dc)


def test_move_into_border_obstacle_stays():
    obstacles = open_map(6)
    assert move1(obstacles, (1, 1), 0) == (1, 1)  # N into the border
    assert move1(obstacles, (1, 1), 3) == (1, 1)  # W
    assert move1(obstacles, (1, 1), 5) == (1, 1)  # NW
    assert move1(obstacles, (4, 4), 1) == (4, 4)  # S
    assert move1(obstacles, (4, 4), 6) == (4, 4)  # SE
    assert move1(obstacles, (1, 1), 6) == (2, 2)  # SE is free


def test_move_outside_the_grid_stays():
    # A grid of all-free cells (no border) shows the outside check on its own.
    free = np.zeros((4, 4), dtype=bool)
    for cell, action in [((0, 0), 0), ((0, 0), 3), ((0, 0), 5), ((3, 3), 1), ((3, 3), 2), ((3, 3), 6),
                         ((0, 3), 4), ((3, 0), 7)]:
        assert move1(free, cell, action) == cell


def test_move_into_interior_obstacle_stays():
    obstacles = open_map(7)
    obstacles[2, 3] = True
    assert move1(obstacles, (3, 3), 0) == (3, 3)
    assert move1(obstacles, (2, 2), 2) == (2, 2)
    assert move1(obstacles, (3, 3), 1) == (4, 3)


def test_diagonal_move_between_two_obstacles_is_allowed():
    obstacles = open_map(6)
    # From (3, 2), NE targets (2, 3); the cells flanking that move, (2, 2) and
    # (3, 3), are both obstacles. Only the target is checked.
    obstacles[2, 2] = True
    obstacles[3, 3] = True
    assert move1(obstacles, (3, 2), 4) == (2, 3)
    # The same for SW back again, and for NW/SE across another pinch.
    assert move1(obstacles, (2, 3), 7) == (3, 2)
    pinch = open_map(6)
    pinch[2, 3] = True
    pinch[3, 2] = True
    assert move1(pinch, (3, 3), 5) == (2, 2)
    assert move1(pinch, (2, 2), 6) == (3, 3)


def test_move_batch_and_per_agent_maps():
    a = open_map(5)
    b = open_map(5)
    b[1, 2] = True
    stack = np.stack([a, b])
    cells = np.array([[2, 2], [2, 2]])
    out = move(stack, cells, np.array([0, 0]))
    assert out.tolist() == [[1, 2], [2, 2]]
    shared = move(a, np.array([[1, 1], [3, 3], [2, 2]]), np.array([0, 6, 4]))
    assert shared.tolist() == [[1, 1], [3, 3], [1, 3]]


@pytest.mark.parametrize("bad", [8, -1, 100])
def test_unknown_action_raises(bad):
    with pytest.raises(ValueError):
        move(open_map(), np.array([[2, 2]]), np.array([bad]))


# -- validate_obstacles / GridMap -----------------------------------------------


def test_validate_obstacles_accepts_bool_and_01_ints_read_only():
    ints = open_map(5).astype(np.int64)
    out = validate_obstacles(ints)
    assert out.dtype == bool and not out.flags.writeable
    np.testing.assert_array_equal(out, open_map(5))


@pytest.mark.parametrize(
    "obstacles",
    [
        np.ones(5, dtype=bool),  # 1-D
        np.ones((2, 5, 5), dtype=bool),  # 3-D
        np.ones((2, 2), dtype=bool),  # too small
        open_map(5).astype(np.int64) * 2,  # values other than 0/1
        np.zeros((5, 5), dtype=bool),  # no border
    ],
    ids=["1d", "3d", "too-small", "values", "no-border"],
)
def test_gridmap_rejects_bad_obstacles(obstacles):
    with pytest.raises(ValueError):
        GridMap(obstacles, (1, 1), (2, 2))


def test_gridmap_rejects_float_dtype_with_type_error():
    with pytest.raises(TypeError):
        GridMap(open_map(5).astype(np.float64), (1, 1), (2, 2))
    with pytest.raises(TypeError):
        GridMap(open_map(5).astype(object), (1, 1), (2, 2))


def test_gridmap_rejects_border_hole():
    obstacles = open_map(5)
    obstacles[0, 2] = False
    with pytest.raises(ValueError, match="border"):
        GridMap(obstacles, (1, 1), (3, 3))


@pytest.mark.parametrize(
    "start, goal",
    [((0, 0), (2, 2)), ((2, 2), (0, 2)), ((9, 1), (2, 2)), ((2, 2), (-1, 2)), ((2, 2), (2, 5))],
    ids=["start-border", "goal-border", "start-outside", "goal-negative", "goal-outside"],
)
def test_gridmap_rejects_start_goal_outside_or_on_obstacle(start, goal):
    with pytest.raises(ValueError):
        GridMap(open_map(5), start, goal)


def test_gridmap_rejects_start_goal_on_interior_obstacle():
    obstacles = open_map(6)
    obstacles[2, 2] = True
    with pytest.raises(ValueError, match="start"):
        GridMap(obstacles, (2, 2), (3, 3))
    with pytest.raises(ValueError, match="goal"):
        GridMap(obstacles, (3, 3), (2, 2))


def test_gridmap_rejects_non_pair_cells():
    with pytest.raises(TypeError):
        GridMap(open_map(5), (1, 1, 1), (2, 2))
    with pytest.raises(TypeError):
        GridMap(open_map(5), 3, (2, 2))


def test_create_rejects_unreachable_goal():
    obstacles = open_map(7)
    obstacles[:, 3] = True  # a wall cuts the map in two
    with pytest.raises(ValueError, match="cannot be reached"):
        GridMap.create(obstacles, (2, 1), (2, 5))
    m = GridMap.create(obstacles, (2, 1), (2, 5), check_reachable=False)
    assert not m.is_solvable()


def test_create_accepts_reachable_and_normalises_types():
    m = GridMap.create(open_map(6).astype(np.uint8), np.array([1, 1]), [4, 4])
    assert m.start == (1, 1) and m.goal == (4, 4)
    assert isinstance(m.start[0], int)
    assert m.obstacles.dtype == bool and not m.obstacles.flags.writeable
    assert m.shape == (6, 6) and m.size == 6 and m.is_solvable()


def test_gridmap_copies_its_input():
    obstacles = open_map(6)
    m = GridMap(obstacles, (1, 1), (4, 4))
    obstacles[2, 2] = True
    assert not m.obstacles[2, 2]
    with pytest.raises(ValueError):
        m.obstacles[2, 2] = True


def test_with_obstacles_returns_new_map_and_refuses_start_goal():
    m = GridMap(open_map(6), (1, 1), (4, 4))
    m2 = m.with_obstacles([(2, 2), (3, 1)])
    assert m2.obstacles[2, 2] and m2.obstacles[3, 1]
    assert not m.obstacles[2, 2]
    assert (m2.start, m2.goal) == (m.start, m.goal)
    with pytest.raises(ValueError, match="start or the goal"):
        m.with_obstacles([(2, 2), (1, 1)])
    with pytest.raises(ValueError, match="start or the goal"):
        m.with_obstacles([(4, 4)])
    with pytest.raises(ValueError, match="outside"):
        m.with_obstacles([(6, 1)])
    assert m == GridMap(open_map(6), (1, 1), (4, 4))


def test_equality_and_hash():
    a = GridMap(open_map(6), (1, 1), (4, 4))
    b = GridMap(open_map(6).copy(), (1, 1), (4, 4))
    c = GridMap(open_map(6), (1, 2), (4, 4))
    assert a == b and hash(a) == hash(b)
    assert a != c
    assert len({a, b, c}) == 2
    assert "6x6" in repr(a)
