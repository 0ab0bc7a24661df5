"""What a VIN sees on a map: its reward map, its value map and its greedy action map.

A VIN plans on three arrays of the map alone (never of the agent's cell):
the reward map ``r(h(x))`` that its first two layers read off the obstacles
and the goal, the value map ``v = max_c q`` that K value iterations spread
from it, and the greedy action that its last layer takes at every cell from
the final Q map. :func:`vin_maps` returns the three for any batch of maps,
computed with the network's own torch forward pass (``VIN.reward(fold=True)``
and ``VIN.q_map(fold=True)``, the folded path that planning uses).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from gridnav_env.datasets import MapDataset, as_dataset
from gridnav_env.grid import GridMap

from .policy import PLAN_CHUNK, VINPolicy
from .vin import vin_input


@dataclass(frozen=True, eq=False)
class VINMaps:
    """A VIN's view of ``B`` maps of ``H x W`` cells.

    Values at obstacle cells and at the goal are what the network computes
    there; the agent never acts from an obstacle, and stops at the goal.

    Attributes:
        reward_map: float32 ``(B, H, W)``, the reward map ``r(h(x))``.
        value_map: float32 ``(B, H, W)``, ``max`` over the Q channels of the
            final Q map (after the last of the K iterations): the values the
            greedy action is planned on.
        action_map: int64 ``(B, H, W)``, the greedy action (0..7, N, S, E, W,
            NE, NW, SE, SW) at every cell: the argmax of the action logits
            ``fc(q)``.
    """

    reward_map: np.ndarray
    value_map: np.ndarray
    action_map: np.ndarray

    def __len__(self) -> int:
        return len(self.action_map)


@torch.no_grad()
def vin_maps(policy: VINPolicy, maps: MapDataset | GridMap | Sequence[GridMap]) -> VINMaps:
    """The reward, value and greedy action maps of ``policy``'s VIN on ``maps``, one VI pass per map.

    Args:
        policy: the VIN policy (its network, device and map size are used).
        maps: a :class:`MapDataset`, one :class:`GridMap` or a list of them,
            all of the policy's size.

    Returns:
        :class:`VINMaps` with ``(B, H, W)`` arrays, ``B`` the number of maps.

    Raises:
        TypeError: ``policy`` is not a :class:`VINPolicy`.
        ValueError: the maps are not of the size the VIN was trained for.
    """
    if not isinstance(policy, VINPolicy):
        raise TypeError(f"policy must be an agents.VINPolicy, got {type(policy).__name__}")
    ds = as_dataset(maps)
    h, w = ds.obstacles.shape[1:]
    if (h, w) != (policy.size, policy.size):
        raise ValueError(f"maps are {h}x{w} but this VIN was trained for {policy.size}x{policy.size} maps")
    vin = policy.vin
    b = len(ds)
    reward = np.empty((b, h, w), dtype=np.float32)
    value = np.empty((b, h, w), dtype=np.float32)
    actions = np.empty((b, h, w), dtype=np.int64)
    # The same chunks as VINPolicy.action_maps on its torch path, so that both see identical tensors.
    for lo in range(0, b, PLAN_CHUNK):
        hi = min(lo + PLAN_CHUNK, b)
        x = vin_input(torch.from_numpy(ds.obstacles[lo:hi]).to(policy.device),
                      torch.from_numpy(np.asarray(ds.goals[lo:hi], dtype=np.int64)).to(policy.device))
        q = vin.q_map(x, fold=True)
        logits = torch.einsum("ac,bchw->bahw", vin.fc.weight, q)  # as VIN.logits_map, from the same q
        reward[lo:hi] = vin.reward(x, fold=True)[:, 0].cpu().numpy()
        value[lo:hi] = q.amax(dim=1).cpu().numpy()
        actions[lo:hi] = logits.argmax(dim=1).cpu().numpy()
    return VINMaps(reward, value, actions)


__all__ = ["VINMaps", "vin_maps"]
