"""GridNav and its attack inside ordinary Gymnasium and Stable-Baselines3 code, as a user would write it."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import DtypeObservation, FlattenObservation
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecMonitor

import gridnav_env  # noqa: F401  (registers the ids)
from agents import VINPolicy
from agents.vec_env import GridNavSB3VecEnv
from attacks import ObstacleAttackWrapper, VectorObstacleAttack
from gridnav_env import GridNavVectorEnv, generate_maps

ID = "GridNav-8x8-v1"


@pytest.fixture(scope="module")
def ppo():
    """A PPO trained in this process (its tensors are not graph leaves: deep copies of it fail)."""
    model = PPO("MlpPolicy", make_vec_env(ID, n_envs=2, seed=0), n_steps=64, batch_size=64, n_epochs=1, seed=0)
    return model.learn(128)


def test_a_ppo_trained_in_process_is_the_victim_and_is_shared_not_copied(ppo):
    venv = make_vec_env(ID, n_envs=2, seed=1, wrapper_class=ObstacleAttackWrapper,
                        wrapper_kwargs=dict(victim=ppo, n_obstacles=2))
    venv.reset()
    victims = [env.victim for env in venv.envs]
    assert victims[0].policy is ppo and victims[1].policy is ppo  # one model, by reference
    assert all(len(info["attack"]["cells"]) == 2 for info in venv.reset_infos)
    rewards, _ = evaluate_policy(ppo, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2


@pytest.mark.parametrize("inner", [FlattenObservation, lambda e: DtypeObservation(e, np.float32)])
def test_observation_wrappers_inside_the_attack_see_the_attacked_map(inner):
    env = ObstacleAttackWrapper(inner(gym.make(ID)), victim="vin", n_obstacles=2)
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape
    obstacles = np.asarray(obs).reshape(3, 8, 8)[0]
    assert all(obstacles[tuple(cell)] == 1 for cell in info["attack"]["cells"])
    obs2, *_ = env.step(0)
    assert obs2.shape == obs.shape
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")  # a wrapped env
        check_env(env, skip_render_check=True)


def test_the_attack_record_is_in_every_step_and_reaches_monitor_and_evaluate_policy():
    vin = VINPolicy.pretrained(8)
    seen = []

    def callback(locals_, globals_):
        seen.append(locals_["info"]["attack"]["cells"])

    def make_env():
        return ObstacleAttackWrapper(Monitor(gym.make(ID), info_keywords=("attack",)), victim=vin, n_obstacles=1)

    venv = make_vec_env(make_env, n_envs=2, seed=4)
    evaluate_policy(vin, venv, n_eval_episodes=4, callback=callback)
    assert len(seen) >= 4 and all(len(cells) == 1 for cells in seen)
    # A Monitor outside the attack sees it too, in the info of the episode's last step.
    env = Monitor(ObstacleAttackWrapper(gym.make(ID), victim=vin), info_keywords=("attack",))
    _, info = env.reset(seed=5)
    done = False
    while not done:
        _, _, terminated, truncated, step_info = env.step(int(vin.predict(env.unwrapped._obs)[0]))
        done = terminated or truncated
        assert step_info["attack"]["cells"] == info["attack"]["cells"]
    assert step_info["episode"]["attack"]["cells"] == info["attack"]["cells"]


def test_episode_limits_behave_alike_in_every_mode():
    """``max_steps`` replaces the per-map budget; ``max_episode_steps`` caps it (Gymnasium's TimeLimit).

    Both hold in every mode.
    """
    maps = generate_maps(6, 8, seed=2)

    def lengths(envs, steps=150):
        """Episode lengths of 'always NE-NW', a policy that rarely reaches the goal."""
        envs.reset(seed=0)  # with the same maps and seed both modes draw the same maps
        out, current = [], np.zeros(3, int)
        for t in range(steps):
            _, _, terminated, truncated, _ = envs.step(np.full(3, 4 + t % 2))
            current += 1
            for i in np.flatnonzero(terminated | truncated):
                out.append((int(i), int(current[i]), bool(terminated[i])))
                current[i] = -1  # the next step is the autoreset
        return sorted(out)

    for kwargs in ({"max_steps": 40}, {"max_episode_steps": 3}, {}):
        native = gym.make_vec(ID, num_envs=3, maps=maps, **kwargs)
        sync = gym.make_vec(ID, num_envs=3, vectorization_mode="sync", maps=maps, **kwargs)
        a, b = lengths(native), lengths(sync)
        assert a == b and a, kwargs
        if kwargs:
            limit = next(iter(kwargs.values()))
            assert all(n <= limit for _, n, _ in a) and any(n == limit for _, n, done in a if not done), kwargs
    env = gym.make(ID, max_steps=100)
    _, info = env.reset(seed=0)
    assert info["max_steps"] == 100  # lengthened: the default budget of this map is far smaller
    assert gym.make(ID).reset(seed=0)[1]["max_steps"] < 100


def test_native_and_sync_give_the_same_infos_options_and_episodes_on_the_same_maps():
    maps = generate_maps(16, 8, seed=9)
    native = gym.make_vec(ID, num_envs=3, maps=maps)
    sync = gym.make_vec(ID, num_envs=3, vectorization_mode="sync", maps=maps)
    for envs in (native, sync):
        envs.reset(seed=2)
    (on, in_), (os_, is_) = native.reset(seed=2), sync.reset(seed=2)
    np.testing.assert_array_equal(on, os_)
    assert sorted(k for k in in_ if not k.startswith("_")) == sorted(k for k in is_ if not k.startswith("_"))
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = rng.integers(0, 8, 3)
        a, b = native.step(actions), sync.step(actions)
        for x, y in zip(a[:4], b[:4]):
            np.testing.assert_array_equal(x, y)
        assert set(a[4]) == set(b[4])
        for key in ("optimal_path_length", "optimal_path_cost", "distance_to_goal", "max_steps", "map_index",
                    "is_success", "blocked"):
            np.testing.assert_array_equal(a[4][key][a[4][f"_{key}"]], np.asarray(b[4][key])[a[4][f"_{key}"]], key)
    # options={"map": ...} is accepted by both
    grid_map = maps[5]
    obs_n, info_n = native.reset(options={"map": grid_map})
    obs_s, _ = sync.reset(options={"map": grid_map})
    np.testing.assert_array_equal(obs_n, obs_s)
    assert (info_n["map_index"] == -1).all()


def test_native_draws_from_a_pool_where_sync_draws_fresh_maps():
    """The one stated difference of the modes without ``maps``: the native env's pool of 4,096 maps."""
    native = gym.make_vec(ID, num_envs=2)
    sync = gym.make_vec(ID, num_envs=2, vectorization_mode="sync")
    o_native, _ = native.reset(seed=0)
    o_sync, _ = sync.reset(seed=0)
    pool = native.unwrapped.maps
    index = native.unwrapped.map_indices
    np.testing.assert_array_equal(o_native[:, 0], pool.obstacles[index].astype(np.uint8))
    assert not np.array_equal(o_native, o_sync)
    assert "pool" in GridNavVectorEnv.__doc__ and "fresh map at every reset" in GridNavVectorEnv.__doc__


def test_spec_to_json_with_a_victim_and_gym_make_of_the_spec():
    vin = VINPolicy.pretrained(8)
    env = ObstacleAttackWrapper(gym.make(ID), victim=vin, n_obstacles=2)
    again = gym.make(env.spec)
    assert again.victim is vin  # rebuilt in-process with the same object
    text = env.spec.to_json()
    assert json.loads(text)["additional_wrappers"][0]["kwargs"]["victim"] == "object:VINPolicy"
    with pytest.raises(ValueError, match="was a Python object recorded in a spec"):
        gym.make(EnvSpec.from_json(text))
    named = ObstacleAttackWrapper(gym.make(ID), victim="vin", n_obstacles=1)
    rebuilt = gym.make(EnvSpec.from_json(named.spec.to_json()))
    o1, i1 = named.reset(seed=1)
    o2, i2 = rebuilt.reset(seed=1)
    np.testing.assert_array_equal(o1, o2)
    assert i1["attack"] == i2["attack"]
    with pytest.raises(ValueError, match="not a known name"):
        ObstacleAttackWrapper(gym.make(ID), victim="vni")


@pytest.mark.parametrize("strategy", ["topk", "gradient", "learned"])
def test_vector_attack_equals_the_single_env_attack_on_the_same_maps(strategy):
    """Same maps, a deterministic strategy: the batched attack adds the wrapper's cells."""
    maps = generate_maps(12, 8, seed=11)
    vin = VINPolicy.pretrained(8)
    envs = VectorObstacleAttack(GridNavVectorEnv(12, size=8, maps=maps), victim=vin, n_obstacles=2, strategy=strategy)
    obs, info = envs.reset(seed=0, options={"map_index": np.arange(12)})
    single = ObstacleAttackWrapper(gym.make(ID), victim=vin, n_obstacles=2, strategy=strategy)
    for i in range(12):
        o, inf = single.reset(options={"map": maps[i]})
        np.testing.assert_array_equal(obs[i], o)
        assert info["attack"]["cells"][i] == inf["attack"]["cells"]
    if strategy != "topk":
        return
    # Autoreset attacks the new maps too, and SB3 sees the records.
    adapter = GridNavSB3VecEnv(VectorObstacleAttack(gym.make_vec(ID, num_envs=4, pool_size=64), victim=vin))
    venv = VecMonitor(adapter)
    venv.seed(0)
    obs = venv.reset()
    finished = 0
    for _ in range(40):
        actions, _ = vin.predict(obs)
        obs, _, dones, infos = venv.step(actions)
        for i in np.flatnonzero(dones):
            finished += 1
            assert "attack" in infos[i] and obs[i, 0][tuple(adapter.reset_infos[i]["attack"]["cells"][0])] == 1
    assert finished > 0
    rewards, _ = evaluate_policy(vin, venv, n_eval_episodes=8, return_episode_rewards=True)
    assert len(rewards) == 8


def test_named_victims_are_loaded_once_per_process():
    a = ObstacleAttackWrapper(gym.make(ID), victim="vin")
    b = ObstacleAttackWrapper(gym.make(ID), victim="vin")
    assert a.victim is b.victim and a.victim.size == 8
