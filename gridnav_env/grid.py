"""The grid world of the VIN authors: cells, actions, the move rule and maps.

Cells are ``(row, col)`` with numpy ``[row, col]`` indexing, row 0 at the top.
Obstacles are a boolean ``(H, W)`` array whose one-cell border is always
obstacle. This module is the one definition of the world's rules: the action
table, the move rule (:func:`move`; :func:`move_one` is its scalar form for the
single environment's step), path cost and its tolerance, and reachability.
Everything else in the project imports them from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from scipy import ndimage

from .checks import is_int

#: Row/column deltas of the eight actions, in the authors' order.
ACTIONS: np.ndarray = np.array(
    [(-1, 0), (1, 0), (0, 1), (0, -1), (-1, 1), (-1, -1), (1, 1), (1, -1)],
    dtype=np.int64,
)
ACTIONS.setflags(write=False)

#: Names of the actions, index-aligned with :data:`ACTIONS`.
ACTION_NAMES: tuple[str, ...] = ("N", "S", "E", "W", "NE", "NW", "SE", "SW")

#: Cost of a diagonal move; a straight move costs 1.
DIAGONAL_COST: float = math.sqrt(2.0)

#: Cost of each action: 1 for a straight move, sqrt(2) for a diagonal one.
ACTION_COSTS: np.ndarray = np.where(np.abs(ACTIONS).sum(axis=1) == 2, DIAGONAL_COST, 1.0)
ACTION_COSTS.setflags(write=False)

#: Two path costs closer than this are equal (sums of 1 and sqrt(2) taken in
#: different orders differ in the last bits).
COST_TOLERANCE: float = 1e-9

NUM_ACTIONS: int = len(ACTIONS)

Cell = tuple[int, int]


def move(obstacles: np.ndarray, cells: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Apply the move rule to a batch of agents.

    The target is ``cell + ACTIONS[action]``; when it lies outside the grid or
    on an obstacle the agent stays. Only the target is checked, so a diagonal
    move between two obstacles is allowed.

    Args:
        obstacles: bool ``(H, W)`` shared by all agents, or ``(B, H, W)``, one
            map per agent.
        cells: int ``(B, 2)`` current cells.
        actions: int ``(B,)`` actions in ``0..7``.

    Returns:
        int ``(B, 2)`` next cells.
    """
    cells = np.asarray(cells, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    if actions.min(initial=0) < 0 or actions.max(initial=0) >= NUM_ACTIONS:
        raise ValueError(f"actions must lie in 0..{NUM_ACTIONS - 1}, got {actions!r}")
    h, w = obstacles.shape[-2:]
    target = cells + ACTIONS[actions]
    inside = (target[:, 0] >= 0) & (target[:, 0] < h) & (target[:, 1] >= 0) & (target[:, 1] < w)
    r = np.clip(target[:, 0], 0, h - 1)
    c = np.clip(target[:, 1], 0, w - 1)
    if obstacles.ndim == 2:
        blocked = obstacles[r, c]
    else:
        blocked = obstacles[np.arange(len(cells)), r, c]
    ok = inside & ~blocked
    return np.where(ok[:, None], target, cells)


def move_one(obstacles: np.ndarray, cell: Cell, action: int) -> tuple[Cell, bool]:
    """:func:`move` for one agent in plain Python: ``(next cell, whether the move was blocked)``.

    The single environment's step calls this; a test checks it against
    :func:`move` on every cell and action of random maps.
    """
    dr, dc = _ACTION_TUPLES[action]
    r, c = cell[0] + dr, cell[1] + dc
    h, w = obstacles.shape
    if 0 <= r < h and 0 <= c < w and not obstacles[r, c]:
        return (r, c), False
    return (cell[0], cell[1]), True


_ACTION_TUPLES: tuple[Cell, ...] = tuple((int(dr), int(dc)) for dr, dc in ACTIONS)


def path_costs(trajectory: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Path cost of each of a batch of trajectories.

    Args:
        trajectory: int ``(B, T + 1, 2)`` cells, consecutive cells one move
            apart or equal (a blocked move).
        steps: int ``(B,)`` moves of each; later entries are ignored.

    Returns:
        float64 ``(B,)``: 1 per straight move, sqrt(2) per diagonal, 0 per blocked move.
    """
    d = np.abs(np.diff(np.asarray(trajectory), axis=1)).sum(axis=2)
    valid = np.arange(d.shape[1])[None, :] < np.asarray(steps)[:, None]
    return (((d == 1) * 1.0 + (d == 2) * DIAGONAL_COST) * valid).sum(axis=1)


def path_cost(cells: Sequence[Sequence[int]]) -> float:
    """Cost of one path given as consecutive cells (see :func:`path_costs`).

    Raises:
        ValueError: two consecutive cells are not neighbours.
    """
    arr = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if (np.abs(np.diff(arr, axis=0)) > 1).any():
        raise ValueError("path cells must be neighbours (one move apart)")
    return float(path_costs(arr[None], np.array([len(arr) - 1]))[0])


#: Free cells are joined to their eight neighbours: the move rule checks only
#: the target, so every free neighbour, diagonal ones included, is reachable.
EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


def connected(obstacles: np.ndarray, a: Sequence[int], b: Sequence[int]) -> bool:
    """Whether an agent at free cell ``a`` can reach free cell ``b`` under the move rule."""
    labels, _ = ndimage.label(~np.asarray(obstacles, dtype=bool), structure=EIGHT_CONNECTED)
    la, lb = labels[int(a[0]), int(a[1])], labels[int(b[0]), int(b[1])]
    return bool(la != 0 and la == lb)


def as_bool_cells(arr: np.ndarray, name: str = "obstacles") -> np.ndarray:
    """``arr`` as bool: a bool array as it is, an integer array of only 0 and 1 cast; anything else refused.

    A float map cast to bool would make every nonzero value an obstacle (and 0.5 is not a cell state).
    """
    if arr.dtype == np.bool_:
        return arr
    if not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(f"{name} must be a bool or 0/1 integer array, got dtype {arr.dtype}")
    if not np.isin(arr, (0, 1)).all():
        raise ValueError(f"{name} must hold only 0 and 1, got values {np.unique(arr)[:10]}")
    return arr.astype(bool)


def validate_obstacles(obstacles: object, name: str = "obstacles") -> np.ndarray:
    """Return ``obstacles`` as a read-only bool ``(H, W)`` array, or raise.

    Accepts bool arrays and integer arrays holding only 0 and 1. The grid must
    be at least 3x3 and its one-cell border must be obstacle.
    """
    arr = np.asarray(obstacles)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (H, W) array, got shape {arr.shape}")
    if arr.shape[0] < 3 or arr.shape[1] < 3:
        raise ValueError(f"{name} must be at least 3x3, got shape {arr.shape}")
    arr = as_bool_cells(arr, name)
    border = np.ones(arr.shape, dtype=bool)
    border[1:-1, 1:-1] = False
    if not arr[border].all():
        raise ValueError(f"{name} must have an obstacle on every border cell")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def _as_cell(value: object, name: str, shape: tuple[int, int]) -> Cell:
    """``value`` as a ``(row, col)`` tuple of Python ints inside the grid.

    Only integers are cells: floats, strings and bools are refused rather than
    truncated (``(1.7, 1.2)`` is not ``(1, 1)``).
    """
    if isinstance(value, np.ndarray):
        ok = value.shape == (2,) and np.issubdtype(value.dtype, np.integer)
        items = value.tolist() if ok else []
    else:
        ok = isinstance(value, (tuple, list)) and len(value) == 2 and all(is_int(v) for v in value)
        items = list(value) if ok else []
    if not ok:
        raise TypeError(f"{name} must be a (row, col) pair of integers, got {value!r}")
    r, c = int(items[0]), int(items[1])
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise ValueError(f"{name} {(r, c)} lies outside the {shape[0]}x{shape[1]} grid")
    return (r, c)


def with_border(obstacles: np.ndarray) -> np.ndarray:
    """Return a copy of bool ``(..., H, W)`` obstacles with the border set."""
    out = np.array(obstacles, dtype=bool, copy=True)
    out[..., 0, :] = True
    out[..., -1, :] = True
    out[..., :, 0] = True
    out[..., :, -1] = True
    return out


@dataclass(frozen=True, eq=False)
class GridMap:
    """One navigation problem: obstacles, a start and a goal.

    An immutable value: the obstacle array is read-only, and
    :meth:`with_obstacles` returns a new map. Construction validates the
    arguments: :class:`TypeError` for a start or goal that is not a pair of
    integers, :class:`ValueError` for one that is outside the grid or on an
    obstacle, for a start equal to the goal, and for a start that cannot reach the
    goal (checked unless ``check_reachable=False`` is passed to
    :meth:`create`).

    Attributes:
        obstacles: bool ``(H, W)``, True for an obstacle.
        start: ``(row, col)`` of the agent's first cell.
        goal: ``(row, col)`` of the goal.
    """

    obstacles: np.ndarray
    start: Cell
    goal: Cell

    def __post_init__(self) -> None:
        obstacles = validate_obstacles(self.obstacles)
        start = _as_cell(self.start, "start", obstacles.shape)
        goal = _as_cell(self.goal, "goal", obstacles.shape)
        if obstacles[start]:
            raise ValueError(f"start {start} is on an obstacle")
        if obstacles[goal]:
            raise ValueError(f"goal {goal} is on an obstacle")
        if start == goal:
            raise ValueError(f"start and goal must differ, both are {start}")
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)

    @classmethod
    def create(
        cls,
        obstacles: object,
        start: Sequence[int],
        goal: Sequence[int],
        *,
        check_reachable: bool = True,
    ) -> "GridMap":
        """Build a map and, by default, check that the goal is reachable."""
        grid_map = cls(np.asarray(obstacles), start, goal)  # type: ignore[arg-type]
        if check_reachable and not grid_map.is_solvable():
            raise ValueError(f"goal {grid_map.goal} cannot be reached from start {grid_map.start}")
        return grid_map

    @property
    def shape(self) -> tuple[int, int]:
        return self.obstacles.shape  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Side length of a square map (its height otherwise)."""
        return self.obstacles.shape[0]

    def is_solvable(self) -> bool:
        """Whether the goal can be reached from the start."""
        return connected(self.obstacles, self.start, self.goal)

    def with_obstacles(self, cells: Iterable[Sequence[int]]) -> "GridMap":
        """Return a new map with obstacles added at ``cells``.

        Raises:
            ValueError: a cell is outside the grid, or is the start or goal.
        """
        obstacles = np.array(self.obstacles, copy=True)
        for i, cell in enumerate(cells):
            r, c = _as_cell(cell, f"cells[{i}]", self.shape)
            if (r, c) == self.start or (r, c) == self.goal:
                raise ValueError(f"cells[{i}] {(r, c)} is the start or the goal; they must stay free")
            obstacles[r, c] = True
        return GridMap(obstacles, self.start, self.goal)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GridMap):
            return NotImplemented
        return (
            self.start == other.start
            and self.goal == other.goal
            and np.array_equal(self.obstacles, other.obstacles)
        )

    def __hash__(self) -> int:
        return hash((self.start, self.goal, self.obstacles.tobytes(), self.obstacles.shape))

    def __repr__(self) -> str:
        h, w = self.shape
        density = float(self.obstacles[1:-1, 1:-1].mean())
        return f"GridMap({h}x{w}, start={self.start}, goal={self.goal}, interior_density={density:.3f})"
