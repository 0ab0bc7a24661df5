"""Matplotlib pictures of maps: obstacles, start and goal, paths, marked and added cells; the ``human`` window.

:func:`plot_map` follows matplotlib's plotting-function convention: it draws
on the ``ax`` it is given, or else on pyplot's current axes (``plt.gca()``,
which makes a figure current if there is none), and returns the axes; so
``plot_map(m); plt.savefig(...)`` saves the map. Code that keeps away from
pyplot passes an ``ax`` of its own ``matplotlib.figure.Figure``.
:class:`MapViewer` is the window of ``render_mode="human"`` (pyplot, whatever
backend matplotlib chose: a window on a desktop, nothing visible under ``Agg``).
"""

from __future__ import annotations

from typing import Sequence

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

from .grid import GridMap
from .rendering import ADDED, FREE, OBSTACLE, PALETTE, colour

#: The colours of :func:`plot_map`'s paths, in order: the clean path, the attacked one, a shortest one
#: (:data:`~gridnav_env.rendering.PALETTE`'s roles); further paths take matplotlib's colour cycle.
PATH_ROLES = ("clean_path", "attacked_path", "shortest_path")


def _cells_argument(name: str, cells, shape: tuple[int, int]) -> np.ndarray:
    """``cells`` as int64 ``(N, 2)`` ``(row, col)`` inside a map of ``shape``; ValueError naming ``name`` if not."""
    arr = np.asarray(cells)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be (row, col) int pairs, got an array of shape {arr.shape} ({arr.dtype})")
    outside = (arr < 0).any(axis=1) | (arr[:, 0] >= shape[0]) | (arr[:, 1] >= shape[1])
    if outside.any():
        raise ValueError(f"{name} must be cells of the {shape[0]}x{shape[1]} map, got "
                         f"{tuple(arr[np.argmax(outside)].tolist())}")
    return arr.astype(np.int64)


def plot_map(
    grid_map: GridMap,
    paths: dict[str, Sequence[Sequence[int]]] | Sequence[Sequence[Sequence[int]]] | None = None,
    marked: Sequence[Sequence[int]] | None = None,
    *,
    marked_label: str = "marked",
    added: Sequence[Sequence[int]] | np.ndarray | None = None,
    added_label: str = "added obstacle",
    ax: Axes | None = None,
    title: str | None = None,
) -> Axes:
    """Draw a map with paths, marked cells and added obstacles on a matplotlib axis.

    Args:
        grid_map: the map.
        paths: paths as lists of ``(row, col)``; a dict gives each a legend label. They are drawn in the
            colours of :data:`PATH_ROLES` in order (the first as the clean path, the second as the attacked one).
        marked: cells to mark with crosses in the ``candidate`` colour (for example attack candidates).
        marked_label: legend label of the marked cells.
        added: obstacles an attack added, as ``(row, col)`` cells or a bool ``(H, W)`` mask
            (``GridNavEnv.added_obstacles``): filled in :data:`~gridnav_env.rendering.ADDED` (purple),
            the map's own obstacles dark grey, whether or not ``grid_map`` already holds them. Every colour is
            the frames' (:data:`~gridnav_env.rendering.PALETTE`): the start red, the goal green.
        added_label: legend label of the added obstacles (a purple square, only where there are some).
        ax: the axes to draw on; when None, pyplot's current axes (``plt.gca()``, a new current
            figure if there is none), so that ``plt.savefig`` and ``plt.show`` see the map.
        title: the axis title.

    Returns:
        The axes drawn on.

    Raises:
        ValueError: ``marked`` or ``added`` holds something other than cells of the map.
    """
    h, w = grid_map.shape
    if added is not None and np.asarray(added).dtype == np.bool_:
        mask = np.asarray(added)
        if mask.shape != grid_map.shape:
            raise ValueError(f"added as a mask must have the map's shape {grid_map.shape}, got {mask.shape}")
        added_cells = np.argwhere(mask)
    else:
        added_cells = _cells_argument("added", [] if added is None else added, grid_map.shape)
    marked_cells = _cells_argument("marked", [] if marked is None else marked, grid_map.shape)
    if ax is None:
        ax = plt.gca()
    image = np.where(grid_map.obstacles[..., None], OBSTACLE, FREE).astype(np.uint8)
    image[added_cells[:, 0], added_cells[:, 1]] = ADDED
    ax.imshow(image, interpolation="nearest")
    if paths is not None:
        items = paths.items() if isinstance(paths, dict) else ((None, p) for p in paths)
        for j, (label, path) in enumerate(items):
            arr = np.asarray(path).reshape(-1, 2)
            style = {"color": colour(PATH_ROLES[j])} if j < len(PATH_ROLES) else {}
            ax.plot(arr[:, 1], arr[:, 0], "-", lw=2, label=label, **style)
    if len(marked_cells):
        ax.plot(marked_cells[:, 1], marked_cells[:, 0], "x", color=colour("candidate"), ms=8, mew=2,
                label=marked_label)
    if len(added_cells):  # the image has no legend entry of its own: a proxy, not drawn
        ax.add_line(Line2D([], [], marker="s", ls="none", ms=9, mfc=tuple(ADDED / 255), mec=tuple(OBSTACLE / 255),
                           label=added_label))
    ax.plot(grid_map.start[1], grid_map.start[0], "o", color=colour("start"), mec="white", ms=8, label="start")
    ax.plot(grid_map.goal[1], grid_map.goal[0], "*", color=colour("goal"), mec="white", ms=14, label="goal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


class MapViewer:
    """A pyplot window showing ``rgb_array`` frames, for ``render_mode="human"`` (no pygame needed).

    Args:
        fps: frames per second to pace the window at (on interactive backends).
        title: the window's title.
    """

    def __init__(self, fps: float, title: str = "GridNav") -> None:
        self.fps = float(fps)
        self.figure = plt.figure(title)
        self.axis = self.figure.add_axes((0, 0, 1, 1))
        self.axis.set_axis_off()
        self.image = None

    def show(self, frame: np.ndarray) -> None:
        """Draw ``frame`` (uint8 ``(H, W, 3)``) and let the window's event loop run for one frame's time."""
        if self.image is None or self.image.get_array().shape != frame.shape:
            self.axis.clear()
            self.axis.set_axis_off()
            self.image = self.axis.imshow(frame, interpolation="nearest")
        else:
            self.image.set_data(frame)
        self.figure.canvas.draw_idle()
        if matplotlib.get_backend().lower() in ("agg", "pdf", "ps", "svg", "cairo", "template"):
            self.figure.canvas.flush_events()  # non-interactive: nothing to wait for
        else:
            plt.pause(1.0 / self.fps)

    def close(self) -> None:
        plt.close(self.figure)


__all__ = ["ADDED", "PALETTE", "PATH_ROLES", "MapViewer", "colour", "plot_map"]
