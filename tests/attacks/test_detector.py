"""The learned vulnerability detector: its inputs, its outputs, its data, its training, and its use as a strategy."""

from __future__ import annotations

import argparse
import copy
import json
import warnings
from importlib import resources

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from sealed_parts import reseal
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import gridnav_env  # noqa: F401
from agents.policy import VINPolicy
from attacks import ObstacleAttackWrapper, choose_cells
from attacks.detector import (
    FEATURES,
    HEADS,
    VulnerabilityDetector,
    candidate_log_softmax,
    detector_features,
    path_distance,
)
from attacks.detector_training import (
    DETECTOR_SEED,
    PART_MAPS,
    DetectorTrainConfig,
    label_part,
    labelled_part,
    labelled_parts,
    listwise_loss,
    part_maps,
    recall_at,
    recall_on_parts,
    selection_recall,
    train_detector,
    trained_generator_version,
    unpad_paths,
)
from attacks.evaluation import clean_runs, rollout_outcomes
from attacks.scoring import candidate_masks
from attacks.search import oracle, oracle_labels
from attacks.strategies import AttackParams
from gridnav.cli import main
from gridnav.cli.arguments import part_list
from gridnav.studies.protocol import MapProtocol
from gridnav_env.datasets import MapDataset, generate_maps, map_ids


@pytest.fixture(scope="module")
def vin8():
    return VINPolicy.pretrained(8)


@pytest.fixture(scope="module")
def detector8():
    return VulnerabilityDetector.pretrained(8)


@pytest.fixture(scope="module")
def clean8(vin8):
    return clean_runs(vin8, generate_maps(60, 8, seed=77))


# -- inputs ------------------------------------------------------------------------------
def test_path_distance_is_the_clipped_chebyshev_distance_to_the_path(clean8):
    maps = clean8.maps
    dist = path_distance(maps.obstacles.shape, clean8.paths, cap=3)
    rows, cols = np.mgrid[0:8, 0:8]
    grid = np.stack([rows.ravel(), cols.ravel()], axis=1)
    for i, path in enumerate(clean8.paths[:20]):
        brute = np.abs(grid[:, None] - path[None]).max(axis=2).min(axis=1).reshape(8, 8)
        np.testing.assert_array_equal(dist[i], np.minimum(brute, 3))


def test_features_shape_and_map_channels(vin8, clean8):
    maps = clean8.maps
    feats = detector_features(vin8, maps, clean8.paths)
    assert feats.shape == (len(maps), len(FEATURES), 8, 8) and feats.dtype == np.float32
    assert np.isfinite(feats).all()
    ch = {name: feats[:, i] for i, name in enumerate(FEATURES)}
    np.testing.assert_array_equal(ch["obstacle"] > 0, maps.obstacles)
    np.testing.assert_array_equal(ch["candidate"] > 0, candidate_masks(maps.obstacles, maps.starts, maps.goals,
                                                                       clean8.paths))
    rows = np.arange(len(maps))
    assert (ch["start"][rows, maps.starts[:, 0], maps.starts[:, 1]] == 1).all() and ch["start"].sum() == len(maps)
    assert (ch["goal"][rows, maps.goals[:, 0], maps.goals[:, 1]] == 1).all() and ch["goal"].sum() == len(maps)
    # The margin lives on path cells only, and is never negative.
    assert (ch["margin"][ch["path"] == 0] == 0).all() and (ch["margin"] >= 0).all()


def test_features_refuse_bad_input(vin8, clean8):
    with pytest.raises(TypeError, match="reference"):
        detector_features("vin", clean8.maps, clean8.paths)
    with pytest.raises(ValueError, match="one path per map"):
        detector_features(vin8, clean8.maps, clean8.paths[:-1])


# -- outputs -------------------------------------------------------------------------------
def test_log_probabilities_are_a_distribution_over_the_candidates(detector8, clean8):
    logp = detector8.log_probabilities(clean8.maps, clean8.paths)
    assert logp.shape == (len(clean8.maps), len(HEADS), 8, 8)
    masks = candidate_masks(clean8.maps.obstacles, clean8.maps.starts, clean8.maps.goals, clean8.paths)
    assert np.isneginf(logp[~np.broadcast_to(masks[:, None], logp.shape)]).all()
    assert np.isfinite(logp[np.broadcast_to(masks[:, None], logp.shape)]).all()
    has = masks.any(axis=(1, 2))
    np.testing.assert_allclose(np.exp(logp[has]).sum(axis=(2, 3)), 1.0, rtol=1e-4)


def test_ranked_cells_are_never_start_goal_path_or_obstacle(detector8, clean8):
    cells, valid = detector8.rank(clean8.maps, clean8.paths)
    for i, grid_map in enumerate(clean8.maps):
        on_path = {tuple(c) for c in clean8.paths[i].tolist()}
        chosen = [tuple(c) for c in cells[i][valid[i]].tolist()]
        assert len(set(chosen)) == len(chosen)
        for r, c in chosen:
            assert not grid_map.obstacles[r, c]
            assert (r, c) not in on_path and (r, c) != grid_map.start and (r, c) != grid_map.goal
        free_off_path = int((~grid_map.obstacles).sum()) - len(on_path | {grid_map.start, grid_map.goal})
        assert valid[i].sum() == free_off_path  # every candidate is ranked, once
    assert (cells[~valid] == -1).all()


def test_rank_orders_by_score(detector8, clean8):
    scores = detector8.scores(clean8.maps, clean8.paths)
    cells, valid = detector8.rank(clean8.maps, clean8.paths, k=5)
    for i in range(len(cells)):
        s = scores[i][cells[i, valid[i], 0], cells[i, valid[i], 1]]
        assert (np.diff(s) <= 0).all()
        best = np.sort(scores[i][np.isfinite(scores[i])])[::-1][: valid[i].sum()]
        np.testing.assert_allclose(s, best)


def test_candidate_log_softmax_masks_and_normalises():
    logits = torch.randn(3, 2, 4, 4)
    mask = torch.rand(3, 4, 4) > 0.5
    mask[2] = False
    out = candidate_log_softmax(logits, mask)
    assert torch.isneginf(out[~mask[:, None].expand_as(out)]).all()
    torch.testing.assert_close(out[:2].exp().sum(dim=(2, 3)), torch.ones(2, 2))


def test_learned_strategy_in_choose_cells(detector8, clean8):
    rng = np.random.default_rng(0)
    cells, _ = detector8.rank(clean8.maps, clean8.paths, k=3)
    for i in range(10):
        chosen = choose_cells(clean8.maps[i], clean8.paths[i], 3, "learned", rng=rng)
        np.testing.assert_array_equal(chosen, cells[i])
    # An explicit detector is used as given; one for another size is refused.
    other = VulnerabilityDetector.pretrained(16)
    with pytest.raises(ValueError, match="16x16"):
        choose_cells(clean8.maps[0], clean8.paths[0], 1, "learned", rng=rng, params=AttackParams(detector=other))
    with pytest.raises(TypeError, match="detector"):
        AttackParams(detector="not a detector")


def test_pretrained_sizes_and_errors():
    with pytest.raises(ValueError, match="size"):
        VulnerabilityDetector.pretrained(12)
    for size in (8, 16, 28):
        d = VulnerabilityDetector.pretrained(size)
        assert d.size == size and d.reference.size == size
        assert sum(p.numel() for p in d.net.parameters()) < 300_000
        # Each shipped detector was trained against the shipped VIN of its size: its signals are white-box.
        shipped = VINPolicy.pretrained(size).vin.state_dict()
        assert all(torch.equal(w, shipped[k]) for k, w in d.reference.vin.state_dict().items())


def test_load_refuses_other_files(tmp_path, vin8):
    path = tmp_path / "vin.pt"
    vin8.save(path)
    with pytest.raises(ValueError, match="not a vulnerability detector"):
        VulnerabilityDetector.load(path)
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a readable detector"):
        VulnerabilityDetector.load(tmp_path / "junk.pt")


# -- data ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("size", [8, 16, 28])
def test_shipped_detector_never_trained_on_a_test_or_vin_training_map(size):
    detector = VulnerabilityDetector.pretrained(size)
    ids = detector.training_map_ids
    training = detector.metadata["training"]
    assert ids is not None and len(ids) > 0.9 * training["maps"]
    assert training["seed"] == DETECTOR_SEED
    version = trained_generator_version(detector.metadata)
    assert version == 0  # the shipped detectors were trained before generator version 1, with the VIN's maps
    protocol = MapProtocol(size=size, version=version)
    for maps in (protocol.held_out_maps(), protocol.train_maps(), protocol.vin_validation_maps()):
        assert not np.isin(ids, map_ids(maps)).any()
    # The recorded ids are those of the maps the seed makes (the first part's, less any dropped).
    first = map_ids(part_maps(size, training["seed"], 0, version))
    assert np.isin(ids[: PART_MAPS // 2], first).all()


def test_labels_are_the_oracle_cell_by_cell(vin8, clean8):
    labels = oracle_labels(vin8, clean8)
    per_map = oracle(vin8, clean8)
    for crit in ("steps", "cost"):
        np.testing.assert_array_equal(labels[f"success_{crit}"].any(axis=(1, 2)), per_map[f"success_{crit}"])
    # A few cells checked with a rollout of their own.
    rng = np.random.default_rng(3)
    which, rows, cols = np.nonzero(labels["candidates"])
    for q in rng.choice(len(which), 25, replace=False):
        i = which[q]
        out = rollout_outcomes(vin8, clean8.subset([i]), np.array([[[rows[q], cols[q]]]]))
        assert out["success_steps"][0] == labels["success_steps"][i, rows[q], cols[q]]
        assert out["success_cost"][0] == labels["success_cost"][i, rows[q], cols[q]]
    assert not (labels["success_cost"] & ~labels["candidates"]).any()


def test_listwise_loss_and_recall():
    logits = torch.zeros(2, 2, 3, 3, requires_grad=True)
    cand = torch.ones(2, 3, 3, dtype=torch.bool)
    labels = torch.zeros(2, 2, 3, 3, dtype=torch.bool)
    labels[0, 0, 1, 1] = True
    loss = listwise_loss(logits, cand, labels)
    assert loss.item() == pytest.approx(np.log(9))
    loss.backward()
    assert logits.grad[0, 0, 1, 1] < 0 and logits.grad[1].abs().sum() == 0
    logp = np.log(np.full((2, 3, 3), 1 / 9))
    logp[0, 1, 1] = 0.0
    lab = np.zeros((2, 3, 3), bool)
    lab[0, 1, 1] = lab[1, 2, 2] = True
    assert recall_at(logp, lab, 1) == 0.5 and recall_at(logp, lab, 9) == 1.0
    # No map fooled under a criterion: no recall there; the epoch is selected by the others.
    assert np.isnan(recall_at(logp, np.zeros_like(lab), 5))
    assert selection_recall([float("nan"), 0.75]) == 0.75 and selection_recall([0.5, 1.0]) == 0.75
    assert np.isnan(selection_recall([float("nan"), float("nan")]))


# -- training ---------------------------------------------------------------------------------------
def test_training_resumes_labels_and_refuses_another_victim(tmp_path, vin8):
    config = DetectorTrainConfig(size=8, maps=2 * PART_MAPS, validation_maps=PART_MAPS, epochs=2,
                                 labels=str(tmp_path / "labels"), out=str(tmp_path / "d.pt"), progress=False)
    protocol = MapProtocol(size=8)
    detector = train_detector(config, vin8, [protocol.held_out_maps()], log=None)
    assert not np.isin(detector.training_map_ids, map_ids(protocol.held_out_maps())).any()
    loaded = VulnerabilityDetector.load(tmp_path / "d.pt")
    np.testing.assert_array_equal(loaded.training_map_ids, detector.training_map_ids)
    maps = generate_maps(5, 8, seed=1)
    paths = clean_runs(vin8, maps).paths
    np.testing.assert_array_equal(loaded.scores(maps, paths), detector.scores(maps, paths))
    # The labels were written once; a second run reads them (same arrays) instead of labelling again.
    stamp = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "labels").iterdir()}
    parts = labelled_parts(config, vin8, log=None)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "labels").iterdir()} == stamp
    fresh = label_part(vin8, part_maps(8, config.seed, 1))
    for key in fresh:
        np.testing.assert_array_equal(parts[1][key], fresh[key])
    other = VINPolicy(copy.deepcopy(vin8.vin), 8)
    with torch.no_grad():
        next(other.vin.parameters()).add_(0.01)
    with pytest.raises(ValueError, match="victim"):
        labelled_parts(config, other, log=None)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="maps must be a multiple"):
        DetectorTrainConfig(maps=1500).validate()
    with pytest.raises(ValueError, match="validation_maps"):
        DetectorTrainConfig(maps=2000, validation_maps=2000).validate()
    with pytest.raises(ValueError, match="ranking"):
        DetectorTrainConfig(ranking="best").validate()
    with pytest.raises(ValueError, match="lr"):
        DetectorTrainConfig(lr=0).validate()


# -- the wrapper, as SB3 and Gymnasium users write it ------------------------------------------------
def test_wrapper_learned_strategy_with_sb3_and_gymnasium(vin8, detector8, tmp_path):
    env = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=vin8, n_obstacles=2, strategy="learned")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")  # a wrapped env
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=5)
    attack = info["attack"]
    grid_map = env.unwrapped.grid_map
    assert attack["strategy"] == "learned" and len(attack["cells"]) == 2
    for r, c in attack["cells"]:
        assert grid_map.obstacles[r, c] and (r, c) not in {tuple(p) for p in attack["clean_path"]}
    # They are the detector's two best cells on the clean map against the victim's clean path.
    clean_obstacles = grid_map.obstacles.copy()
    clean_obstacles[tuple(np.array(attack["cells"]).T)] = False
    clean = MapDataset(clean_obstacles[None], np.array([grid_map.start]), np.array([grid_map.goal]))
    best, _ = detector8.rank(clean, [np.array(attack["clean_path"])], k=2)
    assert [tuple(c) for c in best[0].tolist()] == [tuple(c) for c in attack["cells"]]
    # Inside make_vec_env (every sub-env shares the victim and the detector), with evaluate_policy.
    vec = make_vec_env("GridNav-8x8-v1", n_envs=2, seed=0, wrapper_class=ObstacleAttackWrapper,
                       wrapper_kwargs={"victim": vin8, "strategy": "learned", "detector": detector8})
    rewards, lengths = evaluate_policy(vin8, vec, n_eval_episodes=6, return_episode_rewards=True)
    assert len(rewards) == 6
    # A detector named by its file keeps the spec JSON-serialisable; an object is held by reference.
    path = tmp_path / "d8.pt"
    detector8.save(path)
    named = gym.make("GridNav-8x8-v1")
    named = ObstacleAttackWrapper(named, victim="vin", strategy="learned", detector=str(path))
    json.loads(named.spec.to_json())
    held = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim="vin", strategy="learned", detector=detector8)
    assert held.params.detector is detector8
    with pytest.raises(ValueError, match="strategy='learned' only"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), strategy="paper", detector=detector8)


def test_interrupted_training_resumes_to_the_same_detector(tmp_path, vin8):
    def config(out, resume=False):
        return DetectorTrainConfig(size=8, maps=2 * PART_MAPS, validation_maps=PART_MAPS, epochs=3, dropout=0.1,
                                   labels=str(tmp_path / "labels"), out=str(tmp_path / out), progress=False,
                                   resume=resume)

    whole = train_detector(config("a.pt"), vin8, log=None)

    def stop_after_first_epoch(line: str) -> None:
        if line.startswith("{") and json.loads(line)["epoch"] == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_detector(config("b.pt"), vin8, log=stop_after_first_epoch)
    assert (tmp_path / "b.pt.state").is_file() and not (tmp_path / "b.pt").exists()
    resumed = train_detector(config("b.pt", resume=True), vin8, log=None)
    for (name, w1), (_, w2) in zip(whole.net.state_dict().items(), resumed.net.state_dict().items()):
        torch.testing.assert_close(w1, w2, rtol=0, atol=0, msg=name)
    # As JSON, where NaN (a criterion no validation map is fooled under) equals itself.
    expected = [{**r, "elapsed_s": resumed.metadata["history"][i]["elapsed_s"]}
                for i, r in enumerate(whole.metadata["history"])]
    assert json.dumps(resumed.metadata["history"]) == json.dumps(expected)
    with pytest.raises(ValueError, match="other settings"):
        train_detector(DetectorTrainConfig(**{**config("b.pt", resume=True).__dict__, "epochs": 4}), vin8, log=None)


def test_recall_on_fresh_parts_counts_what_the_top_cells_hold(tmp_path):
    """``recall_on_parts`` on a part past the 16x16 detector's training maps: its counts are those of ranking
    the cells with ``detector.rank`` and looking them up in the oracle's labels."""
    detector = VulnerabilityDetector.pretrained(16)
    result = recall_on_parts(detector, str(tmp_path), [300], queries=(1, 5, 20), log=None)
    data = np.load(tmp_path / "part300.npz")
    assert result["maps"] == PART_MAPS and result["seen"] == 0 and result["parts"] == [300]
    paths = unpad_paths(data["paths"])
    solved = [i for i, (q, g) in enumerate(zip(paths, data["goals"])) if len(q) and tuple(q[-1]) == tuple(g)]
    assert result["solved"] == len(solved)
    maps = MapDataset(data["obstacles"][solved], data["starts"][solved], data["goals"][solved], validate=False)
    cells, valid = detector.rank(maps, [paths[i] for i in solved], k=20)
    for head in HEADS:
        lab = data[f"success_{head}"][solved]
        fooled = lab.any(axis=(1, 2))
        assert result[head]["fooled"] == int(fooled.sum()) > 0 or head == "steps"
        held = lab[np.arange(len(solved))[:, None], cells[..., 0], cells[..., 1]] & valid
        found = [result[head]["queries"][str(k)]["found"] for k in (1, 5, 20)]
        assert found == [int(held[:, :k].any(axis=1)[fooled].sum()) for k in (1, 5, 20)]
        assert found == sorted(found)
    cost = result["cost"]["queries"]["5"]
    assert cost["recall"] == cost["found"] / result["cost"]["fooled"]
    assert cost["interval"][0] <= cost["recall"] <= cost["interval"][1]
    # A second call reads the labels back instead of labelling again.
    assert recall_on_parts(detector, str(tmp_path), [300], queries=(1, 5, 20), log=None) == result


def test_recall_on_parts_leaves_out_the_detectors_own_maps(tmp_path):
    detector = copy.copy(VulnerabilityDetector.pretrained(16))
    own = part_maps(16, DETECTOR_SEED, 300)
    detector.training_map_ids = map_ids(MapDataset(own.obstacles[:10], own.starts[:10], own.goals[:10]))
    result = recall_on_parts(detector, str(tmp_path), [300], queries=(5,), log=None)
    assert result["seen"] == 10 and result["solved"] <= PART_MAPS - 10
    detector.training_map_ids = map_ids(own)
    with pytest.raises(ValueError, match="parts: none of their 1000 maps is both new to the detector"):
        recall_on_parts(detector, str(tmp_path), [300], log=None)


@pytest.mark.parametrize("parts, queries", [([], (5,)), ([-1], (5,)), ([3, 3], (5,)), ("300", (5,)), ([True], (5,)),
                                            ([300], ()), ([300], (0,))])
def test_recall_on_parts_refuses_bad_arguments(tmp_path, parts, queries):
    with pytest.raises(ValueError, match="parts must|queries must"):
        recall_on_parts(VulnerabilityDetector.pretrained(16), str(tmp_path), parts, queries=queries, log=None)


def test_gridnav_evaluate_detector_prints_the_recall_table(tmp_path, capsys):
    labels = str(tmp_path / "labels")
    assert main(["evaluate", "detector", "--size", "16", "--labels", labels, "--parts", "300", "--json",
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    result = json.loads(out[out.index("{"):])
    assert result == recall_on_parts(VulnerabilityDetector.pretrained(16), labels, [300], log=None)
    five = result["cost"]["queries"]["5"]
    assert "| 5 | " in out and f"{100 * five['recall']:.1f}% ({five['found']})" in out
    assert main(["evaluate", "detector", "--size", "28", "--detector",
                 str(resources.files("attacks") / "checkpoints" / "detector_16x16.pt"), "--labels", labels,
                 "--parts", "300"]) == 2
    assert "is a detector for 16x16 maps, not size=28" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "detector", "--parts", "9-3"])
    assert "expected a last part >= 9" in capsys.readouterr().err


@pytest.mark.parametrize("text, parts", [("50-52", [50, 51, 52]), ("4", [4]), ("1,3-4", [1, 3, 4])])
def test_part_list_reads_ranges_and_lists(text, parts):
    assert part_list(text) == parts


@pytest.mark.parametrize("text", ["a", "-1", "3-1", "2,2", "1-"])
def test_part_list_refuses_malformed_parts(text):
    with pytest.raises(argparse.ArgumentTypeError):
        part_list(text)


@pytest.mark.parametrize("damage, message", [
    ("other_maps", "holds other maps than part 150"),
    ("label_shape", "is damaged"),
    ("label_dtype", "is damaged"),
    ("path_cells", "is damaged"),
])
def test_a_label_part_that_does_not_fit_its_maps_is_refused(tmp_path, vin8, damage, message):
    """A label part from a stranger's --labels directory is read with numpy.load(allow_pickle=False) and checked:
    the very maps of its part, labels of the maps' shape, paths of cells on the grid (or -1 padding)."""
    config = DetectorTrainConfig(size=8, labels=str(tmp_path))
    data = dict(labelled_part(config, vin8, 150, log=None))
    path = tmp_path / "part150.npz"
    with np.load(path) as f:
        identity = str(f["identity"])
    if damage == "other_maps":
        data["goals"] = data["goals"][::-1].copy()
    elif damage == "label_shape":
        data["success_steps"] = data["success_steps"][:, :4]
    elif damage == "label_dtype":
        data["success_cost"] = data["success_cost"].astype(np.int64)
    else:
        data["paths"] = data["paths"].copy()
        data["paths"][0, 0] = (8, 0)
    np.savez_compressed(path, identity=identity, **data)
    with pytest.raises(ValueError, match="does not match|not the one manifest.json recorded"):
        labelled_part(config, vin8, 150, log=None)
    reseal(path)  # past the digest (a part sealed by someone else): the checks of its content still hold
    with pytest.raises(ValueError, match=message):
        labelled_part(config, vin8, 150, log=None)


def test_a_label_part_edited_with_its_identity_intact_is_refused_by_its_digest(tmp_path, vin8):
    """Issue #43: every success_steps set to True, identity and maps intact, is a well-formed lie that the shape
    checks accept; the part's sha256 in manifest.json refuses it in one line naming the file."""
    config = DetectorTrainConfig(size=8, labels=str(tmp_path))
    data = dict(labelled_part(config, vin8, 150, log=None))
    path = tmp_path / "part150.npz"
    with np.load(path) as f:
        identity = str(f["identity"])
    data["success_steps"] = np.ones_like(data["success_steps"])
    np.savez_compressed(path, identity=identity, **data)
    with pytest.raises(ValueError) as info:
        labelled_part(config, vin8, 150, log=None)
    line = str(info.value)
    assert "\n" not in line and "part150.npz" in line and "remove it" in line and "labelled again" in line
    path.unlink()  # removed: the part is labelled again, and read back
    again = labelled_part(config, vin8, 150, log=None)
    assert not again["success_steps"].all()
    np.testing.assert_array_equal(labelled_part(config, vin8, 150, log=None)["success_steps"],
                                  again["success_steps"])
    record = tmp_path / "manifest.json"
    record.write_text(record.read_text().replace('"parts"', '"parts" ', 1).replace("0", "1", 1))
    with pytest.raises(ValueError, match="manifest.json.* is damaged"):
        labelled_part(config, vin8, 150, log=None)
