"""The fast paths of planning and attack evaluation against their references.

* The fused numba VI kernel against the torch VIN: the same greedy action maps,
  except at float ties. Agreement measured (every cell of every map, obstacle
  cells included): the shipped VINs on the authors' test sets, 100% at 8x8,
  16x16 and 28x28 (1,000 maps each, no cell differs); on 2,000 generated maps
  of each size (seed 12345), 100% at 8x8 and 16x16, and at 28x28 one cell of
  1,568,000 (an obstacle cell whose two best logits differ by 4e-7, relative).
* The batched scorer and top-m ranking against the single-map scorer and
  ``rank_candidates``, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents import VIN, VINPolicy
from agents import policy as policy_module
from agents.vi_kernel import LANES, KernelWeights, greedy_action_maps, kernel_fits
from agents.vin import vin_input
from attacks import scoring
from attacks.evaluation import clean_runs
from attacks.scoring import rank_candidates, vulnerability_scores, vulnerability_scores_batch
from attacks.search import clean_candidates, oracle, top_ranked
from gridnav_env.datasets import generate_maps, vin_author_test_set

pytest.importorskip("numba")

#: Where the two paths disagree, the torch logits of the two actions must be this close (relative): a float tie.
TIE_TOLERANCE = 1e-4


def _torch_logits(vin: VIN, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        x = vin_input(torch.from_numpy(obstacles), torch.from_numpy(np.asarray(goals, dtype=np.int64)))
        return vin.logits_map(x, fold=True).numpy()  # (B, 8, H, W)


def _compare(vin: VIN, obstacles: np.ndarray, goals: np.ndarray) -> tuple[float, int]:
    """Agreement rate of the two paths over all cells; asserts that every disagreement is a float tie.

    Returns the agreement rate and the number of cells that differ.
    """
    ours = greedy_action_maps(obstacles, goals, KernelWeights.from_vin(vin))
    theirs = VINPolicy(vin, obstacles.shape[1], backend="torch").action_maps(obstacles, goals)
    differ = np.argwhere(ours != theirs)
    if len(differ):
        logits = _torch_logits(vin, obstacles[np.unique(differ[:, 0])], goals[np.unique(differ[:, 0])])
        row = {m: i for i, m in enumerate(np.unique(differ[:, 0]))}
        for m, i, j in differ:
            cell = logits[row[m], :, i, j]
            top = cell.max()
            # The kernel's action is (within float rounding) as good as torch's: a tie, not a different function.
            gap = top - cell[ours[m, i, j]]
            assert gap <= TIE_TOLERANCE * max(abs(top), 1e-6), (m, i, j, cell, ours[m, i, j], theirs[m, i, j])
    return float((ours == theirs).mean()), len(differ)


@pytest.mark.parametrize("size", [8, 16, 28])
def test_same_action_maps_as_torch_on_the_authors_test_sets(size):
    maps = vin_author_test_set(size)
    rate, differ = _compare(VINPolicy.pretrained(size).vin, maps.obstacles, maps.goals)
    # Measured: no cell differs at any size; a few float ties would be allowed by _compare.
    assert rate >= 1 - 1e-5, (rate, differ)


def test_same_action_maps_as_torch_on_generated_maps():
    maps = generate_maps(300, 28, seed=12345)
    rate, differ = _compare(VINPolicy.pretrained(28).vin, maps.obstacles, maps.goals)
    assert rate >= 1 - 1e-5, (rate, differ)


@pytest.mark.parametrize("size, k", [(8, 1), (8, 10), (16, 3)])
def test_same_action_maps_for_random_weights(size, k):
    """Untrained weights (larger ones than training leaves, so values differ at every cell) and other K."""
    torch.manual_seed(k)
    vin = VIN(k)
    with torch.no_grad():
        vin.w.normal_(std=0.3)
    maps = generate_maps(2 * LANES + 3, size, seed=k)  # two full blocks and a partial one
    rate, _ = _compare(vin, maps.obstacles, maps.goals)
    assert rate >= 0.999


def test_the_torch_path_is_what_the_kernel_is_compared_with():
    """The comparison can fail: a kernel run with other weights gives other actions."""
    maps = vin_author_test_set(8)[:64]
    vin = VINPolicy.pretrained(8).vin
    weights = KernelWeights.from_vin(vin)
    flipped = KernelWeights(
        weights.reward, weights.reward_bias, weights.q, weights.w, weights.fc[::-1].copy(), weights.k
    )
    good = greedy_action_maps(maps.obstacles, maps.goals, weights)
    bad = greedy_action_maps(maps.obstacles, maps.goals, flipped)
    assert (good != bad).mean() > 0.5


def test_threads_and_batch_sizes_do_not_change_the_result():
    maps = generate_maps(LANES + 5, 16, seed=4)
    weights = KernelWeights.from_vin(VINPolicy.pretrained(16).vin)
    full = greedy_action_maps(maps.obstacles, maps.goals, weights, threads=2)
    assert np.array_equal(greedy_action_maps(maps.obstacles, maps.goals, weights, threads=1), full)
    for lo, hi in ((0, 1), (3, 4 + LANES), (LANES, LANES + 5)):
        assert np.array_equal(greedy_action_maps(maps.obstacles[lo:hi], maps.goals[lo:hi], weights), full[lo:hi])
    empty = greedy_action_maps(maps.obstacles[:0], maps.goals[:0], weights)
    assert empty.shape == (0, 16, 16) and empty.dtype == np.int64


def test_kernel_input_errors():
    maps = generate_maps(2, 8, seed=0)
    weights = KernelWeights.from_vin(VINPolicy.pretrained(8).vin)
    with pytest.raises(ValueError, match=r"obstacles must be \(B, H, W\)"):
        greedy_action_maps(maps.obstacles[0], maps.goals, weights)
    with pytest.raises(ValueError, match="goals must be"):
        greedy_action_maps(maps.obstacles, maps.goals[:1], weights)
    with pytest.raises(ValueError, match="cells of the 8x8 grid"):
        greedy_action_maps(maps.obstacles, np.array([[0, 0], [8, 1]]), weights)
    with pytest.raises(ValueError, match="threads"):
        greedy_action_maps(maps.obstacles, maps.goals, weights, threads=0)
    with pytest.raises(ValueError, match="10 q channels and 8 actions"):
        KernelWeights.from_vin(VIN(3, l_q=4))


def test_policy_backends():
    vin = VINPolicy.pretrained(8).vin
    maps = vin_author_test_set(8)[:40]
    auto = VINPolicy(vin, 8)
    assert auto.backend == "auto" and auto.uses_numba
    torch_path = VINPolicy(vin, 8, backend="torch")
    assert not torch_path.uses_numba
    assert np.array_equal(auto.action_maps(maps.obstacles, maps.goals),
                          torch_path.action_maps(maps.obstacles, maps.goals))
    for a, b in zip(auto.plan_arrays(maps), torch_path.plan_arrays(maps)):
        assert np.array_equal(a, b)
    auto.backend = "torch"
    assert not auto.uses_numba
    with pytest.raises(ValueError, match="backend must be one of"):
        VINPolicy(vin, 8, backend="jax")
    other = VIN(3, l_q=4)
    assert not kernel_fits(other) and not VINPolicy(other, 8).uses_numba  # auto falls back to torch
    with pytest.raises(ValueError, match="10 q channels"):
        VINPolicy(other, 8, backend="numba")


def test_without_numba_auto_plans_with_torch(monkeypatch):
    monkeypatch.setattr(policy_module, "NUMBA_AVAILABLE", False)
    policy = VINPolicy.pretrained(8)
    assert not policy.uses_numba
    maps = vin_author_test_set(8)[:8]
    assert policy.action_maps(maps.obstacles, maps.goals).shape == (8, 8, 8)
    with pytest.raises(ValueError, match="needs numba"):
        policy.backend = "numba"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_plans_with_torch_and_agrees_with_the_kernel():
    policy = VINPolicy.pretrained(28, device="cuda")
    assert not policy.uses_numba
    with pytest.raises(ValueError, match="runs on the CPU"):
        policy.backend = "numba"
    maps = vin_author_test_set(28)[:200]
    ours = greedy_action_maps(maps.obstacles, maps.goals, KernelWeights.from_vin(policy.vin))
    assert (policy.action_maps(maps.obstacles, maps.goals) == ours).mean() >= 1 - 1e-4


# -- batched attack evaluation -------------------------------------------------------------
@pytest.fixture(scope="module")
def clean16():
    maps = generate_maps(120, 16, seed=21)
    return clean_runs(VINPolicy.pretrained(16), maps)


@pytest.mark.parametrize("params", [{}, {"theta1": 2.5, "theta2": 1.5, "omega3": 0.3}, {"omega3": 0.0}])
def test_batched_scores_are_the_single_map_scores_bit_for_bit(clean16, params):
    maps = clean16.maps
    # Paths with blocked moves (repeated cells), a single cell, and no turning point, beside the victim's.
    paths = [*clean16.paths[:-3], np.array([[1, 1], [1, 2], [1, 2], [2, 3], [2, 3]]), np.array([[5, 5]]),
             np.array([[3, 1], [3, 2], [3, 3], [3, 4]])]
    batch = vulnerability_scores_batch(maps.obstacles, paths, **params)
    single = np.stack([vulnerability_scores(maps.obstacles[i], paths[i], **params) for i in range(len(maps))])
    assert batch.dtype == np.float64 and np.array_equal(batch.view(np.int64), single.view(np.int64))
    assert vulnerability_scores_batch(maps.obstacles[:0], []).shape == (0, 16, 16)


def test_batched_scores_do_not_depend_on_the_chunking(clean16, monkeypatch):
    whole = vulnerability_scores_batch(clean16.maps.obstacles, clean16.paths)
    monkeypatch.setattr(scoring, "_SCORE_CHUNK_ELEMENTS", 1)  # one map per chunk
    assert np.array_equal(vulnerability_scores_batch(clean16.maps.obstacles, clean16.paths), whole)


def test_batched_scorer_input_errors(clean16):
    obstacles = clean16.maps.obstacles[:2]
    with pytest.raises(ValueError, match="one path per map"):
        vulnerability_scores_batch(obstacles, clean16.paths[:1])
    with pytest.raises(ValueError, match="outside the 16x16 grid"):
        vulnerability_scores_batch(obstacles, [clean16.paths[0], np.array([[0, 16]])])
    with pytest.raises(ValueError, match="path 1 must be a non-empty"):
        vulnerability_scores_batch(obstacles, [clean16.paths[0], np.zeros((0, 2))])
    with pytest.raises(ValueError, match="bool"):
        vulnerability_scores_batch(obstacles.astype(float), clean16.paths[:2])


@pytest.mark.parametrize("top_m", [1, 5, 300])
def test_top_ranked_is_rank_candidates_per_map(clean16, top_m):
    scores = vulnerability_scores_batch(clean16.maps.obstacles, clean16.paths)
    scores[:, 3:6] = 0.25  # ties, broken by row and then column
    masks = clean_candidates(clean16)
    masks[0] = False  # a map without candidates
    pool, valid = top_ranked(scores, masks, top_m)
    assert pool.shape == (len(masks), top_m, 2) and valid.shape == (len(masks), top_m)
    for i in range(len(masks)):
        ranked = rank_candidates(scores[i], masks[i])[:top_m]
        assert valid[i].sum() == len(ranked)
        assert np.array_equal(pool[i, : len(ranked)], ranked) and (pool[i, len(ranked):] == -1).all()


def test_oracle_is_the_same_on_both_backends(clean16):
    policy = VINPolicy.pretrained(16)
    sub = clean16.subset(np.arange(8))
    fast = oracle(policy, sub)
    policy.backend = "torch"
    slow = oracle(policy, sub)
    assert fast.keys() == slow.keys()
    for key in fast:
        assert np.array_equal(fast[key], slow[key]), key
