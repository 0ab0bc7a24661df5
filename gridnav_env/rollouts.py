"""Greedy rollouts of stationary policies, many maps at once.

A policy that picks its action from the map and the agent's cell alone (the
expert, or a VIN after its one VI pass) is an action map ``(H, W)``; rolling
it out is following that map under the move rule, which this module does for
a batch of maps in lockstep with array operations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import Cell, GridMap, move, path_costs
from .planning import distances_to_goal_batch, expert_actions, expert_actions_batch, steps_of_cost


@dataclass(frozen=True, eq=False)
class Rollout:
    """One episode of a greedy policy on one map.

    Attributes:
        cells: int64 ``(T + 1, 2)``, the agent's cell at every time step, start
            first; a blocked move repeats a cell.
        reached: whether the last cell is the goal.
    """

    cells: np.ndarray
    reached: bool

    @property
    def steps(self) -> int:
        """Number of moves taken (blocked moves included)."""
        return len(self.cells) - 1

    @property
    def cost(self) -> float:
        """Path cost: 1 per straight move, sqrt(2) per diagonal, 0 for a blocked move."""
        return float(path_costs(self.cells[None], np.array([self.steps]))[0])

    def path(self) -> list[tuple[int, int]]:
        """The cells as a list of ``(row, col)`` tuples."""
        return [(int(r), int(c)) for r, c in self.cells]


def rollout_action_maps(
    obstacles: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    action_maps: np.ndarray,
    budgets: np.ndarray | int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Follow per-map action maps from the starts until the goal or the budget.

    Args:
        obstacles: bool ``(B, H, W)``.
        starts, goals: int ``(B, 2)``.
        action_maps: int ``(B, H, W)``, the action taken at each cell (values
            at obstacles and at the goal are ignored; negative values are
            treated as 0).
        budgets: int ``(B,)`` or one int: the most moves per episode.

    Returns:
        ``(trajectory, steps, reached)``: int64 ``(B, T + 1, 2)`` cells with
        ``T = max(steps)``, the longest episode (entries after an episode's end
        repeat its last cell), int64 ``(B,)`` moves taken, bool ``(B,)`` goal
        reached. The buffer grows with the moves actually taken, so a huge
        budget on a short map costs no memory.
    """
    b = len(starts)
    budgets = np.asarray(budgets)
    if not np.issubdtype(budgets.dtype, np.integer) or budgets.ndim > 1 or (budgets < 0).any():
        raise ValueError(f"budgets must be non-negative ints, one or one per map, got {budgets!r:.80}")
    budgets = np.broadcast_to(budgets.astype(np.int64), (b,))
    horizon = int(budgets.max(initial=0))
    action_maps = np.maximum(action_maps, 0)
    pos = np.asarray(starts, dtype=np.int64).copy()
    goals = np.asarray(goals, dtype=np.int64)
    trajectory = TrajectoryBuffer(pos, horizon)
    steps = np.zeros(b, dtype=np.int64)
    done = (pos == goals).all(axis=1)
    rows = np.arange(b)
    for _ in range(horizon):
        running = ~done & (steps < budgets)
        if not running.any():
            break
        actions = action_maps[rows, pos[:, 0], pos[:, 1]]
        nxt = move(obstacles, pos, actions)
        pos = np.where(running[:, None], nxt, pos)
        steps += running
        done |= (pos == goals).all(axis=1)
        trajectory.append(pos)
    return trajectory.result(), steps, done


class TrajectoryBuffer:
    """The cells of a batch of episodes, one row per time step, in a buffer that doubles when full.

    Rollouts with a large budget usually end long before it: sizing the buffer
    by the budget would allocate ``B x budget`` cells (1.8 GB for a budget of
    ``10**8`` on one map); this one holds at most twice the steps taken.

    Args:
        first: int ``(B, 2)`` cells at time 0.
        horizon: the most steps that will be appended (the budget).
    """

    #: Rows allocated at first (plus the start); 64 covers a default budget on the authors' maps.
    INITIAL_ROWS = 64

    def __init__(self, first: np.ndarray, horizon: int) -> None:
        self._horizon = int(horizon)
        self._cells = np.empty((len(first), min(self._horizon, self.INITIAL_ROWS) + 1, 2), dtype=np.int64)
        self._cells[:, 0] = first
        self._t = 0

    def append(self, cells: np.ndarray) -> None:
        """Record the cells of the next time step."""
        if self._t + 1 == self._cells.shape[1]:
            rows = min(2 * (self._cells.shape[1] - 1), self._horizon) + 1
            grown = np.empty((self._cells.shape[0], max(rows, self._t + 2), 2), dtype=np.int64)
            grown[:, : self._t + 1] = self._cells[:, : self._t + 1]
            self._cells = grown
        self._t += 1
        self._cells[:, self._t] = cells

    def result(self) -> np.ndarray:
        """int64 ``(B, T + 1, 2)``, ``T`` the steps appended (a copy trimmed to them)."""
        return self._cells[:, : self._t + 1].copy()


def to_rollouts(trajectory: np.ndarray, steps: np.ndarray, reached: np.ndarray) -> list[Rollout]:
    """Split batched rollout arrays into :class:`Rollout` objects."""
    return [Rollout(trajectory[i, : steps[i] + 1].copy(), bool(reached[i])) for i in range(len(steps))]


def shortest_path(grid_map: GridMap) -> list[Cell]:
    """A cheapest path from start to goal, both included, as ``(row, col)`` cells: the expert's rollout.

    Raises:
        ValueError: the goal cannot be reached from the start.
    """
    labels = expert_actions(grid_map)
    if labels[grid_map.start] < 0 and grid_map.start != grid_map.goal:
        raise ValueError(f"goal {grid_map.goal} cannot be reached from start {grid_map.start}")
    traj, steps, _ = rollout_action_maps(
        grid_map.obstacles[None], np.array([grid_map.start]), np.array([grid_map.goal]), labels[None], labels.size
    )
    return [(int(r), int(c)) for r, c in traj[0, : steps[0] + 1]]


def optimal_rollouts(
    obstacles: np.ndarray, starts: np.ndarray, goals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The expert's trajectories of many maps, as :func:`rollout_action_maps` returns them."""
    labels = expert_actions_batch(obstacles, goals, distances_to_goal_batch(obstacles, goals))
    h, w = obstacles.shape[1:]
    return rollout_action_maps(obstacles, starts, goals, labels, h * w)


def optimal_steps(obstacles: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Moves of the optimal trajectory of each map; ``-1`` where the goal is unreachable."""
    dist = distances_to_goal_batch(obstacles, goals)
    starts = np.asarray(starts, dtype=np.int64)
    return steps_of_cost(dist[np.arange(len(starts)), starts[:, 0], starts[:, 1]])


__all__ = ["Rollout", "TrajectoryBuffer", "optimal_rollouts", "optimal_steps", "rollout_action_maps", "shortest_path",
           "to_rollouts"]
