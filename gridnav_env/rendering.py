"""Frames of maps for the environments' ``render``: ``rgb_array`` in plain numpy and ``ansi`` text.

Matplotlib figures of maps and paths are in :mod:`gridnav_env.plotting`, kept
apart so that importing the environment does not import matplotlib.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .grid import GridMap

FREE = np.array([255, 255, 255], dtype=np.uint8)
OBSTACLE = np.array([40, 40, 40], dtype=np.uint8)
GOAL = np.array([40, 170, 60], dtype=np.uint8)
AGENT = np.array([220, 50, 40], dtype=np.uint8)
GRID_LINE = np.array([210, 210, 210], dtype=np.uint8)
#: Colour of the obstacles an attack added (``add_obstacles``, ``ObstacleAttackWrapper``), apart from the map's own.
ADDED = np.array([150, 90, 200], dtype=np.uint8)

#: The ``ansi`` characters: obstacle, added obstacle, free cell, goal, agent.
ANSI_OBSTACLE, ANSI_ADDED, ANSI_FREE, ANSI_GOAL, ANSI_AGENT = "#", "X", ".", "G", "A"


#: Default frame side in pixels: ``cell_size`` is chosen so that a frame is about this wide.
DEFAULT_FRAME_PIXELS = 448


def default_cell_size(size: int) -> int:
    """Pixels per cell of a ``size x size`` map's default frame: 56 at 8x8, 28 at 16x16, 16 at 28x28."""
    return max(4, DEFAULT_FRAME_PIXELS // int(size))


def added_mask(grid_map: GridMap, added: np.ndarray | None) -> np.ndarray | None:
    """``added`` checked against ``grid_map``: a bool ``(H, W)`` array marking obstacles of the map, or None.

    Raises:
        ValueError: ``added`` is not a bool array of the map's shape, or marks a cell that is no obstacle.
    """
    if added is None:
        return None
    added = np.asarray(added)
    if added.dtype != np.bool_ or added.shape != grid_map.shape:
        raise ValueError(f"added must be None or a bool array of the map's shape {grid_map.shape}, "
                         f"got {added.dtype} {added.shape}")
    stray = np.argwhere(added & ~grid_map.obstacles)
    if len(stray):
        raise ValueError(f"added must mark obstacles of the map only, got free cell {tuple(stray[0].tolist())}")
    return added


def map_frame(grid_map: GridMap, cell_size: int = 8, added: np.ndarray | None = None) -> np.ndarray:
    """The frame of a map without the agent: uint8 ``(H * px, W * px, 3)``.

    ``added`` (bool ``(H, W)``, or None) marks the obstacles an attack added: drawn in :data:`ADDED`, the
    map's own obstacles in :data:`OBSTACLE`.
    """
    added = added_mask(grid_map, added)
    cells = np.where(grid_map.obstacles[..., None], OBSTACLE, FREE)
    if added is not None:
        cells[added] = ADDED
    cells[grid_map.goal] = GOAL
    frame = np.repeat(np.repeat(cells, cell_size, axis=0), cell_size, axis=1)
    if cell_size >= 4:
        frame[::cell_size] = np.where(frame[::cell_size] == FREE, GRID_LINE, frame[::cell_size])
        frame[:, ::cell_size] = np.where(frame[:, ::cell_size] == FREE, GRID_LINE, frame[:, ::cell_size])
    return frame


_frame_cache: dict[tuple[int, int], tuple[GridMap, bytes | None, np.ndarray]] = {}


def render_rgb(
    grid_map: GridMap, agent: Sequence[int], cell_size: int = 8, added: np.ndarray | None = None
) -> np.ndarray:
    """A frame with the agent drawn: uint8 ``(H * px, W * px, 3)``.

    ``added`` marks the obstacles an attack added, as in :func:`map_frame`.
    The map's frame is cached (one per ``cell_size``), so a frame of the
    same map costs one copy and one painted tile.
    """
    key = (id(grid_map), cell_size)
    added_key = None if added is None else np.asarray(added).tobytes()
    cached = _frame_cache.get(key)
    if cached is None or cached[0] is not grid_map or cached[1] != added_key:
        _frame_cache.clear()
        cached = (grid_map, added_key, map_frame(grid_map, cell_size, added))
        _frame_cache[key] = cached
    frame = cached[2].copy()
    r, c = int(agent[0]), int(agent[1])
    m = max(cell_size // 6, 0)
    frame[r * cell_size + m : (r + 1) * cell_size - m, c * cell_size + m : (c + 1) * cell_size - m] = AGENT
    return frame


def render_ansi(grid_map: GridMap, agent: Sequence[int] | None = None, added: np.ndarray | None = None) -> str:
    """The map as text: ``#`` obstacle, ``X`` obstacle an attack added (``added``, as in :func:`map_frame`),
    ``.`` free, ``G`` goal, ``A`` agent."""
    added = added_mask(grid_map, added)
    chars = np.where(grid_map.obstacles, ANSI_OBSTACLE, ANSI_FREE)
    if added is not None:
        chars[added] = ANSI_ADDED
    chars[grid_map.goal] = ANSI_GOAL
    if agent is not None:
        chars[int(agent[0]), int(agent[1])] = ANSI_AGENT
    return "\n".join("".join(row) for row in chars) + "\n"
