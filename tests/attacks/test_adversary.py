"""The learned adversary: placements inside the attack's rules, its file, and a training that resumes bit for bit."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import VINPolicy
from attacks.adversary import Adversary, AdversaryNet
from attacks.adversary_training import sidecar_paths, train_adversary
from attacks.evaluation import clean_runs, rollout_outcomes
from attacks.scoring import candidate_masks
from attacks.settings import AdversaryConfig
from gridnav_env.datasets import MapDataset, generate_maps

ROOT = Path(__file__).resolve().parents[2]
TINY = AdversaryConfig(size=8, width=8, n_envs=4, n_steps=16, batch_size=32, n_epochs=2, eval_every=1, eval_maps=40,
                       imitation_maps=80, imitation_epochs=2,
                       total_timesteps=4 * 64)


@pytest.fixture(scope="module")
def clean8():
    vin = VINPolicy.pretrained(8)
    clean = clean_runs(vin, generate_maps(60, 8, seed=11))
    return vin, clean.subset(np.flatnonzero(clean.reached))


def test_placements_are_distinct_candidates_and_greedy_is_deterministic(clean8):
    _, clean = clean8
    torch.manual_seed(0)
    adversary = Adversary(AdversaryNet(8), size=8, n_obstacles=3)
    cells = adversary.place(clean, tries=4, rng=np.random.default_rng(1))
    assert cells.shape == (len(clean.steps), 4, 3, 2)
    masks = candidate_masks(clean.maps.obstacles, clean.maps.starts, clean.maps.goals, clean.paths)
    for i in range(len(cells)):
        for t in range(4):
            placed = {tuple(c) for c in cells[i, t].tolist()}
            assert len(placed) == 3 and all(masks[i][c] for c in placed)
    np.testing.assert_array_equal(adversary.place(clean, tries=1)[:, 0], cells[:, 0])


def test_attack_reports_the_library_outcome_and_its_queries(clean8):
    vin, clean = clean8
    torch.manual_seed(0)
    adversary = Adversary(AdversaryNet(8), size=8, n_obstacles=2)
    res = adversary.attack(vin, clean, tries=3, rng=np.random.default_rng(0))
    again = rollout_outcomes(vin, clean, res["cells"])
    np.testing.assert_array_equal(again["success_steps"], res["success_steps"])
    assert ((res["queries"] >= 1) & (res["queries"] <= 3)).all()
    assert (res["queries"][~res["success_steps"]] == 3).all()
    one = adversary.attack(vin, clean, tries=1)
    assert (one["queries"] == 1).all() and res["success_steps"].sum() >= one["success_steps"].sum()


def test_file_round_trip_and_refusals(tmp_path, clean8):
    _, clean = clean8
    adversary = Adversary(AdversaryNet(8), size=8, n_obstacles=2, metadata={"victim": "vin"})
    path = tmp_path / "adv.pt"
    adversary.save(path)
    back = Adversary.load(path)
    assert (back.size, back.n_obstacles, back.metadata["victim"]) == (8, 2, "vin")
    np.testing.assert_array_equal(back.place(clean), adversary.place(clean))
    torch.save({"kind": "vin"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a gridnav adversary file"):
        Adversary.load(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.pt"):
        Adversary.load(tmp_path / "junk.pt")


def test_config_checks_name_the_option():
    for change, match in ((dict(n_obstacles=4), "n_obstacles"), (dict(width=10**6), "width"),
                          (dict(learning_rate=1e308), "learning_rate"), (dict(criterion="time"), "criterion"),
                          (dict(out="a.zip"), "out must end in .pt"), (dict(n_envs=0), "n_envs"),
                          (dict(shaping=float("nan")), "shaping"), (dict(imitation_maps=-1), "imitation_maps")):
        with pytest.raises(ValueError, match=match):
            replace(TINY, **change).validate()


def test_a_resumed_training_gives_the_same_weights(tmp_path):
    full = train_adversary(replace(TINY, out=str(tmp_path / "full.pt")), log=None)
    half = replace(TINY, total_timesteps=2 * 64, out=str(tmp_path / "half.pt"))
    train_adversary(half, log=None)
    assert sidecar_paths(half.out)["state"].exists()
    rest = train_adversary(replace(half, total_timesteps=TINY.total_timesteps, resume=True), log=None)
    for a, b in zip(full.net.state_dict().values(), rest.net.state_dict().values()):
        assert torch.equal(a, b)
    assert full.metadata["history"][-1]["held_out_steps"] == rest.metadata["history"][-1]["held_out_steps"]
    with pytest.raises(ValueError, match="other settings"):
        train_adversary(replace(half, width=4, resume=True), log=None)


@pytest.mark.slow
def test_sigkill_and_resume_is_bit_identical(tmp_path):
    script = ("import sys; from dataclasses import replace; from attacks.adversary_training import train_adversary; "
              "from tests.attacks.test_adversary import TINY; "
              "train_adversary(replace(TINY, total_timesteps=12 * 64, out=sys.argv[1], resume=True), log=None)")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "whole.pt")], check=True, env=env, cwd=ROOT)
    killed = tmp_path / "killed.pt"
    state = sidecar_paths(killed)["state"]
    proc = subprocess.Popen([sys.executable, "-c", script, str(killed)], env=env, cwd=ROOT)
    deadline = time.monotonic() + 300
    while not state.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not killed.exists(), "the run finished before it was killed: make it longer"
    subprocess.run([sys.executable, "-c", script, str(killed)], check=True, env=env, cwd=ROOT)
    a, b = Adversary.load(tmp_path / "whole.pt"), Adversary.load(killed)
    for x, y in zip(a.net.state_dict().values(), b.net.state_dict().values()):
        assert torch.equal(x, y)


def test_the_wrapper_and_the_vector_attack_place_what_the_adversary_places():
    import gymnasium as gym

    from attacks import ObstacleAttackWrapper, VectorObstacleAttack
    from gridnav_env.env import GridNavEnv

    torch.manual_seed(3)
    adversary = Adversary(AdversaryNet(8), size=8, n_obstacles=2)
    vin = VINPolicy.pretrained(8)
    env = ObstacleAttackWrapper(GridNavEnv(size=8), victim=vin, n_obstacles=2, strategy="adversary",
                                adversary=adversary)
    vec = VectorObstacleAttack(gym.make_vec("GridNav-8x8-v1", num_envs=3), victim=vin, n_obstacles=2,
                               strategy="adversary", adversary=adversary)
    _, infos = vec.reset(seed=4)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        grid_map = env.unwrapped.grid_map.with_obstacles([])  # the clean map: the attack's cells removed below
        clean = env.unwrapped.grid_map
        record = info["attack"]
        base = clean.obstacles.copy()
        for r, c in record["cells"]:
            base[r, c] = False
        maps = MapDataset(base[None], np.array([clean.start]), np.array([clean.goal]))
        expected = adversary.place_arrays(maps, [np.array(record["clean_path"])], 2)[0, 0]
        assert [list(map(int, cell)) for cell in expected] == record["cells"], grid_map
    with pytest.raises(ValueError, match="at most 3 obstacles"):
        ObstacleAttackWrapper(GridNavEnv(size=8), victim=vin, n_obstacles=4, strategy="adversary",
                              adversary=adversary)
    with pytest.raises(ValueError, match="strategy='adversary' only"):
        ObstacleAttackWrapper(GridNavEnv(size=8), victim=vin, strategy="paper", adversary=adversary)
    assert infos["attack"]["cells"].shape[0] == 3 if hasattr(infos["attack"]["cells"], "shape") else True


def test_the_adversary_examples_run(tmp_path, capsys):
    """``examples/adversary_transfer.py`` and ``examples/adversary_placements.py`` on 8x8 maps with a small network."""
    import importlib.util
    import json

    def example(name):
        spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    torch.manual_seed(0)
    path = tmp_path / "adversary_8x8.pt"
    Adversary(AdversaryNet(4), size=8, n_obstacles=3).save(path)
    out = tmp_path / "transfer.json"
    assert example("adversary_transfer").main(["--size", "8", "--adversary", str(path), "--victims", "vin", "--n", "1",
                                               "--maps", "6", "--out", str(out)]) == 0
    row = json.loads(out.read_text())["victims"]["vin"]
    assert row["maps"] == 6 and {"beam", "greedy", "matched", "oracle", "detector-x5"} <= set(row)
    assert row["greedy"]["share_of_oracle"]["steps"] <= 1.0
    png = tmp_path / "placements.png"
    assert example("adversary_placements").main(["--size", "8", "--adversary", str(path), "--search", "30",
                                                 "--out", str(png)]) == 0
    assert png.read_bytes().startswith(b"\x89PNG")
