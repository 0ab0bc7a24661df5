"""Compiled loops for the single environment's reset: painting a map, its goal's component, and Dijkstra.

Each :class:`~gridnav_env.env.GridNavEnv` reset draws a new map and plans on
it. Done with numpy and scipy, the fixed cost of their calls on a 28x28 map
(a stack of up to 50 obstacle masks, ``ndimage.label``, a sparse graph for
``csgraph.dijkstra``) is about ten times the work itself; these loops do the
same work in one compiled call each. They compute exactly what the numpy and
scipy code of :mod:`gridnav_env.generation` and :mod:`gridnav_env.planning`
computes, bit for bit, and those modules call them in its place when
:data:`USE_NUMBA` is true:

* :func:`paint_obstacles` is the union of the circles and rectangles of
  :func:`~gridnav_env.generation.sample_obstacles` (integer arithmetic only).
* :func:`component_cells` lists the free cells 8-connected to the goal in
  row-major order, as ``np.argwhere`` of ``ndimage.label``'s component does.
* :func:`dijkstra_grid` is Dijkstra from the goal over the graph of
  :func:`~gridnav_env.planning.distances_to_goal_batch` (moves out of
  interior free cells into free cells, costs 1 and ``sqrt(2)`` in float64).
  Its result equals scipy's in every bit: with positive costs, the distances
  that any label-setting Dijkstra computes in floating point are the unique
  solution of ``d(goal) = 0``, ``d(v) = min over in-neighbours u of
  fl(d(u) + cost(u, v))`` (cells settle in order of their final value, so no
  neighbour settled later can lower a value, and a smallest disagreeing cell
  would contradict its own minimum), whichever order the heap breaks ties in.

The map stream of a seed therefore does not depend on whether numba is
installed (``tests/gridnav_env/test_env_speed_identity.py`` pins it against recorded
digests on both paths). numba is the optional ``fast`` extra; without it
:data:`NUMBA_AVAILABLE` and :data:`USE_NUMBA` are False and the callers keep
to numpy and scipy. The compiled code is cached on disk (``cache=True``): the
first reset after an install compiles for a few seconds.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is optional (the "fast" extra); without it generation and planning stay with numpy and scipy
    import numba
except ImportError:
    numba = None

#: Whether numba can be imported, so that the kernels here are compiled.
NUMBA_AVAILABLE: bool = numba is not None

#: Whether :mod:`gridnav_env.generation` and :mod:`gridnav_env.planning` call the kernels (read on every call;
#: set it to False to run their numpy and scipy code, as the identity tests do).
USE_NUMBA: bool = NUMBA_AVAILABLE

#: Row and column deltas of the eight actions, and their costs, as :data:`gridnav_env.grid.ACTIONS` and
#: :data:`gridnav_env.grid.ACTION_COSTS` (repeated as tuples so that the compiled loops hold them as constants;
#: a test checks that they agree).
MOVE_ROWS = (-1, 1, 0, 0, -1, -1, 1, 1)
MOVE_COLS = (0, 0, 1, -1, 1, -1, 1, -1)
MOVE_COSTS = (1.0, 1.0, 1.0, 1.0, math.sqrt(2.0), math.sqrt(2.0), math.sqrt(2.0), math.sqrt(2.0))


def _jit(**options):
    """``numba.njit(**options)``; without numba the function stays plain Python (and is never called)."""
    if numba is None:
        return lambda fn: fn
    return numba.njit(**options)


@_jit(cache=True)
def paint_obstacles(
    is_circle: np.ndarray, anchor: np.ndarray, extent: np.ndarray, rect_extra: int, circle_extra: int,
    keep_empty: int, goal_r: int, goal_c: int, out: np.ndarray,
) -> bool:
    """Paint the obstacles that spare the goal into ``out`` and set its border; whether any was kept.

    Obstacle ``i`` is a circle (``is_circle[i]``) of the cells within
    Euclidean distance ``extent[i, 0] + circle_extra / 4`` of ``anchor[i]``, or a rectangle of
    ``extent[i] + rect_extra`` cells whose top-left corner is ``anchor[i]``,
    clipped to the grid. An obstacle that covers the goal is dropped, and so is
    one that covers no cell unless ``keep_empty``, as in
    :func:`gridnav_env.generation.sample_obstacles`.

    Args:
        is_circle: bool ``(count,)``.
        anchor: int64 ``(count, 2)`` centres or corners, inside the grid.
        extent: int64 ``(count, 2)`` radius (column 0) or height and width.
        rect_extra: 1 for the inclusive rectangles of version 0's 28x28 maps, else 0.
        circle_extra: 1 for version 1's wide circles (radius ``r + 1/4``), else 0.
        keep_empty: 1 if an obstacle of no cell (a 0 x 0 rectangle) counts as kept (version 1), else 0.
        goal_r, goal_c: the goal cell.
        out: bool ``(n, n)``, overwritten.
    """
    n = out.shape[0]
    out[:, :] = False
    kept = False
    for i in range(is_circle.shape[0]):
        ar = anchor[i, 0]
        ac = anchor[i, 1]
        if is_circle[i]:
            radius = extent[i, 0]
            r2 = (4 * radius + circle_extra) ** 2  # 16 x the squared reach, in integers
            if 16 * ((goal_r - ar) ** 2 + (goal_c - ac) ** 2) <= r2:
                continue
            r_lo, r_hi = max(ar - radius, 0), min(ar + radius + 1, n)
            c_lo, c_hi = max(ac - radius, 0), min(ac + radius + 1, n)
            covered = False
            for r in range(r_lo, r_hi):
                for c in range(c_lo, c_hi):
                    if 16 * ((r - ar) ** 2 + (c - ac) ** 2) <= r2:
                        out[r, c] = True
                        covered = True
            kept = kept or covered
        else:
            height = extent[i, 0] + rect_extra
            width = extent[i, 1] + rect_extra
            if ar <= goal_r < ar + height and ac <= goal_c < ac + width:
                continue
            r_lo, r_hi = max(ar, 0), min(ar + height, n)
            c_lo, c_hi = max(ac, 0), min(ac + width, n)
            if r_lo < r_hi and c_lo < c_hi:
                out[r_lo:r_hi, c_lo:c_hi] = True
                kept = True
            elif keep_empty:
                kept = True
    out[0, :] = True
    out[n - 1, :] = True
    out[:, 0] = True
    out[:, n - 1] = True
    return kept


@_jit(cache=True)
def component_cells(obstacles: np.ndarray, goal_r: int, goal_c: int, cells: np.ndarray) -> int:
    """Write the free cells 8-connected to the goal, the goal excepted, into ``cells`` in row-major order.

    Args:
        obstacles: bool ``(H, W)``; the goal is a free cell.
        goal_r, goal_c: the goal cell.
        cells: int64 ``(H * W, 2)``; its first rows are overwritten.

    Returns:
        The number of cells written.
    """
    h, w = obstacles.shape
    seen = np.zeros((h, w), dtype=np.bool_)
    stack = np.empty(h * w, dtype=np.int64)
    seen[goal_r, goal_c] = True
    stack[0] = goal_r * w + goal_c
    top = 1
    while top > 0:
        top -= 1
        r, c = divmod(stack[top], w)
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and not seen[rr, cc] and not obstacles[rr, cc]:
                    seen[rr, cc] = True
                    stack[top] = rr * w + cc
                    top += 1
    seen[goal_r, goal_c] = False
    count = 0
    for r in range(h):
        for c in range(w):
            if seen[r, c]:
                cells[count, 0] = r
                cells[count, 1] = c
                count += 1
    return count


@_jit(cache=True)
def dijkstra_grid(obstacles: np.ndarray, goal_r: int, goal_c: int, out: np.ndarray) -> None:
    """Shortest-path cost from every cell to the goal under the move rule, into ``out``.

    The graph is that of :func:`gridnav_env.planning.distances_to_goal_batch`:
    a move leaves an interior free cell for a free neighbour, at cost 1 or
    ``sqrt(2)``. ``out`` gets 0 at the goal and ``inf`` on obstacles and on
    cells the goal cannot reach, exactly as scipy's Dijkstra computes it (see
    the module docstring).

    With only two edge costs, Dijkstra needs no heap: cells settle in
    nondecreasing order of their values, so the values pushed along straight
    moves (settled value + 1) come in nondecreasing order, and so do those
    pushed along diagonal ones; two FIFO queues, one per cost, stay sorted,
    and the smaller of their two heads is the smallest value left. An entry
    whose cell has settled meanwhile is skipped (lazy deletion), so each
    queue holds at most four entries per cell.

    Args:
        obstacles: bool ``(H, W)``.
        goal_r, goal_c: the goal cell, inside the grid.
        out: float64 ``(H, W)``, overwritten.
    """
    h, w = obstacles.shape
    out[:, :] = np.inf
    settled = np.zeros((h, w), dtype=np.bool_)
    capacity = 4 * h * w + 1
    straight_keys = np.empty(capacity, dtype=np.float64)
    straight_cells = np.empty(capacity, dtype=np.int64)
    diagonal_keys = np.empty(capacity, dtype=np.float64)
    diagonal_cells = np.empty(capacity, dtype=np.int64)
    out[goal_r, goal_c] = 0.0
    straight_keys[0] = 0.0
    straight_cells[0] = goal_r * w + goal_c
    s_head, s_tail, d_head, d_tail = 0, 1, 0, 0
    while s_head < s_tail or d_head < d_tail:
        if d_head == d_tail or (s_head < s_tail and straight_keys[s_head] <= diagonal_keys[d_head]):
            key = straight_keys[s_head]
            cell = straight_cells[s_head]
            s_head += 1
        else:
            key = diagonal_keys[d_head]
            cell = diagonal_cells[d_head]
            d_head += 1
        r = cell // w
        c = cell - r * w
        if settled[r, c]:
            continue
        settled[r, c] = True
        if r < 1 or r >= h - 1 or c < 1 or c >= w - 1 or obstacles[r, c]:
            continue  # only interior free cells have moves out
        for a in range(8):
            rr = r + MOVE_ROWS[a]
            cc = c + MOVE_COLS[a]
            if obstacles[rr, cc] or settled[rr, cc]:
                continue
            value = key + MOVE_COSTS[a]
            if value < out[rr, cc]:
                out[rr, cc] = value
                if a < 4:
                    straight_keys[s_tail] = value
                    straight_cells[s_tail] = rr * w + cc
                    s_tail += 1
                else:
                    diagonal_keys[d_tail] = value
                    diagonal_cells[d_tail] = rr * w + cc
                    d_tail += 1


@_jit(cache=True)
def dijkstra_grids(obstacles: np.ndarray, goals: np.ndarray, out: np.ndarray) -> None:
    """:func:`dijkstra_grid` for a batch: bool ``(B, H, W)``, int64 ``(B, 2)`` goals, float64 ``(B, H, W)``."""
    for b in range(obstacles.shape[0]):
        dijkstra_grid(obstacles[b], goals[b, 0], goals[b, 1], out[b])
