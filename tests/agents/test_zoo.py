"""rl-baselines3-zoo trains on GridNav with the package's hyper-parameter files, a few hundred steps each."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")

#: rl-baselines3-zoo runs: minutes of training (``pytest -m 'not slow'`` leaves them out).
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("algo, conf, params", [
    ("ppo", "ppo_attacked.yml", ["n_envs:2", "n_steps:64", "batch_size:64"]),
    ("dqn", "dqn.yml", ["n_envs:2", "learning_starts:64"]),
])
def test_zoo_trains_with_the_shipped_hyperparameters(tmp_path, algo, conf, params):
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", "GridNav-8x8-v1", "--gym-packages",
           "gridnav_env", "--conf-file", str(ROOT / "hyperparams" / conf), "-n", "256", "--eval-freq", "-1",
           "--log-folder", str(tmp_path), "--seed", "0", "-params", *params]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    saved = list((tmp_path / algo).glob("GridNav-8x8-v1_*/GridNav-8x8-v1.zip"))
    assert len(saved) == 1
    config = (saved[0].parent / "GridNav-8x8-v1" / "config.yml").read_text()
    assert "GridNavCNN" in config
    if conf == "ppo_attacked.yml":
        assert "ObstacleAttackWrapper" in config
