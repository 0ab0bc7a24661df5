"""Fused value iteration for planning: all K iterations of the VIN and its greedy action, compiled with numba.

:meth:`agents.VIN.logits_map` with ``fold=True`` computes, per map, the reward
map ``r`` (h and r folded into one 2 -> 1 3x3 conv), ``q_r = conv(r, q.weight)``,
``v = max_c q_r``, K - 1 times ``v = max_c (q_r + conv(v, w))``, a final
``q = q_r + conv(v, w)`` and the logits ``fc.weight @ q`` at every cell.
:func:`greedy_action_maps` computes exactly that function and the greedy
action (the first largest of the 8 logits, as ``torch.argmax``), with no
autograd and no Q tensor per iteration: each value map is built channel by
channel as a running maximum, so besides ``q_r`` (10 channels, read by every
iteration, and overwritten by the final ``q``) only two value maps live.

Layout: maps run in blocks of :data:`LANES`; each thread of
:func:`greedy_action_maps` takes one contiguous range of blocks. A block's work arrays are ``(padded cell,
lane)`` flattened, the lane (the map within the block) varying fastest, on the
grid with a one-cell zero border; so each 3x3 convolution of a block is one
contiguous loop over nine shifted views, which the compiler vectorises (the
border columns are computed, then zeroed again: the convolutions' zero
padding). Every running maximum writes another array than the one it reads
(:func:`_conv_max_into`): written in place, it compiles to masked stores,
which made value iteration 2.4x slower on an AMD Zen CPU. A 28x28 pass is
about 2.8 M multiply-adds (36 iterations x 10 channels x 9 taps x 784 cells,
plus q_r and the logits).

Float32 throughout, as the torch path; only the order of the additions
differs, so the two paths give the same action wherever the two largest
logits are not tied to within float rounding (``tests/agents/test_vi_kernel.py``
measures the agreement).

numba is an optional dependency (the ``fast`` extra). Without it
:data:`NUMBA_AVAILABLE` is False and :func:`greedy_action_maps` raises;
:class:`agents.VINPolicy` then plans with torch. The compiled code is cached
on disk (``cache=True``), so only the first call after an install pays the
compilation (about 10 s).

The kernel's parts are public, for kernels built of them (:mod:`attacks.pairs` computes the action maps of
obstacle pairs with them); each works on one block in the layout above, and none checks its arguments:

* :func:`kernel_jit`: ``numba.njit`` (plain Python without numba), the decorator of every part;
* :func:`block_arrays` and :func:`action_arrays`: a block's geometry ``(s, a, e)`` and work arrays;
* :func:`reward_q_v0`: the reward map, ``q_r`` and ``v_0`` of a block's obstacle channel and goals;
* :func:`value_step` and :func:`value_box`: one VI iteration on a flat range, or on a box of grid cells;
* :func:`zero_border_columns`: the convolutions' zero padding, restored after an iteration;
* :func:`final_q`, :func:`greedy_actions` and :func:`store_actions`: the final q, the first largest logit and
  the action maps written out;
* :func:`run_split`: a range of blocks (or jobs) split over the kernel's threads.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from gridnav_env.checks import check_int

from .threads import available_cores, kernel_threads
from .vin import GOAL_VALUE, VIN

try:  # numba is optional (the "fast" extra); without it VINPolicy plans with torch
    import numba
except ImportError:
    numba = None

#: Whether numba can be imported, so that :func:`greedy_action_maps` can run.
NUMBA_AVAILABLE = numba is not None

#: Channels of the VIN's q layer (``l_q``) and actions (outputs of ``fc``) that the kernel is compiled for
#: (the VIN of the paper; constant trip counts let the compiler unroll the loops over them).
CHANNELS = 10
ACTIONS = 8

#: Maps per block: the vector lanes of a block's loops run across its cells and maps alike.
LANES = 16


def kernel_fits(vin: VIN) -> bool:
    """Whether the kernel computes ``vin``: :data:`CHANNELS` q channels and :data:`ACTIONS` actions."""
    return vin.q.weight.shape[0] == CHANNELS and tuple(vin.fc.weight.shape) == (ACTIONS, CHANNELS)


@dataclass(frozen=True)
class KernelWeights:
    """The VIN's weights as the kernel reads them: float32, the 3x3 taps of each filter flattened row-major.

    Attributes:
        reward: ``(2, 9)`` the folded h-and-r filter over the obstacle and goal channels.
        reward_bias: ``(1,)`` its bias.
        q: ``(10, 9)`` ``q.weight``.
        w: ``(10, 9)`` the feedback weights ``w``.
        fc: ``(8, 10)`` ``fc.weight``.
        k: VI iterations.
    """

    reward: np.ndarray
    reward_bias: np.ndarray
    q: np.ndarray
    w: np.ndarray
    fc: np.ndarray
    k: int

    @classmethod
    @torch.no_grad()
    def from_vin(cls, vin: VIN) -> "KernelWeights":
        """The weights of ``vin``, h and r folded with the same operations as :meth:`agents.VIN.reward`.

        Raises:
            ValueError: ``vin`` has other than 10 q channels and 8 actions (:func:`kernel_fits`).
        """
        if not kernel_fits(vin):
            raise ValueError(f"the kernel is compiled for {CHANNELS} q channels and {ACTIONS} actions; this VIN has "
                             f"{vin.q.weight.shape[0]} and {vin.fc.weight.shape[0]}")
        folded, bias = vin.folded_reward()  # (1, 2, 3, 3) and (1,), as VIN.reward(fold=True) uses them

        def arr(t: torch.Tensor, shape: tuple[int, ...]) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().to(torch.float32).numpy().reshape(shape))

        return cls(reward=arr(folded, (2, 9)), reward_bias=arr(bias, (1,)), q=arr(vin.q.weight, (CHANNELS, 9)),
                   w=arr(vin.w, (CHANNELS, 9)), fc=arr(vin.fc.weight, (ACTIONS, CHANNELS)), k=int(vin.k))


def kernel_jit(**options):
    """``numba.njit(**options)``; without numba the function stays plain Python (and is never called)."""
    if numba is None:
        return lambda fn: fn
    return numba.njit(**options)


@kernel_jit(inline="always", cache=True)
def _taps(src, a, e, s, lanes):
    """The nine shifted views of ``src`` (a padded map laid out ``(cell, lane)``, row stride ``s`` cells) that a 3x3
    convolution reads for the flat range ``[a, e)``, row-major. They start at non-negative offsets, so the loops
    over them index every array from 0 and the compiler vectorises them."""
    up, down = (-s) * lanes, s * lanes
    return (src[a + up - lanes:e + up - lanes], src[a + up:e + up], src[a + up + lanes:e + up + lanes],
            src[a - lanes:e - lanes], src[a:e], src[a + lanes:e + lanes],
            src[a + down - lanes:e + down - lanes], src[a + down:e + down], src[a + down + lanes:e + down + lanes])


@kernel_jit(inline="always", cache=True)
def _conv_into(out, src, base, w, c, a, e, s, lanes):
    """``out[a:e] = base[a:e] + conv(src, w_c)[a:e]`` over flat ``(cell, lane)`` indices (views: :func:`_taps`)."""
    w0, w1, w2, w3, w4, w5, w6, w7, w8 = w[c, 0], w[c, 1], w[c, 2], w[c, 3], w[c, 4], w[c, 5], w[c, 6], w[c, 7], w[c, 8]
    o0, o1, o2, o3, o4, o5, o6, o7, o8 = _taps(src, a, e, s, lanes)
    base = base[a:e]
    dst = out[a:e]
    for i in range(e - a):
        dst[i] = base[i] + (w0 * o0[i] + w1 * o1[i] + w2 * o2[i] + w3 * o3[i] + w4 * o4[i]
                            + w5 * o5[i] + w6 * o6[i] + w7 * o7[i] + w8 * o8[i])


@kernel_jit(inline="always", cache=True)
def _conv_max_into(out, prev, src, base, w, c, a, e, s, lanes):
    """``out[a:e] = max(prev[a:e], base[a:e] + conv(src, w_c)[a:e])``, the same sums as :func:`_conv_into`.

    ``out`` and ``prev`` are different arrays: written in place (``out[i] = acc if acc > out[i] else out[i]``)
    the compiler drops the store of the unchanged value and vectorises what is left as a masked store, which
    AVX2 CPUs run slowly (AMD's Zen microcodes ``vmaskmovps``: 2.4x slower value iteration on a Zen 1 EPYC).
    A select into another array is a plain blend and store on every CPU.
    """
    w0, w1, w2, w3, w4, w5, w6, w7, w8 = w[c, 0], w[c, 1], w[c, 2], w[c, 3], w[c, 4], w[c, 5], w[c, 6], w[c, 7], w[c, 8]
    o0, o1, o2, o3, o4, o5, o6, o7, o8 = _taps(src, a, e, s, lanes)
    base = base[a:e]
    old = prev[a:e]
    dst = out[a:e]
    for i in range(e - a):
        acc = base[i] + (w0 * o0[i] + w1 * o1[i] + w2 * o2[i] + w3 * o3[i] + w4 * o4[i]
                         + w5 * o5[i] + w6 * o6[i] + w7 * o7[i] + w8 * o8[i])
        cur = old[i]
        dst[i] = acc if acc > cur else cur


@kernel_jit(inline="always", cache=True)
def value_step(out, spare, v, q, ww, a, e, s, lanes):
    """One VI iteration on the flat range ``[a, e)``: ``out = max_c (q[c] + conv(v, w_c))``.

    The running maximum alternates between ``out`` and ``spare`` (:func:`_conv_max_into`), starting where the
    last channel lands in ``out``; ``spare`` is left holding a partial maximum.
    """
    prev = out if (CHANNELS - 1) % 2 == 0 else spare
    _conv_into(prev, v, q[0], ww, 0, a, e, s, lanes)
    for c in range(1, CHANNELS):
        dst = out if (CHANNELS - 1 - c) % 2 == 0 else spare
        _conv_max_into(dst, prev, v, q[c], ww, c, a, e, s, lanes)
        prev = dst


@kernel_jit(nogil=True, cache=True)
def value_box(out, spare, v, q, ww, r0, r1, c0, c1, s, lanes):
    """:func:`value_step` on the grid cells of rows ``r0 .. r1`` and columns ``c0 .. c1``, row by row.

    A function of its own, not inlined: compiled alone its loops vectorise, where inlined into the pair kernel
    of :mod:`attacks.pairs` the compiler kept the running maximum scalar (3x slower).
    """
    for i in range(r0, r1 + 1):
        value_step(out, spare, v, q, ww, ((i + 1) * s + c0 + 1) * lanes, ((i + 1) * s + c1 + 2) * lanes, s, lanes)


@kernel_jit(inline="always", cache=True)
def zero_border_columns(a, h, s, lanes):
    """Zero the padding columns of rows 0..h+1 of the padded map ``a`` (the convolutions' zero padding)."""
    for i in range(h + 2):
        for lane in range(lanes):
            a[i * s * lanes + lane] = 0.0
            a[(i * s + s - 1) * lanes + lane] = 0.0


@kernel_jit(nogil=True, cache=True)
def greedy_actions(q, fc, a, e, logit, best, actions, best_next, actions_next):
    """The first largest of the logits ``fc @ q[:, i]`` at every flat index ``i`` of ``[a, e)``, as torch.argmax;
    returns the array (``actions`` or ``actions_next``) that holds them there.

    Each logit is summed over the channels in order, one contiguous pass per channel and action (``logit``
    and the best-so-far pairs ``best, actions`` and ``best_next, actions_next`` are work arrays, written in turn
    so that no select stores into the array it reads: see :func:`_conv_max_into`). Every loop runs from 0 over
    views that start at ``a``: an index the compiler cannot prove non-negative gets a wrap-around check that
    stops vectorisation. Not inlined, as :func:`value_box` (inlined into the pair kernel it ran 2x slower).
    """
    lg = logit[a:e]
    for act in range(ACTIONS):
        f = fc[act, 0]
        q_c = q[0, a:e]
        for i in range(e - a):
            lg[i] = f * q_c[i]
        for c in range(1, CHANNELS):
            f = fc[act, c]
            q_c = q[c, a:e]
            for i in range(e - a):
                lg[i] += f * q_c[i]
        if act == 0:
            b0, a0 = best[a:e], actions[a:e]
            for i in range(e - a):
                b0[i] = lg[i]
                a0[i] = 0
        else:
            src_b, src_a = (best, actions) if act % 2 == 1 else (best_next, actions_next)
            dst_b, dst_a = (best_next, actions_next) if act % 2 == 1 else (best, actions)
            ob, oa, nb, na = src_b[a:e], src_a[a:e], dst_b[a:e], dst_a[a:e]
            for i in range(e - a):
                better = lg[i] > ob[i]
                nb[i] = lg[i] if better else ob[i]
                na[i] = act if better else oa[i]
    return actions if (ACTIONS - 1) % 2 == 0 else actions_next


@kernel_jit(nogil=True, cache=True)
def final_q(q, v, vn, ww, a, e, s, lanes):
    """The final ``q = q_r + conv(v, w)`` on ``[a, e)``, in place of ``q_r`` in ``q`` (no iteration reads
    ``q_r`` after it), each channel through ``vn`` (an in-place loop would not vectorise).

    A function of its own, as :func:`value_box`: inlined into a larger kernel, these loops lost their vectors
    in the pair kernel of :mod:`attacks.pairs` (2x slower there).
    """
    for c in range(CHANNELS):
        _conv_into(vn, v, q[c], ww, c, a, e, s, lanes)
        q[c, a:e] = vn[a:e]


@kernel_jit(inline="always", cache=True)
def store_actions(out, first, count, greedy, h, wd, s, lanes):
    """``out[first + lane, i, j]`` = the block's action at cell ``(i, j)`` of lane ``lane``, for the first
    ``count`` lanes; cell by cell, so that ``greedy`` is read in order."""
    for i in range(h):
        for j in range(wd):
            p = ((i + 1) * s + j + 1) * lanes
            for lane in range(count):
                out[first + lane, i, j] = greedy[p + lane]


@kernel_jit(inline="always", cache=True)
def _max_into(out, x, y, a, e):
    """``out[a:e] = max(x[a:e], y[a:e])``, ``out`` another array than ``x`` and ``y`` (see :func:`_conv_max_into`)."""
    out, x, y = out[a:e], x[a:e], y[a:e]
    for i in range(e - a):
        out[i] = y[i] if y[i] > x[i] else x[i]


@kernel_jit(inline="always", cache=True)
def block_arrays(h, wd, reward_bias):
    """The padded geometry ``(s, a, e)`` of an ``h`` x ``wd`` block (row stride in cells; the flat index of cell
    (0, 0), lane 0; one past cell (h - 1, wd - 1)) and its work arrays ``bias, zero, x, r, v, vn, q, spare``, zero
    where not the bias (padding rows and columns stay zero: only [a, e) is written, and border columns are zeroed).

    ``x`` is the obstacle channel, ``r`` the reward map, ``v`` and ``vn`` the value maps of two iterations, ``q``
    the ``(CHANNELS, n)`` q_r (then the final q) and ``spare`` the other half of every running maximum.
    """
    s = wd + 2
    n = (h + 2) * s * LANES
    a = (s + 1) * LANES
    e = (h * s + wd + 1) * LANES
    bias = np.full(n, reward_bias[0], dtype=np.float32)
    zero = np.zeros(n, dtype=np.float32)
    x = np.zeros(n, dtype=np.float32)
    r = np.zeros(n, dtype=np.float32)
    v = np.zeros(n, dtype=np.float32)
    vn = np.zeros(n, dtype=np.float32)
    q = np.zeros((CHANNELS, n), dtype=np.float32)
    spare = np.zeros(n, dtype=np.float32)
    return s, a, e, bias, zero, x, r, v, vn, q, spare


@kernel_jit(inline="always", cache=True)
def action_arrays(x):
    """The work arrays of :func:`greedy_actions` for a block whose arrays are shaped as ``x``:
    ``logit, best, actions, best_next, actions_next`` (the last four the best-so-far pairs, written in turn)."""
    n = x.shape[0]
    return (np.zeros(n, dtype=np.float32), np.zeros(n, dtype=np.float32), np.zeros(n, dtype=np.int32),
            np.zeros(n, dtype=np.float32), np.zeros(n, dtype=np.int32))


@kernel_jit(inline="always", cache=True)
def reward_q_v0(x, goals, first, reward, bias, qw, zero, r, q, v, spare, a, e, h, s, lanes, goal_value):
    """A block's reward map ``r``, ``q_r = conv(r, q.weight)`` (into ``q``) and ``v_0 = max_c q_r`` (into ``v``),
    from its obstacle channel ``x``; lane ``lane`` has the goal ``goals[min(first + lane, len(goals) - 1)]``.

    ``r`` is the folded 2 -> 1 conv of the obstacle channel plus its bias, then of the goal channel
    (goal_value at the goal, 0 elsewhere), which touches only the goal's 3x3 neighbourhood.
    """
    _conv_into(r, x, bias, reward, 0, a, e, s, lanes)
    last = goals.shape[0] - 1
    for lane in range(lanes):
        m = min(first + lane, last)
        gp = (goals[m, 0] + 1) * s + goals[m, 1] + 1
        for t in range(9):
            r[(gp - (t // 3 - 1) * s - (t % 3 - 1)) * lanes + lane] += reward[1, t] * goal_value
    zero_border_columns(r, h, s, lanes)
    for c in range(CHANNELS):
        _conv_into(q[c], r, zero, qw, c, a, e, s, lanes)
    # The running maximum alternates between v and spare, starting where channel CHANNELS - 1 lands in v.
    prev = v if (CHANNELS - 1) % 2 == 0 else spare
    prev[a:e] = q[0, a:e]
    for c in range(1, CHANNELS):
        dst = v if (CHANNELS - 1 - c) % 2 == 0 else spare
        _max_into(dst, prev, q[c], a, e)
        prev = dst
    zero_border_columns(v, h, s, lanes)


@kernel_jit(nogil=True, cache=True)
def _vi_action_maps(obstacles, goals, reward, reward_bias, qw, ww, fc, k, goal_value, first_block, stop_block, out):
    """Greedy action maps of the maps of blocks ``first_block .. stop_block - 1`` into ``out`` (int64 ``(B, H, W)``).

    Maps run in blocks of :data:`LANES`; a block's maps are the fastest-varying index of every work array,
    ``(padded cell, lane)`` flattened, so one contiguous loop covers all cells of all maps of the block. The
    work arrays are allocated once per call. The function holds no lock (``nogil``): several threads run it
    on disjoint block ranges of one ``out`` at once (see :func:`greedy_action_maps`).
    """
    b, h, wd = obstacles.shape
    lanes = LANES
    s, a, e, bias, zero, x, r, v, vn, q, spare = block_arrays(h, wd, reward_bias)
    logit, best, actions, best_next, actions_next = action_arrays(x)
    for block in range(first_block, stop_block):
        first = block * lanes
        # Lanes past the last map repeat it; their results are not written.
        for lane in range(lanes):
            m = min(first + lane, b - 1)
            for i in range(h):
                for j in range(wd):
                    x[((i + 1) * s + j + 1) * lanes + lane] = 1.0 if obstacles[m, i, j] else 0.0
        reward_q_v0(x, goals, first, reward, bias, qw, zero, r, q, v, spare, a, e, h, s, lanes, goal_value)
        # K - 1 times v = max_c (q_r + conv(v, w)).
        for _ in range(k - 1):
            value_step(vn, spare, v, q, ww, a, e, s, lanes)
            zero_border_columns(vn, h, s, lanes)
            v, vn = vn, v
        # The final q = q_r + conv(v, w), in place of q_r, and the greedy action of fc.weight @ q.
        final_q(q, v, vn, ww, a, e, s, lanes)
        greedy = greedy_actions(q, fc, a, e, logit, best, actions, best_next, actions_next)
        store_actions(out, first, min(lanes, b - first), greedy, h, wd, s, lanes)


class _BlockPool:
    """The threads that run :func:`_vi_action_maps` on block ranges: plain Python threads, started on demand.

    numba's own parallel layers are not used: its OpenMP layer aborts a process forked after it ran
    ("fork() called from a process already using GNU OpenMP"), its workqueue layer aborts on concurrent
    calls from two threads, and TBB is another dependency. The kernel releases the GIL, so threads of
    this pool run it in parallel; after a fork the child starts a pool of its own (the parent's threads
    do not exist there), and callers in several threads share the pool safely.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._executor: ThreadPoolExecutor | None = None
        self._workers = 0

    def map(self, fn, jobs: list[tuple[int, int]]) -> None:
        with self._lock:
            if self._executor is None or self._workers < len(jobs):
                if self._executor is not None:
                    self._executor.shutdown(wait=False)
                self._workers = max(len(jobs), self._workers)
                self._executor = ThreadPoolExecutor(self._workers, thread_name_prefix="gridnav-vi")
            executor = self._executor
        for future in [executor.submit(fn, lo, hi) for lo, hi in jobs]:
            future.result()

    def forget(self) -> None:
        """Drop the executor without joining it: in a forked child its threads are gone."""
        self._lock = threading.Lock()
        self._executor = None
        self._workers = 0


_POOL = _BlockPool()
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_POOL.forget)


def run_split(fn: Callable[[int, int], None], count: int, workers: int) -> None:
    """``fn(lo, hi)`` over ``[0, count)`` cut into ``workers`` contiguous ranges of about equal length, one per
    thread of the kernel's pool (``workers`` 1: ``fn(0, count)`` on the calling thread).

    ``fn`` should run a ``nogil`` kernel (:func:`kernel_jit`) on its range, writing its own part of the output.
    """
    if workers == 1:
        fn(0, count)
        return
    bounds = np.linspace(0, count, workers + 1).round().astype(int)
    _POOL.map(fn, [(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])])


def greedy_action_maps(
    obstacles: np.ndarray, goals: np.ndarray, weights: KernelWeights, threads: int | None = None
) -> np.ndarray:
    """The VIN's greedy action at every cell of many maps, one fused VI pass per map.

    Args:
        obstacles: bool ``(B, H, W)``.
        goals: int ``(B, 2)`` goal cells, inside the grid.
        weights: the VIN's weights (:meth:`KernelWeights.from_vin`).
        threads: threads to run on; default: the cores this process may use
            (:func:`available_cores`), or the count of :func:`agents.threads.set_threads`.
            The maps are split into one contiguous range of blocks per thread
            (:func:`run_split`); one block (up to :data:`LANES` maps) runs on
            the calling thread.

    Returns:
        int64 ``(B, H, W)``: argmax over the 8 actions of ``fc.weight @ q``.
        The result does not depend on ``threads`` or on how the maps are batched.

    Raises:
        RuntimeError: numba is not installed (``pip install "gridnav[fast]"``).
        ValueError: inputs of the wrong shape or goals outside the grid.
    """
    if numba is None:
        raise RuntimeError('the numba kernel needs numba; install it with pip install "gridnav[fast]" '
                           'or plan with backend="torch"')
    if threads is not None:
        check_int("threads", threads, minimum=1)
    obstacles = np.ascontiguousarray(obstacles, dtype=bool)
    goals = np.ascontiguousarray(goals, dtype=np.int64)
    if obstacles.ndim != 3:
        raise ValueError(f"obstacles must be (B, H, W), got shape {obstacles.shape}")
    b, h, w = obstacles.shape
    if goals.shape != (b, 2):
        raise ValueError(f"goals must be ({b}, 2) for {b} maps, got shape {goals.shape}")
    if weights.k < 1:
        raise ValueError(f"weights.k must be a positive int, got {weights.k!r}")
    if b and ((goals < 0).any() or (goals[:, 0] >= h).any() or (goals[:, 1] >= w).any()):
        raise ValueError(f"goals must be cells of the {h}x{w} grid")
    out = np.empty((b, h, w), dtype=np.int64)
    if b == 0:
        return out
    blocks = (b + LANES - 1) // LANES
    workers = min(blocks, int(threads) if threads is not None else kernel_threads())

    def run(first_block: int, stop_block: int) -> None:
        _vi_action_maps(obstacles, goals, weights.reward, weights.reward_bias, weights.q, weights.w, weights.fc,
                        weights.k, np.float32(GOAL_VALUE), first_block, stop_block, out)

    run_split(run, blocks, workers)
    return out


__all__ = [
    "ACTIONS", "CHANNELS", "LANES", "NUMBA_AVAILABLE", "KernelWeights", "action_arrays", "available_cores",
    "block_arrays", "final_q", "greedy_action_maps", "greedy_actions", "kernel_fits", "kernel_jit", "reward_q_v0",
    "run_split", "store_actions", "value_box", "value_step", "zero_border_columns",
]
