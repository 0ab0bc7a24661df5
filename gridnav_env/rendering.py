"""Frames of maps for the environments' ``render``: ``rgb_array`` in plain numpy and ``ansi`` text.

Matplotlib figures of maps and paths are in :mod:`gridnav_env.plotting`, kept
apart so that importing the environment does not import matplotlib. :data:`PALETTE` is the package's one
colour legend (roles such as ``start``, ``goal``, ``added``), also as CSS hex (:data:`PALETTE_HEX`).
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

from .grid import GridMap

#: The package's one colour legend, role -> RGB (0-255): the ``rgb_array`` frames,
#: :func:`gridnav_env.plotting.plot_map`, every figure of :mod:`gridnav.figures`, ``gridnav quality`` and
#: ``gridnav leaderboard``, and the explorer page (as CSS hex, :data:`PALETTE_HEX`) draw each role in its colour.
#:
#: * ``free``, ``obstacle``, ``grid_line``: the map (white cells, dark grey obstacles, light grid lines in frames);
#: * ``added``: an obstacle an attack added (purple), ``removed``: an obstacle taken away (pale blue-grey);
#: * ``start``: the start and the agent (red: the agent's square in frames), ``goal``: the goal (green);
#: * ``clean_path``: the victim's path on the clean map (blue), ``attacked_path``: its path after the attack
#:   (orange), ``shortest_path``: a shortest path (Dijkstra; cyan);
#: * ``candidate``: cells an attack would try (its top-k, marked cells; magenta), ``query``: a cell being tried;
#: * ``not_fooled``, ``fooled_cost``, ``fooled_steps``, ``fooled_unreached``: what one added obstacle at a cell
#:   does (nothing; a costlier path only; at least 3 more moves; the goal no longer reached).
PALETTE: Mapping[str, tuple[int, int, int]] = MappingProxyType({
    "free": (255, 255, 255),
    "obstacle": (40, 40, 40),
    "grid_line": (210, 210, 210),
    "added": (150, 90, 200),
    "removed": (176, 190, 197),
    "start": (220, 50, 40),
    "goal": (40, 170, 60),
    "clean_path": (31, 119, 180),
    "attacked_path": (255, 127, 14),
    "shortest_path": (23, 190, 207),
    "candidate": (200, 0, 160),
    "query": (142, 36, 170),
    "not_fooled": (237, 237, 237),
    "fooled_cost": (252, 204, 115),
    "fooled_steps": (230, 90, 38),
    "fooled_unreached": (115, 13, 26),
})

#: :data:`PALETTE` as CSS colours, role -> ``"#rrggbb"``.
PALETTE_HEX: Mapping[str, str] = MappingProxyType({k: "#{:02x}{:02x}{:02x}".format(*v) for k, v in PALETTE.items()})


def palette_hex() -> dict[str, str]:
    """:data:`PALETTE` as CSS colours, role -> ``"#rrggbb"`` (a fresh dict: for JSON, a page's stylesheet)."""
    return dict(PALETTE_HEX)


def colour(role: str) -> tuple[float, float, float]:
    """The colour of ``role`` (a key of :data:`PALETTE`) as matplotlib's RGB floats in 0-1."""
    return tuple(c / 255 for c in PALETTE[role])


def _rgb(role: str) -> np.ndarray:
    return np.array(PALETTE[role], dtype=np.uint8)


FREE = _rgb("free")
OBSTACLE = _rgb("obstacle")
GOAL = _rgb("goal")
#: The agent's square in frames: the colour of the start (where it stands after ``reset``).
AGENT = _rgb("start")
GRID_LINE = _rgb("grid_line")
#: Colour of the obstacles an attack added (``add_obstacles``, ``ObstacleAttackWrapper``), apart from the map's own.
ADDED = _rgb("added")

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
