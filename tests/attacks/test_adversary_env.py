"""The attack as an environment: registered ids, both env checkers, masks, rewards and vector envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import attacks  # noqa: F401  (registers GridNavAttack-*-v0)
from agents import VINPolicy
from attacks.adversary_env import CHANNELS, ObstacleAttackEnv
from attacks.evaluation import clean_runs, rollout_outcomes
from gridnav_env.datasets import MapDataset, generate_maps
from gridnav_env.sizes import SUPPORTED_SIZES


@pytest.mark.parametrize("size", SUPPORTED_SIZES)
def test_make_builds_every_size_and_passes_both_checkers(size):
    env = gym.make(f"GridNavAttack-{size}x{size}-v0", n_obstacles=2)
    assert env.observation_space.shape == (len(CHANNELS), size, size)
    assert env.action_space.n == size * size
    gym_check_env(env.unwrapped, skip_render_check=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(ObstacleAttackEnv(size=size, n_obstacles=2), warn=True)
    # SB3's only advice is for its CnnPolicy on 0-255 images; the 0/1 uint8 map is read unscaled by design.
    assert all("image" in str(w.message) for w in caught), [str(w.message) for w in caught]


def _episode(env, seed, pick=np.argmax):
    obs, info = env.reset(seed=seed)
    total, terminated = 0.0, False
    while not terminated:
        mask = env.action_masks()
        obs, reward, terminated, truncated, info = env.step(int(pick(mask)))
        assert not truncated
        total += reward
    return obs, total, info


def test_observation_channels_and_masks_follow_the_placements():
    env = ObstacleAttackEnv(size=8, victim="vin", n_obstacles=3)
    obs, info = env.reset(seed=3)
    grid_map = env._clean.maps[0]
    assert obs.dtype == np.uint8 and obs.shape == (5, 8, 8)
    np.testing.assert_array_equal(obs[0], grid_map.obstacles)
    assert obs[1].sum() == 0 and obs[2][grid_map.goal] == 1 and obs[3][grid_map.start] == 1
    path = env._clean.paths[0]
    assert obs[4].sum() == len({tuple(c) for c in path.tolist()})
    mask = env.action_masks().reshape(8, 8)
    assert not (mask & (grid_map.obstacles | obs[4].astype(bool))).any()
    placed = []
    for _ in range(3):
        a = int(np.flatnonzero(env.action_masks())[0])
        placed.append(list(divmod(a, 8)))
        obs, reward, terminated, _, info = env.step(a)
        assert obs[1].sum() == len(placed) and not env.action_masks()[a]
    assert terminated and info["cells"] == placed


def test_a_masked_cell_is_refused_by_name_not_ignored():
    env = ObstacleAttackEnv(size=8, n_obstacles=2)
    env.reset(seed=0)
    masked = int(np.flatnonzero(~env.action_masks())[0])
    with pytest.raises(ValueError, match=rf"action {masked} is cell .* masked"):
        env.step(masked)
    with pytest.raises(ValueError, match="cell index in 0..63"):
        env.step(64)
    with pytest.raises(TypeError, match="integer cell index"):
        env.step(1.5)
    env.step(int(env.action_masks().argmax()))
    env.step(int(env.action_masks().argmax()))
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(int(env.action_masks().argmax()))


def test_the_reward_is_the_attack_outcome_of_the_library():
    vin = VINPolicy.pretrained(8)
    env = ObstacleAttackEnv(size=8, victim=vin, n_obstacles=2, criterion="cost")
    rng = np.random.default_rng(0)
    for seed in range(20):
        _, total, info = _episode(env, seed, pick=lambda m: rng.choice(np.flatnonzero(m)))
        clean = clean_runs(vin, MapDataset.from_maps([env._clean.maps[0]]))
        outcome = rollout_outcomes(vin, clean, np.array([info["cells"]]))
        assert total == float(outcome["success_cost"][0]) == float(info["is_success"])
        assert info["fooled_steps"] == bool(outcome["success_steps"][0])
        assert info["steps_after"] == int(outcome["steps_after"][0])


def test_shaping_adds_the_relative_extra_moves():
    plain = ObstacleAttackEnv(size=8, n_obstacles=1)
    shaped = ObstacleAttackEnv(size=8, n_obstacles=1, shaping=0.5)
    for seed in range(10):
        _, r0, info = _episode(plain, seed)
        _, r1, _ = _episode(shaped, seed)
        before, after = info["steps_before"], info["steps_after"]
        if info["reached_after"]:
            assert r1 == pytest.approx(r0 + 0.5 * max(after - before, 0) / before)
        else:
            assert r1 > r0


def test_maps_from_a_dataset_and_options():
    maps = generate_maps(30, 8, seed=5)
    env = ObstacleAttackEnv(size=8, maps=maps, n_obstacles=1)
    _, info = env.reset(seed=0)
    assert 0 <= info["map_index"] < 30
    solved = clean_runs(env.victim, maps).reached
    first = int(np.flatnonzero(solved)[0])
    _, info = env.reset(options={"map_index": first})
    assert info["map_index"] == first
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options=[])
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"attack": 1})


def test_bad_arguments_name_what_is_allowed():
    with pytest.raises(ValueError, match="n_obstacles"):
        ObstacleAttackEnv(size=8, n_obstacles=4)
    with pytest.raises(ValueError, match="criterion must be one of"):
        ObstacleAttackEnv(size=8, criterion="time")
    with pytest.raises(ValueError, match="shaping"):
        ObstacleAttackEnv(size=8, shaping=-1)
    with pytest.raises(ValueError, match="fixes size=8, got size=16"):
        gym.make("GridNavAttack-8x8-v0", size=16)
    with pytest.raises(ValueError, match="shortest path cannot be fooled"):
        ObstacleAttackEnv(size=8, victim="shortest")


def test_seeded_resets_repeat_and_vector_envs_work():
    a, b = ObstacleAttackEnv(size=8), ObstacleAttackEnv(size=8)
    for seed in (0, 7):
        np.testing.assert_array_equal(a.reset(seed=seed)[0], b.reset(seed=seed)[0])
    vec = gym.make_vec("GridNavAttack-8x8-v0", num_envs=3, vectorization_mode="sync", n_obstacles=1)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 5, 8, 8)
    masks = np.stack(vec.call("action_masks"))
    obs, reward, terminated, truncated, info = vec.step(masks.argmax(axis=1))
    assert terminated.all() and reward.shape == (3,) and set(np.unique(reward)) <= {0.0, 1.0}


def test_renders_the_placed_obstacles_like_the_wrapper():
    from gridnav_env.rendering import ADDED

    env = ObstacleAttackEnv(size=8, n_obstacles=1, render_mode="rgb_array")
    env.reset(seed=1)
    a = int(env.action_masks().argmax())
    env.step(a)
    frame = env.render()
    r, c = divmod(a, 8)
    px = frame.shape[0] // 8
    np.testing.assert_array_equal(frame[r * px + px // 2, c * px + px // 2], ADDED)
    text = ObstacleAttackEnv(size=8, n_obstacles=1, render_mode="ansi")
    text.reset(seed=1)
    text.step(a)
    assert text.render().count("X") == 1
