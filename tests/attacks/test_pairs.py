"""The fast pair oracle (:mod:`attacks.pairs`): bit-for-bit the kernel's action maps, the plain oracle's arrays."""

from __future__ import annotations

import numpy as np
import pytest

from agents.policy import VINPolicy
from agents.vi_kernel import LANES, NUMBA_AVAILABLE, KernelWeights, greedy_action_maps
from attacks.evaluation import clean_runs
from attacks.pairs import FixedActionMaps, pair_action_maps, pair_jobs
from attacks.search import oracle_pairs, oracle_pool
from gridnav_env.datasets import generate_maps, vin_author_test_set

pytestmark = pytest.mark.skipif(not NUMBA_AVAILABLE, reason="the fast pair oracle runs on the numba kernel")


def _solved(policy: VINPolicy, maps):
    runs = clean_runs(policy, maps)
    return runs.subset(np.flatnonzero(runs.reached))


def _pair_maps(obstacles: np.ndarray, cand: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    out = np.repeat(obstacles[None], len(pairs), axis=0)
    for k in (0, 1):
        out[np.arange(len(pairs)), cand[pairs[:, k], 0], cand[pairs[:, k], 1]] = True
    return out


@pytest.mark.parametrize("count", [0, 1, 2, LANES, LANES + 1, 3 * LANES + 5])
def test_jobs_cover_every_unordered_pair_once(count):
    jobs = pair_jobs(count)
    first = (jobs[:, 0][:, None] * LANES + np.arange(LANES)).ravel()
    second = np.repeat(jobs[:, 1], LANES)
    keep = first < second
    got = sorted(zip(first[keep].tolist(), second[keep].tolist()))
    assert got == [(i, j) for i in range(count) for j in range(count) if i < j]


@pytest.mark.parametrize("size, maps, limit", [(8, 3, None), (16, 2, None), (28, 2, 40)])
def test_pair_action_maps_are_the_kernels_bit_for_bit(size, maps, limit):
    """Every pair's action map equals greedy_action_maps of the pair map (28x28: the first ``limit`` candidates,
    whose boxes still leave most of the map to a's stored value maps), whatever the chunks and threads."""
    policy = VINPolicy.pretrained(size)
    weights = KernelWeights.from_vin(policy.vin)
    clean = _solved(policy, vin_author_test_set(size)[np.arange(maps + 2)])
    pool, valid = oracle_pool(clean)
    for i in range(maps):
        cand = pool[i, valid[i]][:limit]
        seen = 0
        for threads, chunk in ((1, 7), (2, 256)):
            for pairs, actions in pair_action_maps(clean.maps.obstacles[i], clean.maps.goals[i], cand, weights,
                                                   threads, chunk):
                goals = np.repeat(clean.maps.goals[i][None], len(pairs), axis=0)
                ref = greedy_action_maps(_pair_maps(clean.maps.obstacles[i], cand, pairs), goals, weights)
                np.testing.assert_array_equal(actions, ref)
                seen += len(pairs)
        assert seen == 2 * len(cand) * (len(cand) - 1) // 2


@pytest.mark.parametrize("size, count", [(8, 40), (16, 4)])
def test_fast_pair_oracle_equals_the_exhaustive_one(size, count, previous_vin8):
    """Per-map arrays identical to the plain exhaustive search (every pair map planned from scratch)."""
    policy = previous_vin8 if size == 8 else VINPolicy.pretrained(size)
    clean = _solved(policy, generate_maps(count + 10, size, seed=11)).subset(np.arange(count))
    fast = oracle_pairs(policy, clean)
    plain = oracle_pairs(policy, clean, exhaustive=True)
    assert set(fast) == set(plain)
    for k in plain:
        np.testing.assert_array_equal(fast[k], plain[k], err_msg=k)
    if size == 8:
        assert fast["success_cost"].any(), "no pair fools the VIN here: the check would prove little"


@pytest.mark.slow
def test_fast_pair_oracle_equals_the_exhaustive_one_at_28():
    """The same on one 28x28 map of the authors' test set (about 100,000 pairs; a minute)."""
    policy = VINPolicy.pretrained(28)
    clean = _solved(policy, vin_author_test_set(28)[np.arange(3)]).subset(np.arange(1))
    fast = oracle_pairs(policy, clean)
    plain = oracle_pairs(policy, clean, exhaustive=True)
    for k in plain:
        np.testing.assert_array_equal(fast[k], plain[k], err_msg=k)


def test_torch_backend_takes_the_exhaustive_path(previous_vin8):
    """A victim off the numba kernel is planned pair by pair with its own plan_arrays: the same arrays."""
    clean = _solved(previous_vin8, generate_maps(12, 8, seed=3)).subset(np.arange(5))
    fast = oracle_pairs(previous_vin8, clean)
    torch_policy = VINPolicy(previous_vin8.vin, 8, backend="torch")
    plain = oracle_pairs(torch_policy, clean)
    for k in ("success_steps", "success_cost", "queries"):
        np.testing.assert_array_equal(fast[k], plain[k])


def test_fixed_action_maps_check_their_maps():
    maps = generate_maps(2, 8, seed=0)
    with pytest.raises(ValueError, match="action maps"):
        FixedActionMaps(np.zeros((3, 8, 8), dtype=np.int64)).plan_arrays(maps, 10)
