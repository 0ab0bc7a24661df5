"""Issue #44's seams: reset options, registered ids' fixed kwargs, one info["attack"] layout, JSON in Monitor."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest

import gridnav_env  # noqa: F401
from gridnav_env import GridNavEnv
from gridnav_env.vector import GridNavVectorEnv, per_env_info


@pytest.mark.parametrize("options", [[], (), "map", 3, [("map", None)]])
def test_reset_options_must_be_none_or_a_dict(options):
    with pytest.raises(TypeError, match="options must be None or a dict"):
        GridNavEnv(size=8).reset(options=options)
    with pytest.raises(TypeError, match="options must be None or a dict"):
        GridNavVectorEnv(2, size=8, pool_size=4).reset(options=options)


def test_reset_options_none_and_dict_are_fine():
    env = GridNavEnv(size=8)
    env.reset(seed=0, options=None)
    env.reset(seed=0, options={})


@pytest.mark.parametrize("kwargs", [{"size": 16}, {"generator_version": 1}, {"size": "8"}, {"size": 8.5}])
def test_a_kwarg_that_contradicts_the_id_is_refused(kwargs):
    with pytest.raises(ValueError, match="'GridNav-8x8-v0' fixes"):
        gym.make("GridNav-8x8-v0", **kwargs)
    with pytest.raises(ValueError, match="'GridNav-8x8-v0' fixes"):
        gym.make_vec("GridNav-8x8-v0", num_envs=2, vectorization_mode="vector_entry_point", pool_size=4, **kwargs)
    with pytest.raises(ValueError, match="'GridNav-8x8-v0' fixes"):
        gym.make_vec("GridNav-8x8-v0", num_envs=2, vectorization_mode="sync", **kwargs)


def test_a_matching_kwarg_is_fine():
    env = gym.make("GridNav-16x16-v1", size=16, generator_version=1)
    assert env.unwrapped.size == 16 and env.unwrapped.generator_version == 1
    assert isinstance(env.unwrapped, GridNavEnv)
    envs = gym.make_vec("GridNav-8x8-v1", num_envs=2, pool_size=4, size=8)
    assert isinstance(envs.unwrapped, GridNavVectorEnv) and envs.unwrapped.size == 8


def test_a_vector_env_given_to_the_wrapper_points_to_the_vector_attack():
    from attacks import ObstacleAttackWrapper, VectorObstacleAttack  # noqa: F401  (the name the message gives)

    with pytest.raises(TypeError, match="attacks.VectorObstacleAttack"):
        ObstacleAttackWrapper(gym.make_vec("GridNav-8x8-v1", num_envs=2, pool_size=4))


def _layout(info):
    return {k: _layout(v) if isinstance(v, dict) else (type(v).__name__, getattr(v, "dtype", None))
            for k, v in info.items()}


def test_info_attack_has_one_layout_under_every_vector_env():
    from attacks import ObstacleAttackWrapper, VectorObstacleAttack

    sync = gym.make_vec("GridNav-8x8-v1", num_envs=3, vectorization_mode="sync",
                        wrappers=[lambda e: ObstacleAttackWrapper(e, n_obstacles=2)])
    native = VectorObstacleAttack(gym.make_vec("GridNav-8x8-v1", num_envs=3, pool_size=16), n_obstacles=2)
    _, s_info = sync.reset(seed=0)
    _, n_info = native.reset(seed=0)
    assert _layout(s_info["attack"]) == _layout(n_info["attack"])
    assert s_info["_attack"].tolist() == n_info["_attack"].tolist() == [True] * 3
    _, *_, n_step = native.step(np.zeros(3, dtype=np.int64))
    assert _layout(n_step["attack"]) == _layout(n_info["attack"])
    for info in (s_info, n_info):
        records = per_env_info(info, "attack", 3)
        for record in records:
            assert len(record["cells"]) == 2 and all(isinstance(c, list) for c in record["cells"])
            assert json.loads(str(record)) == record
            assert type(record["n_obstacles"]) is int


def test_monitor_csv_holds_the_attack_as_json(tmp_path):
    from stable_baselines3.common.monitor import Monitor

    from attacks import ObstacleAttackWrapper

    env = Monitor(ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), n_obstacles=1), str(tmp_path / "m"),
                  info_keywords=("attack",))
    _, info = env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    with open(tmp_path / "m.monitor.csv") as fh:
        next(fh)
        row = next(csv.DictReader(fh))
    assert json.loads(row["attack"]) == info["attack"]
