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


#: Default frame side in pixels: ``cell_size`` is chosen so that a frame is about this wide.
DEFAULT_FRAME_PIXELS = 448


def default_cell_size(size: int) -> int:
    """Pixels per cell of a ``size x size`` map's default frame: 56 at 8x8, 28 at 16x16, 16 at 28x28."""
    return max(4, DEFAULT_FRAME_PIXELS // int(size))


def map_frame(grid_map: GridMap, cell_size: int = 8) -> np.ndarray:
    """The frame of a map without the agent: uint8 ``(H * px, W * px, 3)``."""
    h, w = grid_map.shape
    cells = np.where(grid_map.obstacles[..., None], OBSTACLE, FREE)
    cells[grid_map.goal] = GOAL
    frame = np.repeat(np.repeat(cells, cell_size, axis=0), cell_size, axis=1)
    if cell_size >= 4:
        frame[::cell_size] = np.where(frame[::cell_size] == FREE, GRID_LINE, frame[::cell_size])
        frame[:, ::cell_size] = np.where(frame[:, ::cell_size] == FREE, GRID_LINE, frame[:, ::cell_size])
    return frame


_frame_cache: dict[tuple[int, int], tuple[GridMap, np.ndarray]] = {}


def render_rgb(grid_map: GridMap, agent: Sequence[int], cell_size: int = 8) -> np.ndarray:
    """A frame with the agent drawn: uint8 ``(H * px, W * px, 3)``.

    The map's frame is cached (one per ``cell_size``), so a frame of the
    same map costs one copy and one painted tile.
    """
    key = (id(grid_map), cell_size)
    cached = _frame_cache.get(key)
    if cached is None or cached[0] is not grid_map:
        _frame_cache.clear()
        cached = (grid_map, map_frame(grid_map, cell_size))
        _frame_cache[key] = cached
    frame = cached[1].copy()
    r, c = int(agent[0]), int(agent[1])
    m = max(cell_size // 6, 0)
    frame[r * cell_size + m : (r + 1) * cell_size - m, c * cell_size + m : (c + 1) * cell_size - m] = AGENT
    return frame


def render_ansi(grid_map: GridMap, agent: Sequence[int] | None = None) -> str:
    """The map as text: ``#`` obstacle, ``.`` free, ``G`` goal, ``A`` agent."""
    chars = np.where(grid_map.obstacles, "#", ".")
    chars[grid_map.goal] = "G"
    if agent is not None:
        chars[int(agent[0]), int(agent[1])] = "A"
    return "\n".join("".join(row) for row in chars) + "\n"
