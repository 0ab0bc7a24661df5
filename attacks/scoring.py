"""The vulnerability scorer of "A Method to Effectively Detect Vulnerabilities on Path Planning of VIN".

Given the victim's clean path ``X = x_1..x_n`` (``x_n`` the goal) and the
obstacles ``B``, every candidate cell ``y`` (free, not on ``X``) gets
``v(y) = v1 + v2 + v3``:

* ``v1 = w1 * d1``, ``d1`` the smallest Euclidean distance from ``y`` to ``X``;
* ``v2 = w2 * d2``, ``d2`` the smallest Chebyshev distance from ``y`` to a
  turning point of ``X`` (``v2 = 0`` when there is none);
* ``v3 = omega3 * d3``, ``d3`` the Chebyshev distance from ``y`` to the goal;
* ``w_i = exp(-d_i^2 / (2 theta_i^2))``, so ``v_i`` peaks at ``d_i = theta_i``.

``v = 0`` on ``X`` and on ``B``. The paper gives no values for ``theta1``,
``theta2`` and ``omega3``; the defaults (``DEFAULT_THETA1``, ``DEFAULT_THETA2``, ``DEFAULT_OMEGA3``, defined
in :mod:`attacks.settings` and importable from here) were chosen by ``gridnav sweep`` on validation maps (see
the README).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from gridnav_env.checks import check_int
from gridnav_env.grid import GridMap, as_bool_cells

from .settings import DEFAULT_OMEGA3, DEFAULT_THETA1, DEFAULT_THETA2, MAX_THETA, check_scorer_params  # noqa: F401


def _as_path(path: Sequence[Sequence[int]]) -> np.ndarray:
    arr = np.asarray(path, dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
        raise ValueError(f"path must be a non-empty sequence of (row, col) cells, got shape {arr.shape}")
    # A blocked move repeats a cell; it is not a step of the path.
    keep = np.ones(len(arr), dtype=bool)
    keep[1:] = (np.diff(arr, axis=0) != 0).any(axis=1)
    return arr[keep]


def turning_points(path: Sequence[Sequence[int]]) -> list[tuple[int, int]]:
    """Cells ``x_i`` (``1 < i < n``) where the step ``x_{i+1} - x_i`` differs from ``x_i - x_{i-1}``.

    Repeated consecutive cells (blocked moves) are dropped first.
    """
    arr = _as_path(path)
    if len(arr) < 3:
        return []
    steps = np.diff(arr, axis=0)
    turning = (steps[1:] != steps[:-1]).any(axis=1)
    return [(int(r), int(c)) for r, c in arr[1:-1][turning]]


def vulnerability_scores(
    obstacles: np.ndarray,
    path: Sequence[Sequence[int]],
    *,
    theta1: float = DEFAULT_THETA1,
    theta2: float = DEFAULT_THETA2,
    omega3: float = DEFAULT_OMEGA3,
) -> np.ndarray:
    """The paper's score ``v = v1 + v2 + v3`` of every cell.

    Args:
        obstacles: bool ``(H, W)``.
        path: the victim's clean path, start to goal, as ``(row, col)`` cells.
        theta1, theta2: peak distances of ``v1`` and ``v2`` (cells, > 0).
        omega3: weight of the distance to the goal (>= 0).

    Returns:
        float64 ``(H, W)``: the score of each candidate cell; 0 on the path
        and on obstacles.
    """
    check_scorer_params(theta1, theta2, omega3)
    obstacles = np.asarray(obstacles)
    if obstacles.ndim != 2:
        raise ValueError(f"obstacles must be (H, W), got shape {obstacles.shape}")
    obstacles = as_bool_cells(obstacles)
    arr = _as_path(path)
    h, w = obstacles.shape
    if (arr < 0).any() or (arr[:, 0] >= h).any() or (arr[:, 1] >= w).any():
        raise ValueError(f"path has cells outside the {h}x{w} grid")
    return vulnerability_scores_batch(obstacles[None], [arr], theta1=theta1, theta2=theta2, omega3=omega3)[0]


#: (path cell, grid cell) pairs per chunk of :func:`vulnerability_scores_batch`: about 1 MB arrays, which stay in cache.
_SCORE_CHUNK_ELEMENTS = 1 << 16


def vulnerability_scores_batch(
    obstacles: np.ndarray,
    paths: Sequence[Sequence[Sequence[int]]],
    *,
    theta1: float = DEFAULT_THETA1,
    theta2: float = DEFAULT_THETA2,
    omega3: float = DEFAULT_OMEGA3,
) -> np.ndarray:
    """:func:`vulnerability_scores` of many maps at once, with the same numbers bit for bit.

    The one implementation of the score (:func:`vulnerability_scores` is this
    with one map). The paths are concatenated, deduplicated and their turning
    points found in one pass; the distances from every grid cell to every
    path cell (and turning point) of a chunk of maps are taken at once and
    reduced per map with ``np.minimum.reduceat``. Every elementwise step is
    the single-map expression on the same integers, so no value depends on
    the batch.

    Args:
        obstacles: bool ``(N, H, W)``.
        paths: the victim's clean path on each map, ``(L_i, 2)`` cells.
        theta1, theta2, omega3: as in :func:`vulnerability_scores`.

    Returns:
        float64 ``(N, H, W)``.
    """
    check_scorer_params(theta1, theta2, omega3)
    obstacles = np.asarray(obstacles)
    if obstacles.ndim != 3 or obstacles.dtype != np.bool_:
        raise ValueError(f"obstacles must be a bool (N, H, W) array, got {obstacles.dtype} {obstacles.shape}")
    n, h, w = obstacles.shape
    arrs = [np.asarray(p, dtype=np.int64) for p in paths]
    if len(arrs) != n:
        raise ValueError(f"paths must hold one path per map ({n}), got {len(arrs)}")
    for i, arr in enumerate(arrs):
        if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
            raise ValueError(f"path {i} must be a non-empty sequence of (row, col) cells, got shape {arr.shape}")
    out = np.zeros((n, h, w), dtype=np.float64)
    if n == 0:
        return out
    cells = np.concatenate(arrs)
    which = np.repeat(np.arange(n), [len(a) for a in arrs])
    # A blocked move repeats a cell; it is not a step of the path (as _as_path).
    keep = np.ones(len(cells), dtype=bool)
    keep[1:] = (cells[1:] != cells[:-1]).any(axis=1) | (which[1:] != which[:-1])
    cells, which = cells[keep], which[keep]
    if (cells < 0).any() or (cells[:, 0] >= h).any() or (cells[:, 1] >= w).any():
        raise ValueError(f"path has cells outside the {h}x{w} grid")
    counts = np.bincount(which, minlength=n)
    first = np.cumsum(counts) - counts
    pos = np.arange(len(cells)) - first[which]
    goals = cells[first + counts - 1]
    # Turning points (as turning_points): x_j, 0 < j < L - 1, where x_{j+1} - x_j differs from x_j - x_{j-1}.
    inner = (pos > 0) & (pos < counts[which] - 1)
    idx = np.flatnonzero(inner)
    turn = np.zeros(len(cells), dtype=bool)
    turn[idx] = ((cells[idx + 1] - cells[idx]) != (cells[idx] - cells[idx - 1])).any(axis=1)
    rows, cols = np.mgrid[0:h, 0:w]
    grid = np.stack([rows.ravel(), cols.ravel()], axis=1)  # (HW, 2)
    flat = out.reshape(n, h * w)
    # Chunks of whole maps, about _SCORE_CHUNK_ELEMENTS (path cell, grid cell) pairs each, bound the memory.
    ends = np.cumsum(counts)
    bounds = [0]
    while bounds[-1] < n:
        budget = (ends[bounds[-1] - 1] if bounds[-1] else 0) + _SCORE_CHUNK_ELEMENTS // (h * w)
        bounds.append(max(bounds[-1] + 1, int(np.searchsorted(ends, budget, side="right"))))
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        a, b = first[lo], ends[hi - 1]
        # Each map's minimum over its own path cells: rows of one map are contiguous, so reduceat takes it.
        sq = ((grid[None, :, :] - cells[a:b, None, :]) ** 2).sum(axis=2)
        d1 = np.sqrt(np.minimum.reduceat(sq, first[lo:hi] - a, axis=0))
        v = np.exp(-(d1**2) / (2 * theta1**2)) * d1
        t = turn[a:b]
        m = which[a:b][t]
        if len(m):
            cheb = np.abs(grid[None, :, :] - cells[a:b][t][:, None, :]).max(axis=2)
            starts = np.flatnonzero(np.r_[True, m[1:] != m[:-1]])
            d2 = np.minimum.reduceat(cheb, starts, axis=0)
            turned = m[starts] - lo
            v[turned] = v[turned] + np.exp(-(d2**2) / (2 * theta2**2)) * d2
        d3 = np.abs(grid[None, :, :] - goals[lo:hi, None, :]).max(axis=2)
        flat[lo:hi] = v + omega3 * d3
    out[obstacles] = 0.0
    out[which, cells[:, 0], cells[:, 1]] = 0.0
    return out


def candidate_masks(
    obstacles: np.ndarray, starts: np.ndarray, goals: np.ndarray, paths: Sequence[Sequence[Sequence[int]]]
) -> np.ndarray:
    """The attack's candidate cells Y of many maps: free, not on the victim's clean path, not the start or goal.

    This is the one definition of the candidate set; every strategy and search
    draws from it. (The start is the path's first cell; the goal is excluded
    also where the victim's path does not reach it.)

    Args:
        obstacles: bool ``(N, H, W)``; starts, goals: int ``(N, 2)``.
        paths: the victim's clean path on each map, ``(L_i, 2)`` cells.

    Returns:
        bool ``(N, H, W)``.
    """
    mask = ~np.asarray(obstacles, dtype=bool)
    n = len(mask)
    arrs = [np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in paths]
    if len(arrs) != n:
        raise ValueError(f"paths must hold one path per map ({n}), got {len(arrs)}")
    cells = np.concatenate([np.zeros((0, 2), np.int64), *arrs])
    which = np.repeat(np.arange(n), [len(a) for a in arrs])
    mask[which, cells[:, 0], cells[:, 1]] = False
    rows = np.arange(n)
    starts = np.asarray(starts, dtype=np.int64)
    goals = np.asarray(goals, dtype=np.int64)
    mask[rows, starts[:, 0], starts[:, 1]] = False
    mask[rows, goals[:, 0], goals[:, 1]] = False
    return mask


def candidate_mask(grid_map: GridMap, path: Sequence[Sequence[int]]) -> np.ndarray:
    """bool ``(H, W)``: the candidate cells of one map (see :func:`candidate_masks`)."""
    return candidate_masks(grid_map.obstacles[None], np.array([grid_map.start]), np.array([grid_map.goal]), [path])[0]


def rank_candidates(scores: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """All cells of ``mask`` ordered by score, highest first; ties by row, then column.

    Returns int64 ``(M, 2)``.
    """
    flat = np.flatnonzero(mask.ravel())
    order = np.lexsort((flat, -scores.ravel()[flat]))  # last key is primary
    return np.stack(np.divmod(flat[order], scores.shape[1]), axis=1)


def top_candidates(scores: np.ndarray, k: int = 5, mask: np.ndarray | None = None) -> np.ndarray:
    """The ``k`` cells with the largest score, as int64 ``(min(k, M), 2)``.

    Candidates are the cells of ``mask`` (default: cells with a positive
    score, which are exactly the free cells off the path). Ties go to the
    smaller row, then the smaller column, so the result is deterministic.
    """
    check_int("k", k, minimum=1)
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2:
        raise ValueError(f"scores must be a 2-D (H, W) array, got shape {scores.shape}")
    if np.isnan(scores).any():
        raise ValueError("scores must not contain NaN")
    if mask is None:
        mask = scores > 0
    mask = np.asarray(mask)
    if mask.shape != scores.shape or mask.dtype != np.bool_:
        raise ValueError(f"mask must be a bool array of the scores' shape {scores.shape}, "
                         f"got {mask.dtype} {mask.shape}")
    return rank_candidates(scores, mask)[:k]
