"""A white-box attack: rank candidate cells by the gradient of the VIN's confidence in its own path.

The VIN is differentiable in its obstacle channel. Relax that channel to
``x0`` in ``[0, 1]`` (1 = obstacle) and let the objective be the victim's
log-likelihood of its own clean path::

    J(x0) = sum over the states s of the clean path, goal excluded, of
            log_softmax(logits(x0)[:, s])[a_s]

where ``a_s`` is the action the victim takes at ``s`` on the clean map (the
move from ``s`` to the next cell of the path; the VIN's greedy action for a
blocked move), held fixed. ``dJ/dx0`` at a candidate cell (free, off the path,
not start or goal) is the first-order change of that confidence when the cell
starts to turn into an obstacle: the most negative cells are where an added
obstacle lowers the victim's confidence in its path most. One forward and one
backward pass per batch of maps rank every cell at once.

:func:`attacks.search.gradient_attack` then confirms with real rollouts: the top ``tries``
cells are tried one at a time and the attack stops at the first success
(:func:`attacks.search.first_success`), so its queries are the tries used.

The gradient goes through the max over ``q`` channels of value iteration,
which is piecewise linear; :func:`finite_difference` gives central
differences of the same objective to check it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from agents.policy import VINPolicy
from agents.vin import GOAL_VALUE, VIN
from gridnav_env.grid import ACTIONS, GridMap

from .scoring import candidate_mask

#: Maps per forward/backward pass.
GRADIENT_CHUNK = 128

#: Action index of each move ``(dr + 1, dc + 1)``; -1 for "stay" (a blocked move).
_DELTA_TO_ACTION = np.full((3, 3), -1, dtype=np.int64)
_DELTA_TO_ACTION[ACTIONS[:, 0] + 1, ACTIONS[:, 1] + 1] = np.arange(len(ACTIONS))


def _vin_of(victim: VINPolicy | VIN) -> VIN:
    vin = victim.vin if isinstance(victim, VINPolicy) else victim
    if not isinstance(vin, VIN):
        raise TypeError(f"expected a VIN or a VINPolicy, got {type(victim).__name__}")
    return vin


def path_states(paths: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The states of each path where an action was taken (every cell but the last), with their moves.

    Returns:
        ``(map_index, cells, actions)``: int ``(S,)``, int ``(S, 2)`` and int
        ``(S,)``, the action of each move and -1 for a blocked move.
    """
    arrs = [np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in paths]
    lengths = np.array([max(len(a) - 1, 0) for a in arrs], dtype=np.int64)
    if lengths.sum() == 0:
        return np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    cells = np.concatenate([a[:-1] for a in arrs if len(a) > 1])
    nxt = np.concatenate([a[1:] for a in arrs if len(a) > 1])
    d = np.clip(nxt - cells, -1, 1)
    return np.repeat(np.arange(len(arrs)), lengths), cells, _DELTA_TO_ACTION[d[:, 0] + 1, d[:, 1] + 1]


def _input(obstacles: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """:func:`agents.vin.vin_input` without its cast: ``(B, 2, H, W)`` in ``obstacles``' dtype, differentiable."""
    goal = torch.zeros_like(obstacles)
    goal[torch.arange(len(goals), device=goals.device), goals[:, 0], goals[:, 1]] = GOAL_VALUE
    return torch.stack([obstacles, goal], dim=1)


def relaxed_objective(
    vin: VIN,
    obstacles: torch.Tensor,
    goals: torch.Tensor,
    map_index: torch.Tensor,
    cells: torch.Tensor,
    actions: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``J`` of every map and the greedy actions at the given states.

    Args:
        vin: the network (its dtype and device are used as given).
        obstacles: float ``(B, H, W)`` relaxed obstacle channel.
        goals: int ``(B, 2)``.
        map_index, cells, actions: the path states (see :func:`path_states`);
            an action of -1 is replaced by the VIN's greedy action there.

    Returns:
        ``(J (B,), actions used (S,))``.
    """
    logp = F.log_softmax(vin.logits_map(_input(obstacles, goals), fold=True), dim=1)  # (B, 8, H, W)
    at = logp[map_index, :, cells[:, 0], cells[:, 1]]  # (S, 8)
    used = torch.where(actions >= 0, actions, at.detach().argmax(dim=1))
    picked = at.gather(1, used[:, None])[:, 0]
    total = torch.zeros(len(obstacles), dtype=logp.dtype, device=logp.device).index_add(0, map_index, picked)
    return total, used


def path_gradients(
    victim: VINPolicy | VIN, obstacles: np.ndarray, goals: np.ndarray, paths: Sequence[np.ndarray],
    chunk: int = GRADIENT_CHUNK
) -> tuple[np.ndarray, np.ndarray]:
    """``dJ/dx0`` at every cell of many maps, and ``J``, at the clean obstacle channel.

    Args:
        victim: a :class:`agents.VINPolicy` or a :class:`agents.vin.VIN`.
        obstacles: bool ``(B, H, W)``; goals: int ``(B, 2)``.
        paths: the victim's clean path on each map, start first.
        chunk: maps per forward/backward pass.

    Returns:
        float64 ``(B, H, W)`` gradients and float64 ``(B,)`` objectives.
    """
    vin = _vin_of(victim)
    param = next(vin.parameters())
    obstacles = np.asarray(obstacles, dtype=bool)
    goals = np.asarray(goals, dtype=np.int64)
    grads = np.zeros(obstacles.shape, dtype=np.float64)
    values = np.zeros(len(obstacles), dtype=np.float64)
    for lo in range(0, len(obstacles), chunk):
        hi = min(lo + chunk, len(obstacles))
        which, cells, actions = path_states(paths[lo:hi])
        x0 = torch.tensor(obstacles[lo:hi], dtype=param.dtype, device=param.device).requires_grad_(True)
        with torch.enable_grad():
            j, _ = relaxed_objective(
                vin, x0, torch.from_numpy(goals[lo:hi]).to(param.device),
                *(torch.from_numpy(a).to(param.device) for a in (which, cells, actions)),
            )
            (g,) = torch.autograd.grad(j.sum(), x0)  # maps are independent: the sum separates
        grads[lo:hi] = g.detach().cpu().double().numpy()
        values[lo:hi] = j.detach().cpu().double().numpy()
    return grads, values


def finite_difference(
    victim: VINPolicy | VIN, obstacles: np.ndarray, goals: np.ndarray, paths: Sequence[np.ndarray], cells: np.ndarray,
    eps: float = 1e-5,
) -> np.ndarray:
    """Central differences ``(J(x0 + eps e_c) - J(x0 - eps e_c)) / (2 eps)`` at ``cells``.

    The actions are those at the clean channel, held fixed, as in the
    gradient. Use a float64 VIN (``copy.deepcopy(vin).double()``) for precision.

    Args:
        cells: int ``(B, k, 2)``: ``k`` cells per map.

    Returns:
        float64 ``(B, k)``.
    """
    vin = _vin_of(victim)
    param = next(vin.parameters())
    dev = param.device
    cells = np.asarray(cells, dtype=np.int64)
    b, k = cells.shape[:2]
    which, states, actions = (torch.from_numpy(a).to(dev) for a in path_states(paths))
    g = torch.from_numpy(np.asarray(goals, dtype=np.int64)).to(dev)
    base = torch.tensor(np.asarray(obstacles, dtype=bool), dtype=param.dtype, device=dev)
    rows = torch.arange(b, device=dev)
    out = np.zeros((b, k), dtype=np.float64)
    with torch.no_grad():
        _, actions = relaxed_objective(vin, base, g, which, states, actions)  # fix the clean actions
        for i in range(k):
            r = torch.from_numpy(cells[:, i, 0]).to(dev)
            c = torch.from_numpy(cells[:, i, 1]).to(dev)
            plus, minus = base.clone(), base.clone()
            plus[rows, r, c] += eps
            minus[rows, r, c] -= eps
            jp, _ = relaxed_objective(vin, plus, g, which, states, actions)
            jm, _ = relaxed_objective(vin, minus, g, which, states, actions)
            out[:, i] = ((jp - jm) / (2 * eps)).cpu().double().numpy()
    return out


def rank_by_gradient(grads: np.ndarray, mask: np.ndarray, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cells of ``mask`` per map, most negative gradient first, ties in row-major order.

    Args:
        grads: float ``(B, H, W)``; mask: bool ``(B, H, W)`` candidate cells.
        k: keep the first ``k`` (default: all cells).

    Returns:
        int ``(B, k, 2)`` cells and bool ``(B, k)`` (False past a map's candidates).
    """
    b, h, w = grads.shape
    flat = np.where(mask, grads, np.inf).reshape(b, h * w)
    order = np.argsort(flat, axis=1, kind="stable")
    if k is not None:
        order = order[:, :k]
    valid = np.take_along_axis(mask.reshape(b, h * w), order, axis=1)
    cells = np.stack(np.divmod(order, w), axis=2)
    return np.where(valid[..., None], cells, -1), valid


def gradient_order(victim: VINPolicy | VIN, grid_map: GridMap, path: Sequence[Sequence[int]]) -> np.ndarray:
    """Every candidate cell of one map (free, off ``path``, not start or goal), most negative ``dJ/dx0`` first.

    Used by :class:`attacks.ObstacleAttackWrapper` with ``strategy="gradient"``.
    """
    arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    grads, _ = path_gradients(victim, grid_map.obstacles[None], np.asarray(grid_map.goal)[None], [arr])
    cells, valid = rank_by_gradient(grads, candidate_mask(grid_map, arr)[None])
    return cells[0][valid[0]]
