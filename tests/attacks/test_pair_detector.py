"""The learned pair attack: exact pool labels, the symmetric pair network, its file door and its training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from sealed_parts import reseal

from agents import VIN, VINPolicy
from agents.registry import model_path
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import clean_runs
from attacks.pair_detector import (
    INPUTS,
    PairDetector,
    PairDetectorNet,
    detector_pools,
    first_pair_success,
    pair_listwise_loss,
    pair_log_softmax,
    pool_labels,
    pool_pairs,
)
from attacks.pair_training import PairDetectorTrainConfig, pair_recall_at, train_pair_detector
from attacks.search import evaluate_sets, oracle_pairs
from gridnav.studies.beyond import pair_pool_reach
from gridnav_env.datasets import generate_maps

pytest.importorskip("numba")


@pytest.fixture(scope="module")
def weak_victim() -> VINPolicy:
    """An untrained 8x8 VIN: it is fooled by many pairs, so labels have both values."""
    torch.manual_seed(3)
    return VINPolicy(VIN(k=10), 8)


@pytest.fixture(scope="module")
def solved(weak_victim):
    """Clean runs of the weak victim on maps it solves, with the shipped 8x8 detector's pools of 8 cells."""
    maps = generate_maps(200, 8, seed=11)
    clean = clean_runs(weak_victim, maps)
    clean = clean.subset(np.flatnonzero(clean.reached)[:12])
    cells, valid, inputs = detector_pools(VulnerabilityDetector.pretrained(8), clean.maps, clean.paths, 8)
    return clean, cells, valid, inputs


def test_pool_pairs_are_every_pair_once_best_ranked_first():
    pairs = pool_pairs(6)
    assert pairs.shape == (15, 2) and (pairs[:, 0] < pairs[:, 1]).all()
    assert len({tuple(p) for p in pairs}) == 15
    assert (np.diff(pairs.sum(axis=1)) >= 0).all() and tuple(pairs[0]) == (0, 1)
    for bad in (1, 0, 129, 2.0, True):
        with pytest.raises(ValueError, match="pool_size"):
            pool_pairs(bad)


def test_pool_labels_are_the_victims_own_judgement_of_each_pair(weak_victim, solved):
    """The pair kernel's labels equal asking the victim about every pool pair map, pair by pair."""
    clean, cells, valid, _ = solved
    pairs = pool_pairs(cells.shape[1])
    labels = pool_labels(weak_victim, clean, cells, valid, pairs)
    ok = valid[:, pairs[:, 0]] & valid[:, pairs[:, 1]]
    maps, m = np.nonzero(ok)
    res = evaluate_sets(weak_victim, clean, maps, np.stack([cells[maps, pairs[m, 0]], cells[maps, pairs[m, 1]]], 1))
    assert np.array_equal(labels[maps, m, 0], res["success_steps"])
    assert np.array_equal(labels[maps, m, 1], res["success_cost"])
    assert not labels[~ok].any()
    assert 0 < labels[..., 1].sum() < ok.sum()  # the test has both outcomes to tell apart


def test_pair_network_is_symmetric_and_masks_missing_pairs(solved):
    clean, cells, valid, inputs = solved
    torch.manual_seed(0)
    net = PairDetectorNet(width=8, embed=8).eval()
    pairs = torch.from_numpy(pool_pairs(cells.shape[1]))
    x, c = torch.from_numpy(inputs), torch.from_numpy(cells)
    with torch.no_grad():
        assert torch.allclose(net(x, c, pairs), net(x, c, pairs.flip(1)), atol=1e-6)
        ok = torch.from_numpy(valid[:, pairs[:, 0]] & valid[:, pairs[:, 1]])
        ok[0, 3:] = False
        logp = pair_log_softmax(net(x, c, pairs), ok)
    assert torch.isinf(logp[~ok]).all()
    assert torch.allclose(logp.exp().sum(dim=1), torch.ones(len(cells), 2))
    assert inputs.shape[1] == len(INPUTS)


def test_listwise_loss_rewards_putting_a_fooling_pair_first():
    valid = torch.ones(1, 4, dtype=torch.bool)
    labels = torch.zeros(1, 4, 2, dtype=torch.bool)
    labels[0, 2] = True
    good, bad = torch.zeros(1, 4, 2), torch.zeros(1, 4, 2)
    good[0, 2] = 5.0
    bad[0, 0] = 5.0
    assert pair_listwise_loss(good, valid, labels) < pair_listwise_loss(bad, valid, labels)
    assert pair_listwise_loss(good, valid, torch.zeros_like(labels)) == 0.0


def test_recall_counts_maps_whose_best_pairs_hold_a_fooling_one():
    logp = np.array([[0.0, -1.0, -2.0], [-2.0, -1.0, 0.0], [0.0, -1.0, -2.0]])
    labels = np.array([[False, True, False], [False, True, False], [False, False, False]])
    valid = np.ones_like(labels)
    assert pair_recall_at(logp, valid, labels, 1) == 0.0
    assert pair_recall_at(logp, valid, labels, 2) == 1.0


def test_training_resumes_its_labels_and_ranks_pairs_of_candidates(tmp_path, weak_victim):
    detector = VulnerabilityDetector.pretrained(8)
    config = PairDetectorTrainConfig(size=8, parts=2, part_maps=40, pool_size=8, epochs=2, width=8, embed=8,
                                     threads=1, out=str(tmp_path / "pd.pt"))
    first = train_pair_detector(config, weak_victim, detector, log=None)
    parts = sorted((tmp_path / "pd.pt.labels").glob("part*.npz"))
    assert len(parts) == 2
    stamps = [p.stat().st_mtime_ns for p in parts]
    again = train_pair_detector(config, weak_victim, detector, log=None)
    assert [p.stat().st_mtime_ns for p in parts] == stamps  # the labels were read, not made again
    for a, b in zip(first.net.state_dict().values(), again.net.state_dict().values()):
        assert torch.equal(a, b)
    loaded = PairDetector.load(config.out)
    assert loaded.metadata["training"]["best_epoch"] in (1, 2)
    maps = generate_maps(30, 8, seed=4)
    clean = clean_runs(weak_victim, maps)
    cells, ok = loaded.rank_pairs(maps, clean.paths, k=5)
    assert cells.shape == (30, 5, 2, 2)
    flat = cells[..., 0] * 8 + cells[..., 1]
    assert (flat[ok][:, 0] < flat[ok][:, 1]).all()
    assert not maps.obstacles[np.nonzero(ok)[0][:, None], cells[ok][..., 0], cells[ok][..., 1]].any()
    with pytest.raises(ValueError, match="pool_size"):
        train_pair_detector(PairDetectorTrainConfig(**{**config.__dict__, "pool_size": 6}), weak_victim, detector,
                            log=None)


def test_first_pair_success_counts_queries_to_the_first_fooling_pair(weak_victim, solved):
    clean, cells, valid, _ = solved
    pairs = pool_pairs(cells.shape[1])
    labels = pool_labels(weak_victim, clean, cells, valid, pairs)
    tries = np.stack([cells[:, pairs[:, 0]], cells[:, pairs[:, 1]]], axis=2)
    ok = valid[:, pairs[:, 0]] & valid[:, pairs[:, 1]]
    out = first_pair_success(weak_victim, clean, tries, ok)
    for k, h in enumerate(("steps", "cost")):
        expect = np.where(labels[..., k].any(axis=1), np.argmax(labels[..., k], axis=1) + 1, 0)
        assert np.array_equal(out[f"queries_{h}"], expect)


def test_files_are_refused_with_one_line(tmp_path, solved):
    detector = VulnerabilityDetector.pretrained(8)
    pd = PairDetector(PairDetectorNet(width=8, embed=8), detector, 8)
    path = tmp_path / "pd.pt"
    pd.save(path)
    assert repr(PairDetector.load(path)).startswith("PairDetector(size=8, pool_size=8")
    with pytest.raises(ValueError, match="is not a pair detector"):
        PairDetector.load(model_path("detector", 8))
    blob = torch.load(path, weights_only=True)
    meta = json.loads(blob["metadata"])
    for key, value, match in (("pool_size", 1000, "pool_size"), ("net", {"width": 8}, "net settings")):
        torch.save({**blob, "metadata": json.dumps({**meta, key: value})}, tmp_path / "bad.pt")
        with pytest.raises(ValueError, match=match):
            PairDetector.load(tmp_path / "bad.pt")
    state = {k: v.clone() for k, v in blob["state_dict"].items()}
    next(iter(state.values())).fill_(float("nan"))
    torch.save({**blob, "state_dict": state}, tmp_path / "nan.pt")
    with pytest.raises(ValueError, match="nan|NaN|finite"):
        PairDetector.load(tmp_path / "nan.pt")
    with pytest.raises(ValueError, match="16x16"):
        pd.pair_log_probabilities(generate_maps(2, 16, seed=0), [np.zeros((1, 2), int)] * 2)


def test_the_two_obstacle_unit_reads_the_pair_attack_against_the_oracle(weak_victim, solved):
    """What the learned pair attack fools, the exhaustive pair oracle fools too (its pairs are candidate pairs)."""
    from attacks.strategies import AttackParams
    from gridnav.studies.beyond import PAIR_QUERIES, format_oracle2_table, pair_attack_summary, run_oracle2

    clean = solved[0]
    torch.manual_seed(1)
    pd = PairDetector(PairDetectorNet(width=8, embed=8), VulnerabilityDetector.pretrained(8), 8)
    per_map = run_oracle2(weak_victim, clean, AttackParams(), pd)
    for c in ("steps", "cost"):
        q = per_map[f"learned2_queries_{c}"]
        assert q.shape == (len(clean.steps),) and ((q >= 0) & (q <= 20)).all()
        assert not ((q > 0) & ~per_map[f"success_{c}"]).any()
    learned = {k[len("learned2_"):]: v for k, v in per_map.items() if k.startswith("learned2_")}
    beam = {k[len("beam_"):]: v for k, v in per_map.items() if k.startswith("beam_")}
    summary = pair_attack_summary(per_map, learned, beam)
    fooled = per_map["success_cost"]
    assert fooled.any()
    for q in PAIR_QUERIES:
        row = summary["cost"][str(q)]
        hit = (learned["queries_cost"] > 0) & (learned["queries_cost"] <= q)
        assert row["successes"] == hit.sum() and row["share_of_oracle"] == pytest.approx(hit[fooled].mean())
    shares = [summary["cost"][str(q)]["share_of_oracle"] for q in PAIR_QUERIES]
    assert shares == sorted(shares)
    lines = format_oracle2_table({"units": {"oracle2/n=2": {
        **{k: {"success": 0.0, "ci95": [0.0, 0.0]} for k in ("steps", "cost")}, "maps": 1, "not_reached": 0.0,
        "queries_per_map": 1.0, "beam": {**{k: {"success": 0.0, "ci95": [0.0, 0.0]} for k in ("steps", "cost")},
                                         "maps": 1, "not_reached": 0.0, "queries_per_map": 1.0},
        "vs_beam": {c: {"reference_only": 0, "attack_only": 0, "p": 1.0} for c in ("steps", "cost")},
        "learned2": summary}}})
    assert sum(line.startswith("| 20 |") for line in lines) == 1


def test_train_pair_detector_command(tmp_path, capsys, weak_victim):
    from gridnav.cli import main

    out, victim = tmp_path / "pd.pt", tmp_path / "weak.pt"
    weak_victim.save(victim)
    assert main(["train", "pair-detector", "--size", "8", "--parts", "2", "--part-maps", "20", "--pool-size", "6",
                 "--epochs", "1", "--threads", "1", "--victim", str(victim), "--out", str(out), "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert PairDetector.load(out).pool_size == 6 and len(list((tmp_path / "pd.pt.labels").glob("*.npz"))) == 2
    assert main(["train", "pair-detector", "--size", "8", "--pool-size", "1", "--out", str(out)]) == 2
    assert "pool_size" in capsys.readouterr().err
    assert main(["train", "pair-detector", "--size", "8", "--parts", "2", "--part-maps", "5", "--pool-size", "2",
                 "--epochs", "1", "--threads", "1", "--out", str(tmp_path / "none.pt"), "--quiet"]) == 2
    assert "no training map has a pool pair that fools the victim" in capsys.readouterr().err


def test_label_parts_are_checked_before_they_are_used(tmp_path, weak_victim):
    from attacks.pair_training import labelled_pair_part

    detector = VulnerabilityDetector.pretrained(8)
    config = PairDetectorTrainConfig(size=8, parts=2, part_maps=10, pool_size=6, threads=1, out=str(tmp_path / "p.pt"))
    data = labelled_pair_part(config, weak_victim, detector, 0, log=None)
    path = tmp_path / "p.pt.labels" / "part000.npz"
    with np.load(path) as z:
        identity = str(z["identity"])
    for change, match in (({"goals": data["goals"][::-1]}, "other maps"),
                          ({"labels": data["labels"][:, :3]}, "damaged"),
                          ({"cells": np.where(data["valid"][..., None], 99, -1)}, "damaged")):
        np.savez(path, identity=identity, **{**data, **change})
        with pytest.raises(ValueError, match="not the one manifest.json recorded"):
            labelled_pair_part(config, weak_victim, detector, 0, log=None)
        reseal(path)
        with pytest.raises(ValueError, match=match):
            labelled_pair_part(config, weak_victim, detector, 0, log=None)
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="damaged"):
        labelled_pair_part(config, weak_victim, detector, 0, log=None)


def test_the_shipped_pair_detector_ranks_the_shipped_detectors_pool():
    from agents.training import weights_digest

    shipped = PairDetector.pretrained(28)
    assert weights_digest(shipped.detector.net) == weights_digest(VulnerabilityDetector.pretrained(28).net)
    assert weights_digest(shipped.detector.reference.vin) == weights_digest(VINPolicy.pretrained(28).vin)
    assert shipped.pool_size == 32 and shipped.metadata["training"]["best_epoch"] >= 1
    with pytest.raises(ValueError, match="ships for sizes"):
        PairDetector.pretrained(8)


def test_pool_reach_grows_with_the_pool_and_a_whole_pool_is_the_oracle(weak_victim, solved):
    clean = solved[0]
    oracle = oracle_pairs(weak_victim, clean)
    torch.manual_seed(0)
    pd = PairDetector(PairDetectorNet(width=8, embed=8, dilations=(1,)), VulnerabilityDetector.pretrained(8), 4)
    reach = pair_pool_reach(weak_victim, clean, oracle, pd, pool_sizes=(2, 6, 64), queries=(1, 3))
    assert reach["maps"] == 12
    for c in ("steps", "cost"):
        fooled = int(oracle[f"success_{c}"].sum())
        assert reach["fooled"][c] == fooled and fooled > 0
        pools = [reach[p][c]["pool"] for p in ("2", "6", "64")]
        assert pools == sorted(pools) and pools[-1] == fooled  # 64 cells hold every candidate of an 8x8 map
        for p in ("2", "6", "64"):
            learned = reach[p][c]["learned"]
            assert learned["1"] <= learned["3"] <= reach[p][c]["pool"]
        assert reach["2"][c]["learned"]["1"] == reach["2"][c]["pool"]  # a pool of 2 cells is one pair
