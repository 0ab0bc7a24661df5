"""Shortest paths under the move rule: Dijkstra distances, the expert and the step budget.

Costs are 1 for a straight move and sqrt(2) for a diagonal one. Distances are
computed from the goal for every cell at once, for a batch of maps at once:
with numba, by the compiled Dijkstra of :mod:`gridnav_env.kernels` (about
10-20 us a 28x28 map, against about 200 us for one map through scipy, most of
it building the graph); otherwise with scipy's Dijkstra, the maps forming one
block-diagonal graph whose edges join free neighbours (moves are symmetric
between free cells), searched from all goals together. The two give the same
distances in every bit (see :mod:`gridnav_env.kernels`).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from . import kernels
from .grid import ACTION_COSTS, ACTIONS, COST_TOLERANCE, DIAGONAL_COST, NUM_ACTIONS, GridMap

#: Maps per Dijkstra call; small blocks keep the graph construction cheap.
_CHUNK = 32

#: Preference among equally cheap actions: diagonals (NE, NW, SE, SW) before
#: straight moves (N, S, E, W). On the authors' 28x28 test trajectories, 44% of
#: states have such a tie and the stored move is the diagonal one in 74% of them.
TIE_BREAK_ORDER = np.array([4, 5, 6, 7, 0, 1, 2, 3])


@lru_cache(maxsize=8)
def _grid_edges(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every move from an interior cell, sorted by source: flat source, flat target, cost."""
    r, c = np.mgrid[1 : h - 1, 1 : w - 1]
    src = np.tile((r * w + c).ravel(), NUM_ACTIONS)
    dst = np.concatenate([((r + dr) * w + (c + dc)).ravel() for dr, dc in ACTIONS])
    cost = np.repeat(ACTION_COSTS, r.size)
    order = np.argsort(src, kind="stable")
    return src[order], dst[order], cost[order]


def _check_goals(goals: np.ndarray, h: int, w: int) -> None:
    """``ValueError`` unless every goal lies inside the ``h`` x ``w`` grid."""
    outside = (goals[:, 0] < 0) | (goals[:, 0] >= h) | (goals[:, 1] < 0) | (goals[:, 1] >= w)
    if outside.any():
        bad = goals[np.argmax(outside)]
        raise ValueError(f"goals must lie inside the {h}x{w} grid, got ({int(bad[0])}, {int(bad[1])})")


def distances_to_goal_batch(obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Shortest-path cost from every cell to the goal, for many maps.

    Args:
        obstacles: bool ``(B, H, W)`` with obstacle borders.
        goals: int ``(B, 2)`` goal cells.

    Returns:
        float64 ``(B, H, W)``: the cost of the cheapest path to the goal,
        ``inf`` on obstacles and on cells that cannot reach it.

    Raises:
        ValueError: the shapes do not match, or a goal lies outside the grid.
    """
    obstacles = np.asarray(obstacles, dtype=bool)
    goals = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
    if obstacles.ndim != 3 or len(goals) != len(obstacles):
        raise ValueError(
            f"obstacles must be (B, H, W) and goals (B, 2); got {obstacles.shape} and {goals.shape}"
        )
    b, h, w = obstacles.shape
    _check_goals(goals, h, w)
    out = np.empty(obstacles.shape, dtype=np.float64)
    if kernels.USE_NUMBA:
        kernels.dijkstra_grids(np.ascontiguousarray(obstacles), np.ascontiguousarray(goals), out)
        return out
    src, dst, cost = _grid_edges(h, w)
    for lo in range(0, b, _CHUNK):
        free = ~obstacles[lo : lo + _CHUNK].reshape(-1, h * w)
        m = len(free)
        which, edge = np.nonzero(free[:, src] & free[:, dst])
        offset = which * (h * w)
        # Edges come out sorted by map, then by source: the CSR arrays directly.
        rows = src[edge] + offset
        indptr = np.zeros(m * h * w + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=m * h * w), out=indptr[1:])
        graph = csr_matrix((cost[edge], dst[edge] + offset, indptr), shape=(m * h * w,) * 2)
        g = goals[lo : lo + m]
        sources = g[:, 0] * w + g[:, 1] + np.arange(m) * (h * w)
        # Blocks are disconnected, so the nearest source of a cell is its own map's goal.
        out[lo : lo + m] = dijkstra(graph, directed=True, indices=sources, min_only=True).reshape(m, h, w)
    return out


def distances_to_goal(obstacles: np.ndarray, goal: Sequence[int]) -> np.ndarray:
    """Shortest-path cost from every cell of one map to ``goal``; see the batch form."""
    obstacles = np.asarray(obstacles, dtype=bool)
    if np.shape(goal) != (2,):
        raise ValueError(f"goal must be a (row, col) pair, got {goal!r}")
    if kernels.USE_NUMBA and obstacles.ndim == 2:
        # The batch form for one map, without its stacking: the single environment's reset calls this.
        h, w = obstacles.shape
        r, c = int(goal[0]), int(goal[1])
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"goal must lie inside the {h}x{w} grid, got ({r}, {c})")
        out = np.empty((h, w), dtype=np.float64)
        kernels.dijkstra_grid(np.ascontiguousarray(obstacles), r, c, out)
        return out
    return distances_to_goal_batch(obstacles[None], np.asarray(goal)[None])[0]


def action_values_batch(obstacles: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``cost(a) + d(s + a)`` for every cell and action; ``inf`` where blocked.

    Returns float64 ``(B, 8, H, W)``; border cells hold ``inf``. Values at
    obstacle cells are not meaningful (no agent stands there).
    """
    b, h, w = dist.shape
    q = np.full((b, NUM_ACTIONS, h, w), np.inf)
    for a, ((dr, dc), cost) in enumerate(zip(ACTIONS, ACTION_COSTS)):
        q[:, a, 1:-1, 1:-1] = dist[:, 1 + dr : h - 1 + dr, 1 + dc : w - 1 + dc] + cost
    return q


def expert_actions_batch(obstacles: np.ndarray, goals: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """The Dijkstra expert's action at every cell of many maps.

    Ties between equally short moves go to a diagonal move first, then to the
    lowest action index (see :data:`TIE_BREAK_ORDER`). Cells that are
    obstacles, the goal, or cut off from the goal get ``-1``.

    Returns:
        int64 ``(B, H, W)``.
    """
    obstacles = np.asarray(obstacles, dtype=bool)
    if dist is None:
        dist = distances_to_goal_batch(obstacles, goals)
    q = action_values_batch(obstacles, dist)[:, TIE_BREAK_ORDER]
    best = q.min(axis=1, keepdims=True)
    labels = TIE_BREAK_ORDER[np.argmax(q <= best + COST_TOLERANCE, axis=1)]
    labels[~np.isfinite(dist) | (dist == 0)] = -1
    return labels


def expert_actions(grid_map: GridMap) -> np.ndarray:
    """The expert's action at every cell of one map; see the batch form."""
    goal = np.asarray(grid_map.goal)[None]
    return expert_actions_batch(grid_map.obstacles[None], goal)[0]


def steps_of_cost(cost: np.ndarray) -> np.ndarray:
    """Number of moves of a cheapest path, from its cost.

    A path of ``a`` straight and ``b`` diagonal moves costs ``a + b sqrt(2)``;
    since sqrt(2) is irrational, the cost fixes ``a`` and ``b`` (so every
    cheapest path has the same number of moves). ``-1`` where ``cost`` is
    ``inf``.
    """
    if isinstance(cost, float):  # Python floats and numpy float64 scalars
        return np.array(_steps_of_one_cost(cost), dtype=np.int64)
    cost = np.asarray(cost, dtype=np.float64)
    finite = np.isfinite(cost)
    c = np.where(finite, cost, 0.0)
    max_diag = int(np.floor(c.max(initial=0.0) / DIAGONAL_COST)) + 1
    b = np.arange(max_diag + 1)
    a = c[..., None] - b * DIAGONAL_COST
    fits = (np.abs(a - np.round(a)) < 1e-6) & (a > -1e-6)
    diag = np.argmax(fits, axis=-1)
    straight = np.round(np.take_along_axis(a, diag[..., None], axis=-1)[..., 0]).astype(np.int64)
    return np.where(finite, straight + diag, -1)


def _steps_of_one_cost(cost: float) -> int:
    """:func:`steps_of_cost` of one Python float, with the same float operations in plain Python.

    The array form builds a ``(..., max diagonals + 1)`` table even for one
    cost; the single environment's reset calls this instead (a test checks the
    two agree).
    """
    if not math.isfinite(cost):
        return -1
    for diag in range(int(math.floor(max(cost, 0.0) / DIAGONAL_COST)) + 2):
        straight = cost - diag * DIAGONAL_COST
        if abs(straight - round(straight)) < 1e-6 and straight > -1e-6:
            return round(straight) + diag
    return round(cost)  # no decomposition: the array form's argmax then takes 0 diagonals


def default_budgets(optimal_step_counts: np.ndarray | int) -> np.ndarray:
    """The authors' step budget: 2 x the number of states of the optimal trajectory.

    ``optimal_step_counts`` are moves of the optimal trajectory (so it has one
    more state). The environments, the rollouts and the attacks all take their
    budgets from here.
    """
    return 2 * (np.asarray(optimal_step_counts, dtype=np.int64) + 1)
