"""Pictures of maps: ``rgb_array`` frames in plain numpy, ``ansi`` text, and matplotlib figures."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .grid import GridMap

FREE = np.array([255, 255, 255], dtype=np.uint8)
OBSTACLE = np.array([40, 40, 40], dtype=np.uint8)
GOAL = np.array([40, 170, 60], dtype=np.uint8)
AGENT = np.array([220, 50, 40], dtype=np.uint8)
GRID_LINE = np.array([210, 210, 210], dtype=np.uint8)


def map_frame(grid_map: GridMap, cell_pixels: int = 8) -> np.ndarray:
    """The frame of a map without the agent: uint8 ``(H * px, W * px, 3)``."""
    h, w = grid_map.shape
    cells = np.where(grid_map.obstacles[..., None], OBSTACLE, FREE)
    cells[grid_map.goal] = GOAL
    frame = np.repeat(np.repeat(cells, cell_pixels, axis=0), cell_pixels, axis=1)
    if cell_pixels >= 4:
        frame[::cell_pixels] = np.where(frame[::cell_pixels] == FREE, GRID_LINE, frame[::cell_pixels])
        frame[:, ::cell_pixels] = np.where(frame[:, ::cell_pixels] == FREE, GRID_LINE, frame[:, ::cell_pixels])
    return frame


_frame_cache: dict[tuple[int, int], tuple[GridMap, np.ndarray]] = {}


def render_rgb(grid_map: GridMap, agent: Sequence[int], cell_pixels: int = 8) -> np.ndarray:
    """A frame with the agent drawn: uint8 ``(H * px, W * px, 3)``.

    The map's frame is cached (one per ``cell_pixels``), so a frame of the
    same map costs one copy and one painted tile.
    """
    key = (id(grid_map), cell_pixels)
    cached = _frame_cache.get(key)
    if cached is None or cached[0] is not grid_map:
        _frame_cache.clear()
        cached = (grid_map, map_frame(grid_map, cell_pixels))
        _frame_cache[key] = cached
    frame = cached[1].copy()
    r, c = int(agent[0]), int(agent[1])
    m = max(cell_pixels // 6, 0)
    frame[r * cell_pixels + m : (r + 1) * cell_pixels - m, c * cell_pixels + m : (c + 1) * cell_pixels - m] = AGENT
    return frame


def render_ansi(grid_map: GridMap, agent: Sequence[int] | None = None) -> str:
    """The map as text: ``#`` obstacle, ``.`` free, ``G`` goal, ``A`` agent."""
    chars = np.where(grid_map.obstacles, "#", ".")
    chars[grid_map.goal] = "G"
    if agent is not None:
        chars[int(agent[0]), int(agent[1])] = "A"
    return "\n".join("".join(row) for row in chars) + "\n"


def plot_map(
    grid_map: GridMap,
    paths: dict[str, Sequence[Sequence[int]]] | Sequence[Sequence[Sequence[int]]] | None = None,
    marked: Sequence[Sequence[int]] | None = None,
    *,
    marked_label: str = "marked",
    added: Sequence[Sequence[int]] | None = None,
    ax=None,
    title: str | None = None,
):
    """Draw a map with paths and marked cells on a matplotlib axis.

    Args:
        grid_map: the map.
        paths: paths as lists of ``(row, col)``; a dict gives each a legend label.
        marked: cells to mark with crosses (for example attack candidates).
        marked_label: legend label of the marked cells.
        added: cells drawn as added obstacles (a distinct colour).
        ax: an axis to draw on; a new figure is made when None.
        title: the axis title.

    Returns:
        The matplotlib axis.
    """
    import matplotlib

    if ax is None:
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(4, 4))
    h, w = grid_map.shape
    image = np.where(grid_map.obstacles[..., None], OBSTACLE, FREE).astype(np.uint8)
    if added is not None:
        for r, c in added:
            image[int(r), int(c)] = (150, 90, 200)
    ax.imshow(image, interpolation="nearest")
    if paths is not None:
        items = paths.items() if isinstance(paths, dict) else ((None, p) for p in paths)
        for label, path in items:
            arr = np.asarray(path).reshape(-1, 2)
            ax.plot(arr[:, 1], arr[:, 0], "-", lw=2, label=label)
    if marked is not None and len(marked):
        arr = np.asarray(marked).reshape(-1, 2)
        ax.plot(arr[:, 1], arr[:, 0], "x", color="tab:red", ms=8, mew=2, label=marked_label)
    ax.plot(grid_map.start[1], grid_map.start[0], "o", color="tab:blue", ms=8, label="start")
    ax.plot(grid_map.goal[1], grid_map.goal[0], "*", color=tuple(GOAL / 255), ms=14, label="goal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    if title:
        ax.set_title(title, fontsize=9)
    return ax
