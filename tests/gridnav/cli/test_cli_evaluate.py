"""``gridnav evaluate vin|ppo|dqn [PATH]``: any agent, shipped or from a file, with one table for every kind."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agents.baselines import evaluate_baseline, load_baseline, shipped_path
from agents.evaluation import evaluate_agent, evaluate_vin, observations_at
from agents.policy import VINPolicy, shipped_vin_path
from gridnav.cli import main
from gridnav_env.datasets import generate_maps
from gridnav_env.env import GridNavEnv

KINDS = ("vin", "ppo", "dqn")


@pytest.fixture(scope="module")
def maps8(tmp_path_factory):
    """24 fresh 8x8 maps and the .npz file that holds them."""
    maps = generate_maps(24, 8, seed=11)
    path = tmp_path_factory.mktemp("maps") / "maps8.npz"
    maps.save(path)
    return maps, path


def _evaluate(capsys, *argv: str) -> tuple[list[str], dict]:
    assert main(["evaluate", *argv, "--json", "--quiet"]) == 0
    out = capsys.readouterr().out
    return out[: out.index("{")].splitlines(), json.loads(out[out.index("{"):])


def test_every_kind_prints_the_same_table(maps8, capsys):
    maps, path = maps8
    tables = {kind: _evaluate(capsys, kind, "--size", "8", "--maps", str(path)) for kind in KINDS}
    headers = {kind: lines[:2] for kind, (lines, _) in tables.items()}
    assert headers["vin"] == headers["ppo"] == headers["dqn"]
    assert headers["vin"][0] == ("| maps | n | success | mean steps | extra steps | trajectory difference | accuracy "
                                 "| optimal-action rate |")
    for kind, (lines, rows) in tables.items():
        row = rows["maps8.npz"]
        assert set(row) == {"maps", "success", "mean_steps", "extra_steps", "trajectory_difference", "accuracy",
                            "optimal_action_rate"}
        assert lines[2].startswith(f"| maps8.npz | 24 | {100 * row['success']:.2f}% | {row['mean_steps']:.2f} |")
        assert 0 < row["success"] <= 1 and 0 <= row["accuracy"] <= row["optimal_action_rate"] <= 1, kind
    assert tables["vin"][1]["maps8.npz"] == evaluate_vin(VINPolicy.pretrained(8), maps)


def test_ppo_and_dqn_success_and_steps_are_the_baselines_own(maps8, capsys):
    """The CLI's numbers are evaluate_agent's; success and extra steps are also those evaluate_baseline gives
    (the same rollouts, the environment's budgets)."""
    maps, path = maps8
    for kind in ("ppo", "dqn"):
        model = load_baseline(kind, 8)
        expected = evaluate_agent(model, maps)
        _, rows = _evaluate(capsys, kind, "--size", "8", "--maps", str(path))
        assert rows == {"maps8.npz": expected}
        baseline = evaluate_baseline(model, maps)
        assert expected["success"] == baseline["success"]
        assert expected["extra_steps"] == pytest.approx(baseline["extra_steps"])


def test_a_path_evaluates_that_file(maps8, capsys):
    _, path = maps8
    common = ("--size", "8", "--maps", str(path))
    assert _evaluate(capsys, "dqn", str(shipped_path("dqn", 8)), *common) == _evaluate(capsys, "dqn", *common)
    shipped_vin = str(shipped_vin_path(8))
    by_path = _evaluate(capsys, "vin", shipped_vin, *common)
    assert by_path == _evaluate(capsys, "vin", "--checkpoint", shipped_vin, *common)
    assert by_path == _evaluate(capsys, "vin", *common)


class _PredictOnly:
    """A VIN seen only through SB3's ``predict``, as a PPO or DQN model is."""

    def __init__(self, policy: VINPolicy) -> None:
        self.policy = policy

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.policy.predict(observation, deterministic=deterministic)


def test_an_agent_seen_through_predict_gets_the_numbers_of_its_action_maps():
    """The two ways of asking for actions (action maps; predict on observations, rolled out in the vector env)
    agree on a VIN, which has both."""
    maps = generate_maps(40, 16, seed=3)
    policy = VINPolicy.pretrained(16)
    assert evaluate_agent(_PredictOnly(policy), maps) == evaluate_agent(policy, maps)


def test_observations_are_the_environments():
    maps = generate_maps(3, 8, seed=2)
    env = GridNavEnv(size=8)
    expected = np.stack([env.reset(options={"map": maps[i]})[0] for i in range(len(maps))])
    assert np.array_equal(observations_at(maps.obstacles, maps.goals, maps.starts), expected)


def test_steps_are_nan_when_no_run_succeeds():
    """An agent that always steps north never reaches a goal in another column: success 0, no steps to average."""
    class North:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(len(observation), dtype=np.int64), None

    maps = generate_maps(30, 8, seed=4)
    maps = maps[np.flatnonzero(maps.starts[:, 1] != maps.goals[:, 1])]
    result = evaluate_agent(North(), maps)
    assert result["maps"] == len(maps) > 10 and result["success"] == 0.0
    assert all(math.isnan(result[k]) for k in ("mean_steps", "extra_steps", "trajectory_difference"))
    assert 0 < result["accuracy"] <= result["optimal_action_rate"] < 1


def _shipped(kind: str, size: int = 8) -> str:
    return str(shipped_vin_path(size) if kind == "vin" else shipped_path(kind, size))


@pytest.mark.parametrize("argv, message", [
    (["ppo", "/nonexistent/ppo.zip", "--size", "8"], "PPO model file '/nonexistent/ppo.zip' does not exist"),
    (["vin", "/nonexistent/vin.pt", "--size", "8"], "does not exist"),
    (["ppo", _shipped("vin"), "--size", "8"], "is not a readable PPO model"),
    (["dqn", _shipped("ppo"), "--size", "8"], "PPO model, not DQN"),
    (["vin", _shipped("ppo"), "--size", "8"], "is not a readable VIN checkpoint file"),
    (["ppo", _shipped("ppo"), "--size", "16"], "is a PPO model for 8x8 maps, not size=16"),
    (["vin", _shipped("vin"), "--size", "16"], "for 8x8 maps, not size=16"),
    (["vin", "a.pt", "--checkpoint", "b.pt"], "as PATH or as --checkpoint, not both"),
])
def test_bad_input_is_one_error_line(argv, message, capsys):
    assert main(["evaluate", *argv, "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("gridnav: error: ") and message in err, err


def test_maps_of_another_size_are_refused_before_any_rollout(maps8, capsys):
    _, path = maps8
    assert main(["evaluate", "ppo", "--size", "16", "--maps", str(path), "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"gridnav: error: --maps {str(path)!r} holds 8x8 maps, not --size 16\n"
