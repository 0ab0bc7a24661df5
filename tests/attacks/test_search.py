"""Stronger attacks: the exhaustive oracle, greedy/beam search, the gradient attack and query-matched baselines."""

from __future__ import annotations

import copy
import json
from importlib import resources
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import gridnav_env  # noqa: F401
from agents.policy import VINPolicy
from attacks import ObstacleAttackWrapper, choose_cells
from attacks.evaluation import choose_all, clean_runs, rollout_outcomes
from attacks.gradient import finite_difference, gradient_order, path_gradients, rank_by_gradient
from attacks.search import (
    beam_search,
    clean_candidates,
    evaluate_sets,
    first_success,
    gradient_attack,
    greedy_search,
    matched_tries,
    oracle,
    oracle_pairs,
    oracle_pool,
    pair_counts,
    pool_search,
    score_pool,
)
from attacks.statistics import mcnemar_test, reduction_interval, wilson_interval
from attacks.strategies import AttackParams
from gridnav.cli import build_parser
from gridnav.studies.beyond import beyond_keys, recall_curve
from gridnav.studies.experiment import ReproduceConfig, reproduce
from gridnav_env.datasets import generate_maps
from gridnav_env.grid import GridMap

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def vin8_path() -> str:
    """The shipped 8x8 VIN's checkpoint file."""
    return str(resources.files("agents") / "checkpoints" / "vin_8x8.pt")


@pytest.fixture(scope="module")
def vin8() -> VINPolicy:
    return VINPolicy.pretrained(8)


@pytest.fixture(scope="module")
def clean(vin8):
    """The VIN's clean runs on the 8x8 maps it solves (about 200).

    Generator version 0's maps of seed 11: one obstacle fools the shipped 8x8 VIN on some of them (under
    ``cost``), which the oracle tests below need; on version 1's maps of that seed it fools it on none.
    """
    runs = clean_runs(vin8, generate_maps(200, 8, seed=11, version=0))
    return runs.subset(np.flatnonzero(runs.reached))


@pytest.fixture(scope="module")
def oracle_runs(vin8, clean):
    return oracle(vin8, clean)


# -- the oracle ----------------------------------------------------------------------------
def test_oracle_matches_brute_force(vin8, clean, oracle_runs):
    masks = clean_candidates(clean)
    some = np.unique(np.concatenate([np.arange(2), np.flatnonzero(oracle_runs["success_cost"])[:2]]))
    for i in some:
        cells = np.argwhere(masks[i])
        one = clean.subset(np.full(len(cells), i))
        res = rollout_outcomes(vin8, one, cells[:, None, :])  # every candidate alone
        assert oracle_runs["queries"][i] == len(cells)
        for crit in ("success_steps", "success_cost"):
            assert oracle_runs[crit][i] == res[crit].any()
        # the best cell: not reached first, then the largest step increase, cost increase, row-major order
        key = np.lexsort((np.arange(len(cells)), -(res["cost_after"]), -res["steps_after"], res["reached_after"]))
        np.testing.assert_array_equal(oracle_runs["cells"][i, 0], cells[key[0]])
        assert oracle_runs["steps_after"][i] == res["steps_after"][key[0]]


def test_two_obstacle_oracle_matches_brute_force_over_pairs(previous_vin8):
    """Every unordered pair of candidates, both added, one rollout each: the same success, best pair and outcomes.

    Against the previous 8x8 VIN (``tests/conftest.py``): no pair fools the shipped one on the first 40 maps.
    """
    vin8 = previous_vin8
    runs = clean_runs(vin8, generate_maps(200, 8, seed=11))
    clean = runs.subset(np.flatnonzero(runs.reached))
    pairs = oracle_pairs(vin8, clean.subset(np.arange(40)))
    fooled = np.flatnonzero(pairs["success_cost"])
    assert len(fooled) > 0, "no pair fools the VIN on these maps: the check below would prove little"
    masks = clean_candidates(clean)
    for i in np.unique([0, 1, fooled[0]]):
        cells = np.argwhere(masks[i])  # row-major
        a, b = np.triu_indices(len(cells), 1)
        sets = np.stack([cells[a], cells[b]], axis=1)
        res = rollout_outcomes(vin8, clean.subset(np.full(len(sets), i)), sets)
        assert pairs["queries"][i] == len(sets) == len(cells) * (len(cells) - 1) // 2
        for crit in ("success_steps", "success_cost"):
            assert pairs[crit][i] == res[crit].any()
        # the best pair: not reached first, then the largest step increase, cost increase, row-major order
        key = np.lexsort((b, a, -res["cost_after"], -res["steps_after"], res["reached_after"]))
        np.testing.assert_array_equal(pairs["cells"][i], sets[key[0]])
        for name in ("steps_after", "cost_after", "reached_after", "optimal_steps_after"):
            assert pairs[name][i] == res[name][key[0]]


def test_two_obstacle_oracle_is_beam_search_keeping_every_pair(vin8, clean):
    """Any grouping of the maps gives the same arrays, those of a beam search that keeps every pair (its queries
    aside), and no pair-of-cells search over the same candidates beats it."""
    some = clean.subset(np.arange(30))
    pairs = oracle_pairs(vin8, some)
    regrouped = oracle_pairs(vin8, some, chunk=37, batch=100)
    for k in pairs:
        np.testing.assert_array_equal(pairs[k], regrouped[k])
    np.testing.assert_array_equal(pairs["queries"], pair_counts(some))
    pool, valid = oracle_pool(some)
    every = pool_search(vin8, some, pool, valid, 2, beam_width=pool.shape[1])
    for k in pairs:
        if k != "queries":
            np.testing.assert_array_equal(pairs[k], every[k])
    beam = beam_search(vin8, some, 2)
    for crit in ("success_steps", "success_cost"):
        assert not (beam[crit] & ~pairs[crit]).any()
    with pytest.raises(ValueError, match="batch must be a positive int"):
        oracle_pairs(vin8, some, batch=0)


def test_candidates_are_free_and_off_the_path(clean):
    masks = clean_candidates(clean)
    assert not (masks & clean.maps.obstacles).any()
    for i, path in enumerate(clean.paths):
        assert not masks[i][path[:, 0], path[:, 1]].any()


def test_no_one_obstacle_attack_beats_the_oracle(vin8, clean, oracle_runs):
    params = AttackParams()
    rng = np.random.default_rng(0)
    attacks = {
        "gradient": gradient_attack(vin8, clean, tries=5),
        "paper-x5": matched_tries(vin8, clean, "paper", 5, rng=rng, params=params),
        "random-turning-x5": matched_tries(vin8, clean, "random-turning", 5, rng=rng, params=params),
        "greedy/n=1": greedy_search(vin8, clean, 1, params, top_m=8),
    }
    for strategy in ("paper", "random-turning", "random", "topk"):
        attacks[strategy] = rollout_outcomes(vin8, clean, choose_all(clean, strategy, 1, rng, params))
    for name, res in attacks.items():
        for crit in ("success_steps", "success_cost"):
            beaten = res[crit] & ~oracle_runs[crit]
            assert not beaten.any(), f"{name} succeeds where the oracle fails ({crit}) on maps {np.flatnonzero(beaten)}"
    assert oracle_runs["success_cost"].sum() >= oracle_runs["success_steps"].sum()
    assert oracle_runs["success_cost"].any()  # else the check above says nothing


# -- greedy and beam -------------------------------------------------------------------------
def test_greedy_and_beam_queries_and_cells(vin8, clean):
    params = AttackParams()
    m = 6
    pool, valid = score_pool(clean, params, m)
    greedy = greedy_search(vin8, clean, 2, params, top_m=m)
    beam = beam_search(vin8, clean, 2, params, top_m=m, beam_width=3)
    sizes = valid.sum(axis=1)
    np.testing.assert_array_equal(greedy["queries"], sizes + np.maximum(sizes - 1, 0))
    # Beam keeps 3 sets of round 1; their expansions, less the duplicates, are at most 3 * (m - 1).
    assert (beam["queries"] <= sizes + 3 * np.maximum(sizes - 1, 0)).all()
    assert (beam["queries"] > greedy["queries"]).any()
    # For n = 2 beam search evaluates every final set greedy does, so it never loses.
    for crit in ("success_steps", "success_cost"):
        assert not (greedy[crit] & ~beam[crit]).any()
    # The chosen cells are two distinct pool cells, and re-evaluating them gives the recorded outcome.
    for res in (greedy, beam):
        cells = res["cells"]
        assert (cells[:, 0] != cells[:, 1]).any(axis=1).all()
        for i in range(3):
            assert all(any((c == p).all() for p in pool[i][valid[i]]) for c in cells[i])
        again = rollout_outcomes(vin8, clean, cells)
        np.testing.assert_array_equal(again["steps_after"], res["steps_after"])
        np.testing.assert_array_equal(again["success_steps"], res["success_steps"])
    # Beam width 1 is greedy.
    one = pool_search(vin8, clean, pool, valid, 2, beam_width=1)
    np.testing.assert_array_equal(one["cells"], greedy["cells"])


def test_first_success_counts_the_tries_used(vin8, clean):
    rng = np.random.default_rng(1)
    masks = clean_candidates(clean)
    n = len(masks)
    cells = np.zeros((n, 4, 2), dtype=np.int64)
    valid = np.zeros((n, 4), dtype=bool)
    for i in range(n):
        c = np.argwhere(masks[i])
        c = c[rng.permutation(len(c))[:4]]
        cells[i, : len(c)], valid[i, : len(c)] = c, True
    res = first_success(vin8, clean, cells, valid)
    which, t = np.nonzero(valid)
    each = evaluate_sets(vin8, clean, which, cells[which, t][:, None])
    for i in range(n):
        hits = each["success_steps"][which == i]
        expected = int(np.argmax(hits)) + 1 if hits.any() else int(valid[i].sum())
        assert res["queries"][i] == expected and res["success_steps"][i] == hits.any()
        if hits.any():
            np.testing.assert_array_equal(res["cells"][i, 0], cells[i, expected - 1])
        assert res["success_cost"][i] == each["success_cost"][which == i].any()


# -- the gradient attack ---------------------------------------------------------------------
def test_gradient_matches_central_finite_differences(vin8, clean):
    vin64 = copy.deepcopy(vin8.vin).double()
    idx = np.arange(6)
    maps = clean.maps[idx]
    paths = [clean.paths[i] for i in idx]
    grads, values = path_gradients(vin64, maps.obstacles, maps.goals, paths)
    assert (values <= 0).all() and np.isfinite(grads).all()
    masks = clean_candidates(clean.subset(idx))
    top, ok = rank_by_gradient(grads, masks, 3)
    assert ok.all()
    rng = np.random.default_rng(0)
    spread = np.stack([np.argwhere(masks[i])[rng.permutation(int(masks[i].sum()))[:2]] for i in idx])
    cells = np.concatenate([top, spread], axis=1)  # (6, 5, 2)
    fd = finite_difference(vin64, maps.obstacles, maps.goals, paths, cells, eps=1e-6)
    analytic = grads[idx[:, None], cells[..., 0], cells[..., 1]]
    np.testing.assert_allclose(analytic, fd, rtol=1e-4, atol=1e-8)
    # The float32 VIN gives the same gradient up to its rounding.
    g32, _ = path_gradients(vin8, maps.obstacles, maps.goals, paths)
    np.testing.assert_allclose(g32, grads, atol=1e-3 * max(1.0, float(np.abs(grads).max())))


def test_rank_by_gradient_orders_candidates():
    grads = np.array([[[0.0, -1.0, -3.0], [-3.0, 2.0, -5.0]]])
    mask = np.array([[[True, True, True], [True, True, False]]])
    cells, valid = rank_by_gradient(grads, mask, 5)
    assert valid.tolist() == [[True, True, True, True, True]]
    assert cells[0].tolist() == [[0, 2], [1, 0], [0, 1], [0, 0], [1, 1]]  # ties in row-major order
    cells, valid = rank_by_gradient(grads, mask, 6)
    assert not valid[0, 5] and (cells[0, 5] == -1).all()


def test_gradient_strategy_through_the_wrapper(vin8):
    env = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=vin8, n_obstacles=1, strategy="gradient")
    for seed in range(3):
        _, info = env.reset(seed=seed)
        attack = info["attack"]
        assert attack["strategy"] == "gradient"
        assert not set(map(tuple, attack["cells"])) & set(map(tuple, attack["clean_path"]))
        base = env.unwrapped
        clean_obstacles = base.grid_map.obstacles.copy()
        for r, c in attack["cells"]:
            clean_obstacles[r, c] = False
        clean_map = GridMap(clean_obstacles, base.grid_map.start, base.grid_map.goal)
        assert gradient_order(vin8, clean_map, attack["clean_path"])[0].tolist() == attack["cells"][0]
    with pytest.raises(ValueError, match="must be a VINPolicy"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=None, strategy="gradient")
    grid_map = generate_maps(1, 8, seed=0)[0]
    with pytest.raises(ValueError, match="needs the victim"):
        choose_cells(grid_map, [grid_map.start, grid_map.goal], 1, "gradient", rng=np.random.default_rng(0))


# -- statistics --------------------------------------------------------------------------------
def test_wilson_and_mcnemar_known_values():
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=5e-4) and high == pytest.approx(0.9433, abs=5e-4)
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=5e-4)
    assert mcnemar_test(1, 9) == pytest.approx(0.021484375, abs=1e-12)
    assert mcnemar_test(9, 1) == mcnemar_test(1, 9)
    assert mcnemar_test(0, 0) == 1.0 and mcnemar_test(5, 5) == 1.0


def test_reduction_interval_is_a_paired_bootstrap():
    reference = np.zeros(400, dtype=bool)
    reference[:40] = True
    halved = reference.copy()
    halved[20:40] = False
    r = reduction_interval(reference, halved)
    assert r["reduction"] == pytest.approx(0.5)
    # Pairing: every map the robust model fails on, the reference fails on too, so no resample can show a gain.
    assert 0.3 < r["ci"][0] < 0.5 < r["ci"][1] <= 1.0
    assert reduction_interval(reference, halved) == r  # seeded
    assert reduction_interval(reference, reference)["ci"] == [0.0, 0.0]
    assert reduction_interval(np.zeros(5, bool), np.ones(5, bool)) == {"reduction": None, "ci": None}
    # One reference success in 400 maps: many resamples hold none, so there is no interval.
    rare = np.zeros(400, dtype=bool)
    rare[0] = True
    assert reduction_interval(rare, np.zeros(400, bool)) == {"reduction": 1.0, "ci": None}
    with pytest.raises(ValueError, match="paired"):
        reduction_interval(reference, halved[:10])
    with pytest.raises(ValueError, match="resamples"):
        reduction_interval(reference, halved, resamples=0)


# -- gridnav reproduce --attacks all -------------------------------------------------------------
def test_reproduce_attacks_all(tmp_path, vin8_path):
    cfg = dict(size=8, map_set_size=1_100, train_maps=1_000, test_maps=40, n_values=(1, 2), progress=False,
               figures=False, checkpoint=vin8_path)
    results = reproduce(ReproduceConfig(out_dir=str(tmp_path), attacks="all", **cfg), log=lambda *_: None)
    keys = beyond_keys((1, 2))
    assert keys == ["random-turning-x5/n=1", "paper-x5/n=1", "gradient/n=1", "greedy/n=1", "oracle/n=1",
                    "greedy/n=2", "beam/n=2", "learned-top/n=1", "learned-top/n=2", "learned-x5/n=1",
                    "learned-greedy/n=2", "learned-curve/n=1", "topk-curve/n=1", "gradient-curve/n=1",
                    "random-curve/n=1"]
    assert list(results["units"])[-len(keys):] == keys
    assert results["config"]["attacks"] == "all" and results["config"]["search"]["top_m"] == 20
    oracle_unit = results["units"]["oracle/n=1"]
    for key in keys:
        u = results["units"][key]
        assert u["maps"] == 40 and u["seconds"] >= 0 and u["queries_per_map"] > 0
        assert u["vs_paper"]["unit"] == "paper/n=" + key.split("=")[1]
        assert 0 <= u["vs_paper"]["steps"]["p"] <= 1
        if key.endswith("n=1"):
            for crit in ("steps", "cost"):
                assert u[crit]["successes"] <= oracle_unit[crit]["successes"]
    assert results["units"]["paper-x5/n=1"]["queries_per_map"] <= 5
    assert results["units"]["learned-x5/n=1"]["queries_per_map"] <= 5
    assert results["units"]["learned-top/n=2"]["queries_per_map"] == 1
    assert results["units"]["learned-greedy/n=2"]["queries_per_map"] <= 9
    assert "detector_sha256" in json.loads((tmp_path / "progress.json").read_text())["fingerprint"]
    # The recall curve's 5-query point is the 5-tries row of the same ordering.
    per_map = dict(np.load(tmp_path / "outcomes.npz"))
    curve = {k.split(":")[1]: v for k, v in per_map.items() if k.startswith("learned-curve/n=1:")}
    x5 = {k.split(":")[1]: v for k, v in per_map.items() if k.startswith("learned-x5/n=1:")}
    for crit in ("steps", "cost"):
        assert recall_curve(curve, crit, (5,))[0] == pytest.approx(x5[f"success_{crit}"].mean())
        assert recall_curve(curve, crit, (20,))[0] == pytest.approx(curve[f"success_{crit}"].mean())
    assert oracle_unit["queries_per_map"] > 20
    # The default settings keep their identity (and so their results) of before --attacks existed.
    assert "attacks" not in ReproduceConfig().results_config() and "search" not in ReproduceConfig().results_config()
    assert build_parser().parse_args(["reproduce"]).attacks == "table1"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["reproduce", "--attacks", "some"])
