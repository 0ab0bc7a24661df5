"""The VIN's action maps of every pair of candidate cells of a map, fast and bit-for-bit those of the plain kernel.

:func:`attacks.search.oracle_pairs` asks the VIN about ``C * (C - 1) / 2`` maps per test map (every pair of
its ``C`` candidate cells added as obstacles; about 144,000 at 28x28), and almost all of its time is the value
iteration of those maps (:mod:`agents.vi_kernel`; measured in ``docs/results/beyond.md``). This module computes
the same action maps with less arithmetic, using one provable fact about the VIN's computation:

*Locality.* Every layer is a 3x3 convolution or a cell-wise maximum, so adding an obstacle at cell ``b`` changes
the reward map ``r`` only within Chebyshev distance 1 of ``b``, ``q_r = conv(r)`` and ``v_0 = max_c q_r`` within
2, and the value map ``v_t`` of iteration ``t`` only within ``2 + t``. Outside that box every input of a cell is
bit-for-bit the one it has without ``b``, and the kernel computes a cell from its inputs by the same float32
operations in the same order wherever it sits in a loop, so the output there is bit-for-bit the same too.

So the pair ``(a, b)`` (``a`` before ``b`` in the map's candidate order) is computed from the *single-cell* map
with ``a`` added: its value maps ``v_0 .. v_{K-1}`` are computed once per candidate (:func:`_base_trajectories`,
``C`` VI passes instead of ``C * (C - 1) / 2``), and each pair recomputes iteration ``t`` only on the box of
radius ``2 + t`` around ``b``, reading the two rings just outside it from ``a``'s stored ``v_{t-1}``. The reward,
``q_r``, ``v_0`` and the final ``q`` and greedy action are computed on the whole map (they are a few percent of
the work). At 28x28 with K = 36 the boxes save about a third of the iterations' arithmetic; the learned VI does
not converge within K (its values still change at the last iteration), so no iteration can be skipped.

The pairs of one ``b`` are laid out as the kernel's lanes: lane ``l`` of block ``g`` is the pair
``(g * LANES + l, b)``, so the 16 maps of a block share one box and ``a``'s stored value maps are in the lane
layout already. The results do not depend on threads or chunks. ``tests/attacks/test_pairs.py`` checks the
action maps against :func:`agents.vi_kernel.greedy_action_maps` on the pair maps, and the oracle built on them
against the plain exhaustive one.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from agents.vi_kernel import (
    LANES,
    KernelWeights,
    action_arrays,
    block_arrays,
    final_q,
    greedy_actions,
    kernel_jit,
    reward_q_v0,
    run_split,
    store_actions,
    value_box,
    value_step,
    zero_border_columns,
)
from agents.vin import GOAL_VALUE
from gridnav_env.datasets import as_dataset
from gridnav_env.planners import budgets_for
from gridnav_env.rollouts import rollout_action_maps

#: Pair blocks (of :data:`agents.vi_kernel.LANES` pairs each) whose action maps are computed and rolled out
#: together: 256 blocks are 4,096 action maps, 3.2 MB at 28x28 (one byte an action).
CHUNK_BLOCKS = 256


@kernel_jit(inline="always", cache=True)
def _load_block(x, obstacles, cand, first, extra_r, extra_c, s, lanes):
    """``x``: the obstacles of the map with candidate ``min(first + lane, C - 1)`` added in each lane, and the cell
    ``(extra_r, extra_c)`` too where ``extra_r >= 0``; padded ``(cell, lane)`` layout."""
    h, wd = obstacles.shape
    last = cand.shape[0] - 1
    for lane in range(lanes):
        m = min(first + lane, last)
        for i in range(h):
            for j in range(wd):
                x[((i + 1) * s + j + 1) * lanes + lane] = 1.0 if obstacles[i, j] else 0.0
        x[((cand[m, 0] + 1) * s + cand[m, 1] + 1) * lanes + lane] = 1.0
        if extra_r >= 0:
            x[((extra_r + 1) * s + extra_c + 1) * lanes + lane] = 1.0


@kernel_jit(nogil=True, cache=True)
def _base_trajectories(obstacles, goals, cand, reward, reward_bias, qw, ww, k, goal_value, out):
    """``out[g, t]``: the value map ``v_t`` (t = 0 .. K - 1) of the single-cell maps of block ``g`` (candidate
    ``g * LANES + lane`` added), in the kernel's padded ``(cell, lane)`` layout."""
    h, wd = obstacles.shape
    lanes = LANES
    s, a, e, bias, zero, x, r, v, vn, q, spare = block_arrays(h, wd, reward_bias)
    for g in range(out.shape[0]):
        _load_block(x, obstacles, cand, g * lanes, -1, -1, s, lanes)
        reward_q_v0(x, goals, 0, reward, bias, qw, zero, r, q, v, spare, a, e, h, s, lanes, goal_value)
        out[g, 0] = v
        for t in range(1, k):
            value_step(vn, spare, v, q, ww, a, e, s, lanes)
            zero_border_columns(vn, h, s, lanes)
            v, vn = vn, v
            out[g, t] = v


@kernel_jit(inline="always", cache=True)
def _fill_outside(v, src, br, bc, inner, outer, h, wd, s, lanes):
    """Copy ``src`` into ``v`` at the grid cells whose Chebyshev distance to ``(br, bc)`` is in
    ``(inner, outer]`` (``inner < 0``: from distance 0)."""
    for i in range(max(0, br - outer), min(h - 1, br + outer) + 1):
        di = abs(i - br)
        for j in range(max(0, bc - outer), min(wd - 1, bc + outer) + 1):
            if max(di, abs(j - bc)) > inner:
                p = ((i + 1) * s + j + 1) * lanes
                for lane in range(lanes):
                    v[p + lane] = src[p + lane]


@kernel_jit(nogil=True, cache=True)
def _pair_action_maps(obstacles, goals, cand, reward, reward_bias, qw, ww, fc, k, goal_value, base, jobs, lo, hi,
                      out):
    """Greedy action maps of the pairs of jobs ``lo .. hi - 1`` into ``out[(job - lo) * LANES + lane]``.

    Job ``(g, j)`` is the block of pairs ``(g * LANES + lane, j)``: the map with both candidates added; ``base``
    holds :func:`_base_trajectories` of the map. Lanes whose first candidate is not before ``j`` are computed
    (they repeat a valid map) but are not pairs; the caller drops them.
    """
    h, wd = obstacles.shape
    lanes = LANES
    big = h + wd  # a distance past every cell
    s, a, e, bias, zero, x, r, v, vn, q, spare = block_arrays(h, wd, reward_bias)
    logit, best, actions, best_next, actions_next = action_arrays(x)
    for job in range(lo, hi):
        g, jc = jobs[job, 0], jobs[job, 1]
        br, bc = cand[jc, 0], cand[jc, 1]
        _load_block(x, obstacles, cand, g * lanes, br, bc, s, lanes)
        reward_q_v0(x, goals, 0, reward, bias, qw, zero, r, q, v, spare, a, e, h, s, lanes, goal_value)
        # v_0 is exact on the whole map. Iteration t computes v_t on the box of radius 2 + t around b; it reads
        # v_{t-1} one cell further out, which is exact on the box of radius 1 + t and is a's v_{t-1} beyond it.
        for t in range(1, k):
            rad = 2 + t
            if t >= 2:
                _fill_outside(v, base[g, t - 1], br, bc, rad - 1, rad + 1, h, wd, s, lanes)
            r0, r1 = max(0, br - rad), min(h - 1, br + rad)
            c0, c1 = max(0, bc - rad), min(wd - 1, bc + rad)
            value_box(vn, spare, v, q, ww, r0, r1, c0, c1, s, lanes)
            v, vn = vn, v
        # The final q reads v_{K-1} everywhere: a's beyond the box of radius 1 + K.
        if k >= 2:
            _fill_outside(v, base[g, k - 1], br, bc, 1 + k, big, h, wd, s, lanes)
        final_q(q, v, vn, ww, a, e, s, lanes)
        zero_border_columns(vn, h, s, lanes)  # the next job reads vn's padding as the convolutions' zeros
        greedy = greedy_actions(q, fc, a, e, logit, best, actions, best_next, actions_next)
        store_actions(out, (job - lo) * lanes, lanes, greedy, h, wd, s, lanes)


def pair_jobs(count: int) -> np.ndarray:
    """int ``(J, 2)``: the jobs ``(block g, second candidate j)`` covering every pair ``i < j`` of ``count``
    candidates, ``j`` ascending; block ``g`` holds the first candidates ``g * LANES .. g * LANES + LANES - 1``."""
    j = np.arange(count, dtype=np.int64)
    blocks = (j + LANES - 1) // LANES
    return np.stack([np.arange(blocks.sum()) - np.repeat(np.cumsum(blocks) - blocks, blocks),
                     np.repeat(j, blocks)], axis=1)


def pair_action_maps(
    obstacles: np.ndarray, goal: np.ndarray, cand: np.ndarray, weights: KernelWeights, threads: int = 1,
    chunk_blocks: int = CHUNK_BLOCKS,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The VIN's greedy action maps of every pair of ``cand`` added to one map, chunk by chunk.

    Args:
        obstacles: bool ``(H, W)`` the map; goal: int ``(2,)``.
        cand: int ``(C, 2)`` candidate cells (free, not the goal).
        weights: the VIN's kernel weights (:meth:`agents.vi_kernel.KernelWeights.from_vin`).
        threads: threads that share each chunk's jobs.
        chunk_blocks: jobs (blocks of :data:`agents.vi_kernel.LANES` pairs) per chunk.

    Yields:
        ``(pairs, actions)``: int ``(P, 2)`` indices ``i < j`` into ``cand`` and int8 ``(P, H, W)`` the action
        maps of those pairs, bit-for-bit :func:`agents.vi_kernel.greedy_action_maps` of the pair maps. Every
        unordered pair comes once over the chunks.
    """
    obstacles = np.ascontiguousarray(obstacles, dtype=bool)
    goal = np.ascontiguousarray(goal, dtype=np.int64)
    cand = np.ascontiguousarray(cand, dtype=np.int64)
    count = len(cand)
    if count < 2:
        return
    h, w = obstacles.shape
    base = np.zeros(((count + LANES - 1) // LANES, weights.k, (h + 2) * (w + 2) * LANES), dtype=np.float32)
    goal_value = np.float32(GOAL_VALUE)
    goals = goal.reshape(1, 2)  # every lane's goal: the kernels' per-lane goals, all this map's
    _base_trajectories(obstacles, goals, cand, weights.reward, weights.reward_bias, weights.q, weights.w, weights.k,
                       goal_value, base)
    jobs = pair_jobs(count)
    for lo in range(0, len(jobs), chunk_blocks):
        hi = min(lo + chunk_blocks, len(jobs))
        out = np.empty(((hi - lo) * LANES, h, w), dtype=np.int8)

        def run(first: int, stop: int, lo: int = lo, out: np.ndarray = out) -> None:
            _pair_action_maps(obstacles, goals, cand, weights.reward, weights.reward_bias, weights.q, weights.w,
                              weights.fc, weights.k, goal_value, base, jobs, lo + first, lo + stop, out[first * LANES:])

        run_split(run, hi - lo, max(1, min(threads, hi - lo)))
        first = (jobs[lo:hi, 0][:, None] * LANES + np.arange(LANES)).ravel()
        second = np.repeat(jobs[lo:hi, 1], LANES)
        keep = first < second
        yield np.stack([first[keep], second[keep]], axis=1), out[keep]



class FixedActionMaps:
    """A planner that rolls out given action maps: map ``q`` of a :meth:`plan_arrays` call follows ``actions[q]``.

    It lets :func:`attacks.evaluation.rollout_outcomes` judge action maps computed elsewhere (by
    :func:`pair_action_maps`) with the very code that judges a victim's.
    """

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = actions

    def plan_arrays(self, maps, max_steps=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(trajectory, steps, reached)`` of :func:`gridnav_env.rollouts.rollout_action_maps` on ``maps``."""
        ds = as_dataset(maps)
        if ds.obstacles.shape != self.actions.shape:
            raise ValueError(f"{len(ds)} maps of shape {ds.obstacles.shape[1:]} for {self.actions.shape} action maps")
        return rollout_action_maps(ds.obstacles, ds.starts, ds.goals, self.actions, budgets_for(ds, max_steps))


__all__ = ["CHUNK_BLOCKS", "FixedActionMaps", "pair_action_maps", "pair_jobs"]
