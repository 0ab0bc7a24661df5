"""DQN's n-step returns, learning-rate schedule and Q-value diagnostics; the shipped baselines at every size."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.buffers import NStepReplayBuffer

from agents.baselines import (
    DIAGNOSTIC_FIELDS,
    DQNConfig,
    evaluate_baseline,
    load_baseline,
    load_baseline_file,
    optimal_start_values,
    shipped_path,
    start_observations,
    torch_threads,
    train_dqn,
    validate_config,
)
from gridnav.studies.protocol import MapProtocol
from gridnav_env import vin_author_test_set
from gridnav_env.env import GridNavEnv
from gridnav_env.planning import distances_to_goal, expert_actions_batch

#: The greedy success each shipped baseline must keep on the first maps of the authors' test set
#: (the issue's targets, 95% at 8x8 and 90% at 16x16, less a margin for the 200-map sample).
SHIPPED_FLOOR = {8: 0.93, 16: 0.87}


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def test_start_observations_are_the_envs_first_observations():
    maps = MapProtocol(size=8).held_out_maps(5)
    obs = start_observations(maps)
    for i in range(len(maps)):
        env_obs, _ = GridNavEnv(size=8, maps=maps[i:i + 1]).reset(seed=0)
        assert np.array_equal(obs[i], env_obs)


@pytest.mark.parametrize("gamma, penalty", [(0.99, 0.01), (1.0, 0.01), (0.99, 0.1)])
def test_optimal_start_values_equal_the_return_of_an_optimal_path(gamma, penalty):
    maps = MapProtocol(size=8).held_out_maps(6)
    values = optimal_start_values(maps, gamma=gamma, shaping_scale=0.1, step_penalty=penalty)
    for i in range(len(maps)):
        env = GridNavEnv(size=8, maps=maps[i:i + 1], shaping_scale=0.1, shaping_gamma=gamma, step_penalty=penalty)
        env.reset(seed=0)
        dist = distances_to_goal(maps.obstacles[i], maps.goals[i])
        actions = expert_actions_batch(maps.obstacles[i:i + 1], maps.goals[i:i + 1], dist[None])[0]
        cell, total, discount, done = tuple(maps.starts[i]), 0.0, 1.0, False
        while not done:
            _, reward, done, truncated, info = env.step(int(actions[cell]))
            assert not truncated
            total += discount * reward
            discount *= gamma
            cell = tuple(int(v) for v in env.agent)
        assert info["is_success"]
        assert values[i] == pytest.approx(total, abs=1e-9)


def test_n_step_dqn_with_a_linear_learning_rate_trains_records_diagnostics_and_loads_safely(tmp_path):
    config = DQNConfig(size=8, total_timesteps=640, n_envs=2, learning_starts=64, buffer_size=2_000, batch_size=32,
                       n_steps=3, learning_rate=1e-3, learning_rate_final=1e-4, diagnostics_freq=200, eval_freq=320,
                       out=str(tmp_path / "dqn_8x8.zip"))
    maps = MapProtocol(size=8).held_out_maps(8)
    model = train_dqn(config, maps, log=None)
    assert isinstance(model.replay_buffer, NStepReplayBuffer) and model.replay_buffer.n_steps == 3
    # The schedule reached the optimizer: the last update ran near the final rate, not the initial one.
    assert model.policy.optimizer.param_groups[0]["lr"] < 2e-4
    assert model.learning_rate == 1e-3  # the zip keeps a plain number

    rows = list(csv.DictReader((tmp_path / "dqn_8x8.diag.csv").open()))
    assert tuple(rows[0]) == DIAGNOSTIC_FIELDS and len(rows) == 3
    assert [int(r["timesteps"]) for r in rows] == [200, 400, 600]
    v_star = float(np.mean(optimal_start_values(maps, config.gamma, config.shaping_scale,
                                                step_penalty=config.step_penalty)))
    for row in rows:
        assert float(row["v_star_start"]) == pytest.approx(v_star, rel=1e-4)
        assert float(row["q_overestimate"]) == pytest.approx(float(row["q_start"]) - v_star, abs=1e-3)
        assert float(row["td_error"]) >= 0 and float(row["td_error_max"]) >= float(row["td_error"])
    assert float(rows[-1]["learning_rate"]) < float(rows[0]["learning_rate"])
    assert [r["timesteps"] for r in model.gridnav_metadata["diagnostics"]] == [200, 400, 600]

    safe = load_baseline_file("dqn", config.out, size=8)
    assert isinstance(safe.replay_buffer, NStepReplayBuffer)
    obs = start_observations(maps)
    assert np.array_equal(safe.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    load_baseline_file("dqn", tmp_path / "dqn_8x8_best.zip", size=8)  # saved mid-run, before the metadata


def test_dqn_config_checks_the_new_settings():
    for bad in ({"n_steps": 0}, {"learning_rate_final": 0.0}, {"learning_rate_final": float("nan")},
                {"diagnostics_freq": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            validate_config(DQNConfig(**bad))
    validate_config(DQNConfig(diagnostics_freq=0, learning_rate_final=None))


@pytest.mark.parametrize("size", [8, 16])
@pytest.mark.parametrize("kind, cls", [("ppo", PPO), ("dqn", DQN)])
def test_shipped_baselines_at_every_size_load_safely_and_navigate(kind, cls, size):
    path = shipped_path(kind, size)
    safe = load_baseline(kind, size)
    reference = cls.load(path, device="cpu")  # SB3's own (unpickling) load of our trusted file
    maps = vin_author_test_set(size)[:200]
    obs = start_observations(maps)
    assert np.array_equal(safe.predict(obs, deterministic=True)[0], reference.predict(obs, deterministic=True)[0])
    assert evaluate_baseline(safe, maps)["success"] >= SHIPPED_FLOOR[size]
