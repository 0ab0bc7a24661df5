"""The fast paths of planning and attack evaluation against their references.

* The fused numba VI kernel and the torch VIN, both float32, against a float64
  run of the same network (the same float32 weights, exact to float64), under
  an error model of float32 rounding that holds on any CPU.
* The batched scorer and top-m ranking against the single-map scorer and
  ``rank_candidates``, bit for bit.

The error model. The VIN's learned value iteration amplifies rounding: K = 36
iterations of ``v = max_c (q_r + conv(v, w))`` with up to 3.9 = max_c sum |w_c|
(the shipped 28x28 VIN), so the worst-case forward bound (every rounding error
adding up with one sign) grows like 3.9^36 and says nothing. Which action a
float32 path picks where two logits are close depends on the CPU: its SIMD
width decides the order of torch's (oneDNN's) additions and of the folded
weights' einsum. So the test compares each float32 path with float64 under a
Monte Carlo model of rounding (:func:`_float64_reference`): the float64
network is run again with a random error added to every value it stores (the
reward map, q_r, each iteration's q, the logits), uniform up to the
worst-case rounding of that value's sum, ``gamma_n * sum |terms|``
(``gamma_n = n u / (1 - n u)``, u = 2^-24; n the terms of the sum, so any
order of addition and fused multiply-adds are covered). The spread ``sigma``
of the logits over those runs is the model's float32 error at each cell.
Measured (300 generated 28x28 maps of seed 12345 and 300 of the authors'):
torch's float32 logits are at most 3.3 sigma from float64 (median error 9e-6
against a median sigma 1.2e-4); on 1,800 further maps with every weight moved
by one float32 ulp (as another CPU's fold would), the kernel picked another
action than float64 on one cell, 0.06 sigma of the two logits' gap. The tests
allow :data:`Z` = 8 sigma and check that the model leaves few free cells in
doubt (0.19% at 28x28, none at 8x8 and 16x16), so an action picked by another
function still fails.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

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

#: float32 unit roundoff.
UNIT_ROUNDOFF = 2.0**-24

#: How many sigmas of the error model a float32 logit may be from float64 (measured: at most 3.3).
Z = 8.0

#: Monte Carlo runs of the error model.
REPLICAS = 6


def _gamma(n: int) -> float:
    return n * UNIT_ROUNDOFF / (1 - n * UNIT_ROUNDOFF)


def _float64_reference(weights: KernelWeights, obstacles: np.ndarray, goals: np.ndarray,
                       replicas: int = REPLICAS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """float64 logits ``(B, 8, H, W)`` of the VIN that ``weights`` hold, and the error model's sigma per logit."""

    def t(a: np.ndarray, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.from_numpy(a.astype(np.float64)).reshape(shape)

    rw, rb = t(weights.reward, (1, 2, 3, 3)), t(weights.reward_bias, (1,))
    qw, ww, fc = t(weights.q, (10, 1, 3, 3)), t(weights.w, (10, 1, 3, 3)), t(weights.fc, (8, 10))
    x = vin_input(torch.from_numpy(obstacles), torch.from_numpy(np.asarray(goals, dtype=np.int64))).double()

    def run(gen: torch.Generator | None) -> np.ndarray:
        def stored(value: torch.Tensor, magnitude: torch.Tensor, terms: int) -> torch.Tensor:
            if gen is None:
                return value
            noise = 2 * torch.rand(value.shape, generator=gen, dtype=torch.float64) - 1
            return value + _gamma(terms) * magnitude * noise

        with torch.no_grad():
            r = stored(F.conv2d(x, rw, rb, padding=1), F.conv2d(x.abs(), rw.abs(), rb.abs(), padding=1), 19)
            q_r = stored(F.conv2d(r, qw, padding=1), F.conv2d(r.abs(), qw.abs(), padding=1), 9)
            q = q_r
            for _ in range(weights.k):
                v = q.amax(1, keepdim=True)
                q = stored(q_r + F.conv2d(v, ww, padding=1), q_r.abs() + F.conv2d(v.abs(), ww.abs(), padding=1), 10)
            logits = torch.einsum("ac,bchw->bahw", fc, q)
            return stored(logits, torch.einsum("ac,bchw->bahw", fc.abs(), q.abs()), 10).numpy()

    exact = run(None)
    gen = torch.Generator().manual_seed(seed)
    sigma = np.stack([run(gen) for _ in range(replicas)]).std(axis=0, ddof=1)
    return exact, sigma


def _torch_logits(vin: VIN, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        x = vin_input(torch.from_numpy(obstacles), torch.from_numpy(np.asarray(goals, dtype=np.int64)))
        return vin.logits_map(x, fold=True).numpy().astype(np.float64)  # (B, 8, H, W)


def _admissible(actions: np.ndarray, exact: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Where ``actions`` is, under the error model, as good as float64's best action: its float64 logit is
    within Z sigma (of the two logits together) of the best one."""
    best = exact.argmax(axis=1)[:, None]
    picked = actions[:, None]
    gap = np.take_along_axis(exact, best, 1) - np.take_along_axis(exact, picked, 1)
    spread = np.hypot(np.take_along_axis(sigma, best, 1), np.take_along_axis(sigma, picked, 1))
    return (gap <= Z * spread)[:, 0]


def _check_against_float64(vin: VIN, obstacles: np.ndarray, goals: np.ndarray) -> dict[str, float]:
    """Assert that both float32 paths agree with float64 under the error model; return what was measured."""
    weights = KernelWeights.from_vin(vin)
    exact, sigma = _float64_reference(weights, obstacles, goals)
    torch_logits = _torch_logits(vin, obstacles, goals)
    error = np.abs(torch_logits - exact) / np.maximum(sigma, np.finfo(np.float64).tiny)
    assert error.max() <= Z, f"torch's float32 logits are {error.max():.1f} sigma from float64"
    paths = {"kernel": greedy_action_maps(obstacles, goals, weights),
             "torch": VINPolicy(vin, obstacles.shape[1], backend="torch").action_maps(obstacles, goals)}
    measured = {"max_sigma_torch": float(error.max())}
    for name, actions in paths.items():
        differ = actions != exact.argmax(axis=1)
        bad = np.argwhere(differ & ~_admissible(actions, exact, sigma))
        assert not len(bad), f"{name} picks an action float64 rules out at (map, row, col) {bad[:5].tolist()}"
        measured[f"differ_{name}"] = int(differ.sum())
    # What the model leaves in doubt: free cells where some other action is also admissible.
    doubt = np.zeros(obstacles.shape, dtype=bool)
    for a in range(exact.shape[1]):
        doubt |= (exact.argmax(axis=1) != a) & _admissible(np.full(obstacles.shape, a), exact, sigma)
    measured["doubt_free"] = float(doubt[~obstacles].mean())
    return measured


@pytest.mark.parametrize("size, maps", [(8, 1000), (16, 500), (28, 200)])
def test_both_paths_agree_with_float64_on_the_authors_test_sets(size, maps):
    data = vin_author_test_set(size)[:maps]
    measured = _check_against_float64(VINPolicy.pretrained(size).vin, data.obstacles, data.goals)
    # Measured: 0.19% of free cells in doubt at 28x28, none at 8x8 and 16x16.
    assert measured["doubt_free"] <= {8: 1e-4, 16: 1e-3, 28: 5e-3}[size], measured


def test_both_paths_agree_with_float64_on_generated_maps():
    """The 300 maps on which an AVX2 CPU's kernel and torch picked different actions at one cell of map 119."""
    maps = generate_maps(300, 28, seed=12345)
    measured = _check_against_float64(VINPolicy.pretrained(28).vin, maps.obstacles, maps.goals)
    assert measured["doubt_free"] <= 5e-3, measured


@pytest.mark.parametrize("size, k", [(8, 1), (8, 10), (16, 3)])
def test_both_paths_agree_with_float64_for_random_weights(size, k):
    """Untrained weights (larger ones than training leaves, so values differ at every cell) and other K."""
    torch.manual_seed(k)
    vin = VIN(k)
    with torch.no_grad():
        vin.w.normal_(std=0.3)
    maps = generate_maps(2 * LANES + 3, size, seed=k)  # two full blocks and a partial one
    measured = _check_against_float64(vin, maps.obstacles, maps.goals)
    assert measured["doubt_free"] <= 1e-3, measured


def test_the_float64_check_fails_for_another_function():
    """Weights 1% off give actions that the error model rules out: the check can fail."""
    maps = vin_author_test_set(16)[:64]
    vin = VINPolicy.pretrained(16).vin
    weights = KernelWeights.from_vin(vin)
    exact, sigma = _float64_reference(weights, maps.obstacles, maps.goals)
    nudged = KernelWeights(weights.reward, weights.reward_bias, weights.q, weights.w * np.float32(1.01), weights.fc,
                           weights.k)
    actions = greedy_action_maps(maps.obstacles, maps.goals, nudged)
    assert (~_admissible(actions, exact, sigma)).sum() > 0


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
