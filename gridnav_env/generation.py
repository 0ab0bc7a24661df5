"""The VIN authors' random map generator, seeded with ``numpy.random.Generator``.

Per map: draw the goal uniformly among interior cells; draw the number of
obstacles uniformly on ``1..max_obstacles``; each obstacle is a circle or a
rectangle with equal probability, its centre (circle) or top-left corner
(rectangle) uniform on the whole grid, its radius or its height and width
``ceil(U * max_obstacle_size)``; an obstacle that would cover the goal is
dropped; the border is added; a map where every obstacle was dropped is drawn
again. Then the start (below).

The authors drew their shapes with MATLAB's ``insertShape``, whose
rasterisation is not recorded, so each generator version is one reading of
it (:class:`gridnav_env.sizes.GeneratorSettings`):

* **Version 0** (``GridNav-*-v0``): a circle of radius ``r`` covers the cells
  within Euclidean distance ``r`` of its centre; a rectangle covers ``h x w``
  cells at 8x8 and 16x16 and ``(h + 1) x (w + 1)`` at 28x28, a reading chosen
  to match the 28x28 density alone (21.2% against the authors' 20.7%). Its
  28x28 texture is off: too few one- and two-cell obstacle components. The
  start is uniform among the cells, other than the goal, that reach the goal.
* **Version 1** (``GridNav-*-v1``, the default): rectangles cover ``h x w``
  cells at every size, and a circle covers the cells within ``r + 1/4`` of
  its centre (radius 1 a plus of 5 cells, radius 2 the 5x5 square less its
  corners, the shapes seen on the authors' 28x28 maps); the start is uniform
  among all free cells, and a problem whose start is the goal or cannot reach
  it is drawn again whole, as the authors' script skips such a map; an
  obstacle of no cell (the 0 x 0 rectangles of 8x8) counts as added, so an
  8x8 map may have no interior obstacle, as 9.4% of the authors' have. At 8x8
  and 16x16 the shapes are version 0's. ``gridnav texture`` measures each
  version against the authors' test sets (docs/environment.md).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from tqdm.auto import tqdm

from . import kernels
from .grid import EIGHT_CONNECTED, connected, with_border
from .sizes import (
    AUTHOR_SETTINGS,
    DEFAULT_GENERATOR_VERSION,
    GENERATOR_VERSIONS,
    SETTINGS_BY_VERSION,
    SUPPORTED_SIZES,
    GeneratorSettings,
    check_size,
    check_version,
    settings_for,
)


def sample_obstacles(rng: np.random.Generator, settings: GeneratorSettings) -> tuple[np.ndarray, tuple[int, int]]:
    """Draw one obstacle map and goal; returns bool ``(size, size)`` and ``(row, col)``.

    The obstacles are painted by :func:`gridnav_env.kernels.paint_obstacles`
    where numba is available, else as a stack of numpy masks; the two give the
    same map from the same draws.
    """
    n = settings.size
    while True:
        goal = (int(rng.integers(1, n - 1)), int(rng.integers(1, n - 1)))
        count = int(rng.integers(1, settings.max_obstacles + 1))
        is_circle = rng.random(count) < 0.5
        anchor = rng.integers(0, n, size=(count, 2))
        extent = np.ceil(rng.random((count, 2)) * settings.max_obstacle_size).astype(np.int64)
        if kernels.USE_NUMBA:
            obstacles = np.empty((n, n), dtype=bool)
            if kernels.paint_obstacles(is_circle, anchor, extent, int(settings.inclusive_rectangles),
                                       int(settings.wide_circles), int(settings.keep_empty_obstacles),
                                       goal[0], goal[1], obstacles):
                return obstacles, goal
            continue
        obstacles = _paint_with_masks(n, is_circle, anchor, extent, int(settings.inclusive_rectangles),
                                      int(settings.wide_circles), int(settings.keep_empty_obstacles), goal)
        if obstacles is not None:
            return obstacles, goal


def _paint_with_masks(
    n: int, is_circle: np.ndarray, anchor: np.ndarray, extent: np.ndarray, rect_extra: int, circle_extra: int,
    keep_empty: int, goal: tuple[int, int],
) -> np.ndarray | None:
    """The obstacles that spare ``goal``, with the border, as numpy masks; None if every obstacle was dropped.

    The numpy form of :func:`gridnav_env.kernels.paint_obstacles` (the same arguments).
    """
    rows = np.arange(n)[:, None]
    cols = np.arange(n)[None, :]
    ar = anchor[:, 0, None, None]
    ac = anchor[:, 1, None, None]
    circle = 16 * ((rows - ar) ** 2 + (cols - ac) ** 2) <= (4 * extent[:, 0, None, None] + circle_extra) ** 2
    sides = extent + rect_extra
    rect = (
        (rows >= ar)
        & (rows < ar + sides[:, 0, None, None])
        & (cols >= ac)
        & (cols < ac + sides[:, 1, None, None])
    )
    masks = np.where(is_circle[:, None, None], circle, rect)
    kept = (masks.any(axis=(1, 2)) | bool(keep_empty)) & ~masks[:, goal[0], goal[1]]
    if not kept.any():
        return None
    return with_border(masks[kept].any(axis=0))


def sample_start(rng: np.random.Generator, obstacles: np.ndarray, goal: tuple[int, int]) -> tuple[int, int] | None:
    """A uniform free cell, not the goal, that reaches the goal; None if there is none.

    The candidates are the goal's 8-connected component in row-major order,
    from :func:`gridnav_env.kernels.component_cells` where numba is available
    and the goal is free, else from ``ndimage.label``; one draw picks among them.
    """
    free_goal = obstacles.ndim == 2 and obstacles.dtype == np.bool_ and not obstacles[goal[0], goal[1]]
    if kernels.USE_NUMBA and free_goal:
        cells = np.empty((obstacles.size, 2), dtype=np.int64)
        count = kernels.component_cells(np.ascontiguousarray(obstacles), goal[0], goal[1], cells)
        if count == 0:
            return None
        r, c = cells[rng.integers(count)]
        return (int(r), int(c))
    labels, _ = ndimage.label(~obstacles, structure=EIGHT_CONNECTED)
    candidates = np.argwhere(labels == labels[goal])
    candidates = candidates[(candidates[:, 0] != goal[0]) | (candidates[:, 1] != goal[1])]
    if len(candidates) == 0:
        return None
    r, c = candidates[rng.integers(len(candidates))]
    return (int(r), int(c))


def sample_free_start(rng: np.random.Generator, obstacles: np.ndarray, goal: tuple[int, int]) -> tuple[int, int] | None:
    """A uniform free cell (the goal included) if it is not the goal and reaches it, else None (version 1's rule).

    One draw among the free cells in row-major order; the authors' script drew
    the start among all free cells and skipped a map whose start was the goal
    or could not reach it.
    """
    free = np.flatnonzero(~obstacles.ravel())
    r, c = divmod(int(free[rng.integers(len(free))]), obstacles.shape[1])
    if (r, c) == tuple(goal):
        return None
    if kernels.USE_NUMBA:
        cells = np.empty((obstacles.size, 2), dtype=np.int64)
        count = kernels.component_cells(np.ascontiguousarray(obstacles), goal[0], goal[1], cells)
        reaches = bool(((cells[:count, 0] == r) & (cells[:count, 1] == c)).any())
    else:
        reaches = connected(obstacles, (r, c), goal)
    return (r, c) if reaches else None


def sample_problem(
    rng: np.random.Generator, settings: GeneratorSettings
) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    """Draw one solvable problem: ``(obstacles, start, goal)``.

    Version 0 draws the start among the cells that reach the goal; version 1
    (``settings.redraw_unreachable_start``) draws it among all free cells and
    draws the whole problem again when it cannot reach the goal.
    """
    draw_start = sample_free_start if settings.redraw_unreachable_start else sample_start
    while True:
        obstacles, goal = sample_obstacles(rng, settings)
        start = draw_start(rng, obstacles, goal)
        if start is not None:
            return obstacles, start, goal


def generate_arrays(
    n: int, settings: GeneratorSettings, rng: np.random.Generator, progress: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` problems as arrays: obstacles ``(n, H, W)``, starts ``(n, 2)``, goals ``(n, 2)``."""
    obstacles = np.empty((n, settings.size, settings.size), dtype=bool)
    starts = np.empty((n, 2), dtype=np.int64)
    goals = np.empty((n, 2), dtype=np.int64)
    for i in tqdm(range(n), desc=f"generating {settings.size}x{settings.size} maps", unit="map", disable=not progress):
        obstacles[i], starts[i], goals[i] = sample_problem(rng, settings)
    return obstacles, starts, goals


# The sizes and their settings live in :mod:`gridnav_env.sizes` (no scipy); they are this module's names too.
__all__ = [
    "AUTHOR_SETTINGS", "DEFAULT_GENERATOR_VERSION", "GENERATOR_VERSIONS", "SETTINGS_BY_VERSION", "SUPPORTED_SIZES",
    "GeneratorSettings", "check_size", "check_version", "generate_arrays", "sample_free_start", "sample_obstacles",
    "sample_problem", "sample_start", "settings_for",
]
