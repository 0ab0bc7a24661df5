"""Imitation data for the VIN: expert trajectories from random starts, grouped by map."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gridnav_env.datasets import MapDataset
from gridnav_env.grid import move
from gridnav_env.planning import distances_to_goal_batch, expert_actions_batch


@dataclass
class ImitationData:
    """Labelled states of a set of maps, sorted by map.

    Attributes:
        maps: the maps.
        map_index: int64 ``(N,)``, the map of each state.
        cells: int64 ``(N, 2)`` agent cells.
        actions: int64 ``(N,)`` the expert's action there.
        offsets: int64 ``(len(maps) + 1,)``; states of map i are
            ``offsets[i]:offsets[i + 1]``.
    """

    maps: MapDataset
    map_index: np.ndarray
    cells: np.ndarray
    actions: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)


def expert_trajectory_states(
    maps: MapDataset, starts_per_map: int, rng: np.random.Generator, *, include_start: bool = False
) -> ImitationData:
    """States and expert actions on the optimal trajectories of random starts.

    Per map, ``starts_per_map`` start cells are drawn uniformly (with
    replacement) from the free cells that reach the goal, other than the goal;
    every state of each start's optimal trajectory before the goal is
    labelled with the expert's action, as in the VIN paper's data. With
    ``include_start`` the first of them is the map's own start instead (the
    trajectory an attack on that problem is about).
    """
    if starts_per_map < 1:
        raise ValueError(f"starts_per_map must be at least 1, got {starts_per_map}")
    dist = distances_to_goal_batch(maps.obstacles, maps.goals)
    labels = expert_actions_batch(maps.obstacles, maps.goals, dist)
    n, h, w = labels.shape
    # Draw starts: a random key per labelled cell, the top-k keys per map
    # would sample without replacement; with replacement we sample ranks.
    flat = labels.reshape(n, -1) >= 0
    counts = flat.sum(axis=1)
    ranks = (rng.random((n, starts_per_map)) * counts[:, None]).astype(np.int64)
    order = np.argsort(~flat, axis=1, kind="stable")  # labelled cells first
    start_flat = np.take_along_axis(order, ranks, axis=1)
    if include_start:
        start_flat[:, 0] = maps.starts[:, 0] * w + maps.starts[:, 1]
    map_of = np.repeat(np.arange(n), starts_per_map)
    pos = np.stack(np.divmod(start_flat.reshape(-1), w), axis=1)
    states_map, states_cell, states_action = [], [], []
    active = labels[map_of, pos[:, 0], pos[:, 1]] >= 0  # a start that cannot reach the goal labels nothing
    while active.any():
        m = map_of[active]
        p = pos[active]
        a = labels[m, p[:, 0], p[:, 1]]
        states_map.append(m)
        states_cell.append(p)
        states_action.append(a)
        pos[active] = move(maps.obstacles[m], p, a)
        still = labels[map_of, pos[:, 0], pos[:, 1]] >= 0
        active &= still
    map_index = np.concatenate(states_map)
    cells = np.concatenate(states_cell)
    actions = np.concatenate(states_action)
    order = np.argsort(map_index, kind="stable")
    map_index, cells, actions = map_index[order], cells[order], actions[order]
    offsets = np.searchsorted(map_index, np.arange(n + 1))
    return ImitationData(maps, map_index, cells, actions, offsets)
