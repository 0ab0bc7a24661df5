"""SB3 baselines: the features extractor, training and files, the attack wrapper with SB3, ``gridnav robustness``."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import gridnav_env  # noqa: F401  (registers the ids)
from agents import VINPolicy, baselines
from agents.baselines import (
    DQNConfig,
    PPOConfig,
    evaluate_baseline,
    load_baseline,
    load_baseline_file,
    torch_threads,
    train_dqn,
    train_env_seed,
    train_ppo,
)
from agents.features import GridNavCNN, egocentric_window
from attacks import ObstacleAttackWrapper, victim_path
from attacks.evaluation import clean_runs
from attacks.strategies import AttackParams
from gridnav.cli import main
from gridnav.studies.protocol import MapProtocol
from gridnav.studies.robustness import attack_row, choose_on_paths
from gridnav.studies.training import train_baseline
from gridnav_env.datasets import generate_maps
from gridnav_env.env import GridNavEnv
from gridnav_env.planners import PredictPlanner


def held_out_maps(size: int, n: int):
    return MapProtocol(size=size).held_out_maps(n)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A tiny PPO and DQN for 8x8, trained for a few hundred steps and saved."""
    root = tmp_path_factory.mktemp("baselines")
    with torch_threads(1):
        ppo = train_ppo(PPOConfig(size=8, total_timesteps=256, n_envs=2, n_steps=64, batch_size=64, n_epochs=1,
                                  eval_freq=128, out=str(root / "ppo_8x8.zip")), held_out_maps(8, 4), log=None)
        dqn = train_dqn(DQNConfig(size=8, total_timesteps=256, n_envs=2, learning_starts=64, buffer_size=1_000,
                                  eval_freq=128, save_freq=128, out=str(root / "dqn_8x8.zip")),
                        held_out_maps(8, 4), log=None)
    return {"ppo": ppo, "dqn": dqn, "root": root}


# -- features ------------------------------------------------------------------
@pytest.mark.parametrize("size", [8, 16, 28])
def test_extractor_output_shape_and_parameter_count(size):
    space = spaces.Box(0, 1, (3, size, size), np.uint8)
    extractor = GridNavCNN(space)
    env = GridNavEnv(size=size)
    obs = np.stack([env.reset(seed=s)[0] for s in range(3)])
    out = extractor(torch.as_tensor(obs))  # uint8 in {0, 1}, as SB3 passes it (as float) unscaled
    assert out.shape == (3, extractor.features_dim) == (3, 128)
    assert torch.isfinite(out).all()
    assert sum(p.numel() for p in extractor.parameters()) < 300_000


def test_egocentric_window_centres_the_agent():
    env = GridNavEnv(size=8)
    obs, _ = env.reset(seed=3)
    window, agent = egocentric_window(torch.as_tensor(obs[None]).float())
    r, c = env.agent
    assert tuple(agent[0].tolist()) == (r, c)
    assert window.shape == (1, 2, 15, 15)
    for dr in range(-7, 8):
        for dc in range(-7, 8):
            inside = 0 <= r + dr < 8 and 0 <= c + dc < 8
            assert window[0, 0, 7 + dr, 7 + dc] == (obs[0, r + dr, c + dc] if inside else 1)
            assert window[0, 1, 7 + dr, 7 + dc] == (obs[1, r + dr, c + dc] if inside else 0)


def test_extractor_rejects_bad_spaces():
    with pytest.raises(ValueError, match="shape"):
        GridNavCNN(spaces.Box(0, 1, (2, 8, 8), np.uint8))
    with pytest.raises(ValueError, match="features_dim"):
        GridNavCNN(spaces.Box(0, 1, (3, 8, 8), np.uint8), features_dim=0)


# -- training and files --------------------------------------------------------
@pytest.mark.parametrize("kind", ["ppo", "dqn"])
def test_tiny_training_saves_and_loads(models, kind):
    model, root = models[kind], models["root"]
    path = root / f"{kind}_8x8.zip"
    for name in (f"{kind}_8x8.json", f"{kind}_8x8.curve.csv", f"{kind}_8x8_best.zip"):
        assert (root / name).is_file()
    meta = json.loads((root / f"{kind}_8x8.json").read_text())
    assert meta["kind"] == kind and meta["size"] == 8 and meta["timesteps"] >= 256
    assert meta["eval_maps"]["count"] == 4 and meta["eval_maps"]["slice"] == [10000, 10004]
    with open(root / f"{kind}_8x8.curve.csv") as fh:
        curve = list(csv.DictReader(fh))
    assert [int(r["timesteps"]) for r in curve][0] == 0 and len(curve) >= 3
    assert all(0.0 <= float(r["success"]) <= 1.0 for r in curve)

    loaded = load_baseline_file(kind, path, size=8)
    assert loaded.gridnav_metadata["kind"] == kind
    env = GridNavEnv(size=8)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    result = evaluate_baseline(loaded, held_out_maps(8, 4))
    assert result["maps"] == 4 and 0.0 <= result["success"] <= 1.0


def test_checkpoints_every_save_freq_steps_load_like_the_model(models):
    root = models["root"]
    meta = json.loads((root / "dqn_8x8.json").read_text())
    assert meta["checkpoints"] == ["dqn_8x8_128_steps.zip", "dqn_8x8_256_steps.zip"]
    first = load_baseline_file("dqn", root / "dqn_8x8_128_steps.zip", size=8)
    last = load_baseline_file("dqn", root / "dqn_8x8_256_steps.zip", size=8)
    assert (first.num_timesteps, last.num_timesteps) == (128, 256)
    obs = np.stack([GridNavEnv(size=8).reset(seed=s)[0] for s in range(5)])
    assert last.predict(obs, deterministic=True)[0].shape == (5,)
    # No save_freq, no checkpoints.
    assert json.loads((root / "ppo_8x8.json").read_text())["checkpoints"] == []
    assert not list(root.glob("ppo_8x8_*_steps.zip"))


def test_load_errors_name_the_file(models, tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="nope.zip"):
        load_baseline_file("ppo", tmp_path / "nope.zip")
    with pytest.raises(ValueError, match="16x16|size=16"):
        load_baseline_file("ppo", models["root"] / "ppo_8x8.zip", size=16)
    with pytest.raises(ValueError, match="kind"):
        load_baseline_file("a2c", models["root"] / "ppo_8x8.zip")
    monkeypatch.setattr(baselines, "shipped_path", lambda kind, size=28: tmp_path / f"{kind}_{size}x{size}.zip")
    with pytest.raises(FileNotFoundError, match=r"dqn_28x28\.zip is missing.*gridnav train dqn"):
        load_baseline("dqn", 28)


def test_training_envs_never_replay_the_table1_maps():
    assert all(train_env_seed(s) != 0 for s in range(5))
    envs = baselines.make_training_env(PPOConfig(size=8, n_envs=2, seed=0))
    envs.reset()
    first = envs.envs[0].unwrapped.grid_map
    assert first != generate_maps(1, 8, 0)[0]
    envs.close()


def test_config_validation():
    with pytest.raises(ValueError, match="size"):
        baselines.validate_config(PPOConfig(size=10))
    with pytest.raises(ValueError, match="batch_size"):
        baselines.validate_config(PPOConfig(n_envs=1, n_steps=16, batch_size=64))
    with pytest.raises(ValueError, match="pool_seed"):
        baselines.validate_config(DQNConfig(pool_seed=-1))
    with pytest.raises(ValueError, match="save_freq must be a non-negative int"):
        baselines.validate_config(PPOConfig(save_freq=-5))
    with pytest.raises(TypeError, match="PPOConfig"):
        train_ppo(DQNConfig(size=8), held_out_maps(8, 2), log=None)
    with pytest.raises(ValueError, match="eval_maps are 8x8"):
        train_ppo(PPOConfig(size=16), held_out_maps(8, 2), log=None)


def test_native_pool_must_stay_in_the_training_half():
    with pytest.raises(ValueError, match="pool_size must be at most 10000"):
        train_baseline(DQNConfig(size=8, vec_env="native", pool_size=10_001), eval_maps=2, log=None)


# -- acting through the environment ----------------------------------------------
@pytest.mark.parametrize("kind", ["ppo", "dqn"])
def test_batched_rollout_equals_stepping_a_single_env(models, kind):
    """``PredictPlanner`` (one vector env, batched predict) gives the episodes of a plain ``GridNavEnv`` loop."""
    model = models[kind]
    maps = held_out_maps(8, 12)
    rollouts = PredictPlanner(model).plan(maps)
    for grid_map, rollout in zip(maps, rollouts):
        env = GridNavEnv(size=8)
        obs, _ = env.reset(options={"map": grid_map})
        cells, terminated, truncated = [env.agent], False, False
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(int(action))
            cells.append(env.agent)
        assert rollout.path() == cells and rollout.reached == terminated
        assert victim_path(model, grid_map) == cells  # the wrapper sees the same path


def test_batched_attack_equals_the_wrapper_episode(models):
    """``attack_row``'s outcome for a PPO equals a wrapped-env episode with the same (deterministic) cells."""
    model = models["ppo"]
    policy = PredictPlanner(model)
    maps = held_out_maps(8, 6)
    clean = clean_runs(policy, maps)
    cells, ok = choose_on_paths(clean, "topk", 1, np.random.default_rng(0), AttackParams())
    _, per_map = attack_row(policy, clean, cells, ok)
    env = ObstacleAttackWrapper(GridNavEnv(size=8), victim=model, n_obstacles=1, strategy="topk")
    for j, i in enumerate(np.flatnonzero(ok)):
        obs, info = env.reset(seed=0, options={"map": maps[int(i)]})
        assert info["attack"]["cells"] == [cells[i, 0].tolist()]
        steps, terminated, truncated = 0, False, False
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(int(action))
            steps += 1
        assert steps == per_map["steps_after"][j] and terminated == per_map["reached_after"][j]


def test_wrapper_with_sb3_make_vec_env_for_ppo(models):
    vin = VINPolicy.pretrained(8)
    venv = make_vec_env("GridNav-8x8-v1", n_envs=2, seed=1, wrapper_class=ObstacleAttackWrapper,
                        wrapper_kwargs={"victim": vin, "n_obstacles": 2, "strategy": "paper"})
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0,
                policy_kwargs={"features_extractor_class": GridNavCNN})
    model.learn(32)
    assert model.num_timesteps >= 32
    # White-box against the PPO itself: the wrapper rolls the SB3 model out to find its path.
    venv = make_vec_env("GridNav-8x8-v1", n_envs=2, seed=2, wrapper_class=ObstacleAttackWrapper,
                        wrapper_kwargs={"victim": models["ppo"], "n_obstacles": 1, "strategy": "random-turning"})
    venv.reset()
    assert all(len(info["attack"]["cells"]) == 1 for info in venv.reset_infos)
    rewards, lengths = evaluate_policy(models["ppo"], venv, n_eval_episodes=4, return_episode_rewards=True)
    assert len(rewards) == len(lengths) == 4


# -- command line and examples -----------------------------------------------
def test_cli_train_ppo_and_bad_options(tmp_path, capsys):
    out = tmp_path / "p.zip"
    rc = main(["train", "ppo", "--size", "8", "--total-timesteps", "64", "--n-envs", "2", "--eval-maps", "2",
               "--eval-freq", "64", "--n-steps", "32", "--batch-size", "32", "--net-arch", "16,16",
               "--threads", "none", "--out", str(out), "--quiet"])
    assert rc == 0 and out.is_file() and (tmp_path / "p.curve.png").stat().st_size > 1_000
    assert "held-out success" in capsys.readouterr().out
    meta = json.loads(out.with_suffix(".json").read_text())["config"]
    assert (meta["n_steps"], meta["batch_size"], meta["net_arch"], meta["threads"]) == (32, 32, [16, 16], None)
    with pytest.raises(SystemExit) as exc:  # argparse: unknown option, exit status 2 and a usage line
        main(["train", "dqn", "--size", "8", "--bogus", "1", "--out", str(tmp_path / "d.zip")])
    assert exc.value.code == 2 and "--bogus" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "dqn", "--learning-rate", "fast"])
    assert "--learning-rate: invalid float value: 'fast'" in capsys.readouterr().err
    assert main(["train", "dqn", "--size", "8", "--buffer-size", "0", "--out", str(tmp_path / "d.zip")]) == 2
    assert "buffer_size must be a positive int, got 0" in capsys.readouterr().err


def test_robustness_command_end_to_end(models, tmp_path, capsys):
    root, out = models["root"], tmp_path / "rob"
    rc = main(["robustness", "--size", "8", "--maps", "6", "--n", "1", "2", "--ppo", str(root / "ppo_8x8.zip"),
               "--dqn", str(root / "dqn_8x8.zip"), "--out", str(out), "--quiet"])
    assert rc == 0
    with open(out / "robustness.csv") as fh:
        rows = list(csv.DictReader(fh))
    # VIN: own path; PPO and DQN: own and VIN's path; x 2 strategies x 2 n.
    assert len(rows) == (1 + 2 + 2) * 2 * 2
    assert {(r["agent"], r["attacker"]) for r in rows} == {
        ("vin", "own"), ("ppo", "own"), ("ppo", "vin"), ("dqn", "own"), ("dqn", "vin")}
    for r in rows:
        assert int(r["maps"]) + int(r["skipped_maps"]) == 6
        if r["success_steps"]:
            assert 0.0 <= float(r["ci95_low"]) <= float(r["success_steps"]) <= float(r["ci95_high"]) <= 1.0
        if r["attacker"] == "own" and r["on_own_path"]:
            assert float(r["on_own_path"]) == 0.0  # white-box cells are never on the agent's path
    results = json.loads((out / "robustness.json").read_text())
    assert results["clean"]["vin"]["maps"] == 6
    table = (out / "robustness.md").read_text()
    assert table.startswith("| agent | attacker path |") and "VIN's path (transfer)" in table
    assert (out / "robustness.png").stat().st_size > 1_000


def test_robustness_names_a_missing_model(tmp_path, capsys):
    rc = main(["robustness", "--size", "8", "--agents", "ppo", "--maps", "2", "--ppo", str(tmp_path / "nope.zip"),
               "--out", str(tmp_path / "r")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope.zip" in err and "--ppo PATH" in err


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_examples_smoke(models, tmp_path, capsys):
    assert _example("train_ppo_8x8").main(["--quick", "--out", str(tmp_path / "ppo.zip")]) == 0
    assert "held-out 8x8 maps" in capsys.readouterr().out
    assert _example("attack_vin_figure").main(["--size", "8", "--tries", "3", "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 1_000
    rc = _example("compare_robustness").main(["--quick", "--ppo", str(models["root"] / "ppo_8x8.zip"),
                                               "--out", str(tmp_path / "cmp")])
    assert rc == 0 and (tmp_path / "cmp" / "robustness.md").is_file()


def test_robustness_runs_the_oracle_against_every_agent_on_common_maps(tmp_path):
    rc = main(["robustness", "--size", "8", "--maps", "12", "--n", "1", "--strategies", "paper", "--agents", "vin,dqn",
               "--no-transfer", "--oracle-maps", "4", "--no-figure", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    results = json.loads((tmp_path / "robustness.json").read_text())
    view = results["oracle"]
    assert view["maps"] == 4 and set(view["agents"]) == {"vin", "dqn"}
    for summary in view["agents"].values():
        assert summary["maps"] == 4 and summary["queries_per_map"] > 0
        assert summary["steps"]["successes"] <= summary["cost"]["successes"]  # 3 more moves is also costlier
    pairs = {(t["a"], t["b"], t["criterion"]) for t in view["paired"]}
    assert pairs == {("vin", "dqn", "steps"), ("vin", "dqn", "cost")}
    assert "exhaustive one-obstacle oracle against each agent" in (tmp_path / "robustness.md").read_text()
