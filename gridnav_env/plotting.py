"""Matplotlib pictures of maps: obstacles, start and goal, paths, marked and added cells; the ``human`` window.

:func:`plot_map` draws with matplotlib's object-oriented API only, so it
selects no backend and leaves pyplot's global state alone. :class:`MapViewer`
is the window of ``render_mode="human"`` (pyplot, whatever backend matplotlib
chose: a window on a desktop, nothing visible under ``Agg``).
"""

from __future__ import annotations

from typing import Sequence

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from .grid import GridMap
from .rendering import FREE, GOAL, OBSTACLE

#: Colour of obstacles added by an attack.
ADDED = np.array([150, 90, 200], dtype=np.uint8)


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
        ax: an axis to draw on; when None, one on a new ``matplotlib.figure.Figure``
            (no pyplot, no backend: save it with ``ax.figure.savefig``).
        title: the axis title.

    Returns:
        The matplotlib axis.
    """
    if ax is None:
        ax = Figure(figsize=(4, 4)).subplots()
    h, w = grid_map.shape
    image = np.where(grid_map.obstacles[..., None], OBSTACLE, FREE).astype(np.uint8)
    if added is not None:
        for r, c in added:
            image[int(r), int(c)] = ADDED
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


__all__ = ["MapViewer", "plot_map"]
