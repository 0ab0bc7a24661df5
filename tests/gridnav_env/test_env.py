"""``GridNavEnv``: the Gymnasium API, checkers, rewards, episode ends, attacks and rendering."""

from __future__ import annotations

import math
import pickle
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env as gym_check_env

import gridnav_env
from gridnav_env import GridMap, GridNavEnv, generate_maps
from gridnav_env.grid import ACTIONS, with_border
from gridnav_env.planning import distances_to_goal, expert_actions
from gridnav_env.rendering import AGENT
from gridnav_env.rollouts import shortest_path

IDS = ["GridNav-8x8-v1", "GridNav-16x16-v1", "GridNav-28x28-v1"]
SQRT2 = math.sqrt(2.0)

#: The only warnings SB3's checker may give: the observation looks like an
#: image to it, smaller than 36x36 and with bounds [0, 1].
SB3_IMAGE_WARNINGS = (
    r"The minimal resolution for an image is 36x36",
    r"It seems that your observation space .* is an image but the upper and lower bounds are not in \[0, 255\]",
)


def open_map(size: int = 8, start=(1, 1), goal=(6, 6)) -> GridMap:
    return GridMap.create(with_border(np.zeros((size, size), dtype=bool)), start, goal)


def action_towards(a, b) -> int:
    delta = (int(np.sign(b[0] - a[0])), int(np.sign(b[1] - a[1])))
    return [tuple(d) for d in ACTIONS.tolist()].index(delta)


def make(size: int = 8, **kwargs) -> GridNavEnv:
    return GridNavEnv(size=size, **kwargs)


# -- registration and checkers ---------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_without_warnings(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_only_image_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    messages = [str(w.message) for w in caught]
    unexpected = [m for m in messages if not any(re.match(p, m) for p in SB3_IMAGE_WARNINGS)]
    assert unexpected == []
    # both filtered warnings are the ones SB3 gives for a small [0, 1] image
    assert all(any(re.match(p, m) for m in messages) for p in SB3_IMAGE_WARNINGS)




def test_registered_ids_and_module_prefix():
    for env_id in IDS:
        assert env_id in gym.registry
    env = gym.make("gridnav_env:GridNav-28x28-v1")
    obs, info = env.reset(seed=0)
    assert obs.shape == (3, 28, 28) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    assert env.action_space == gym.spaces.Discrete(8)


def test_spec_json_round_trip():
    env = gym.make("GridNav-16x16-v1", max_steps=7, step_penalty=0.02)
    text = env.spec.to_json()
    spec = EnvSpec.from_json(text)
    assert spec == env.spec
    again = gym.make(spec)
    assert again.unwrapped.max_steps == 7 and again.unwrapped.step_penalty == 0.02
    assert again.unwrapped.size == 16
    again.reset(seed=0)
    # and the registered spec itself
    plain = gym.make(gym.spec("GridNav-16x16-v1"))
    assert plain.unwrapped.size == 16 and plain.unwrapped.max_steps is None


def test_make_vec_sync():
    envs = gym.make_vec("GridNav-8x8-v1", num_envs=3, vectorization_mode="sync")
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, 3, 8, 8) and obs.dtype == np.uint8
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, reward, terminated, truncated, info = envs.step(rng.integers(0, 8, size=3))
        assert obs.shape == (3, 3, 8, 8)
        assert reward.shape == (3,) and terminated.shape == (3,) and truncated.shape == (3,)
        assert (obs[:, 2].reshape(3, -1).sum(axis=1) == 1).all()
    envs.close()


# -- determinism and pickling --------------------------------------------------------


def _run(env, seed: int, actions) -> list:
    out = []
    obs, info = env.reset(seed=seed)
    out.append((obs.copy(), dict(info)))
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(int(a))
        out.append((obs.copy(), reward, terminated, truncated, dict(info)))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs.copy(), dict(info)))
    return out


def _assert_same_runs(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            if isinstance(u, np.ndarray):
                np.testing.assert_array_equal(u, v)
            else:
                assert u == v


@pytest.mark.parametrize("env_id", ["GridNav-8x8-v1", "GridNav-28x28-v1"])
def test_seeded_determinism(env_id):
    actions = np.random.default_rng(1).integers(0, 8, size=300)
    first = _run(gym.make(env_id), 123, actions)
    second = _run(gym.make(env_id), 123, actions)
    _assert_same_runs(first, second)
    other = _run(gym.make(env_id), 124, actions)
    assert not np.array_equal(first[0][0], other[0][0])


def _run_continue(env, actions) -> list:
    """Step through ``actions``, resetting (unseeded) whenever an episode ends."""
    out = []
    for a in actions:
        step = env.step(int(a))
        out.append(step)
        if step[2] or step[3]:
            out.append(env.reset())
    return out


@pytest.mark.parametrize("wrapped", [True, False], ids=["gym.make", "bare"])
def test_pickle_after_reset(wrapped):
    env = gym.make("GridNav-16x16-v1") if wrapped else make(16)
    env.reset(seed=5)
    env.step(2)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.unwrapped.grid_map == env.unwrapped.grid_map
    assert clone.unwrapped.agent == env.unwrapped.agent
    actions = np.random.default_rng(2).integers(0, 8, size=200)
    # the episodes that follow, resets included, are the same: the RNG state was pickled too
    _assert_same_runs(_run_continue(env, actions), _run_continue(clone, actions))


# -- maps ----------------------------------------------------------------------------


def test_reset_with_explicit_map():
    env = make(8)
    m = open_map(8, start=(2, 1), goal=(5, 6))
    obs, info = env.reset(seed=0, options={"map": m})
    assert env.grid_map is m
    np.testing.assert_array_equal(obs[0], m.obstacles.astype(np.uint8))
    assert obs[1].sum() == 1 and obs[1][m.goal] == 1
    assert obs[2].sum() == 1 and obs[2][m.start] == 1
    assert info["map_index"] == -1
    with pytest.raises(ValueError):
        env.reset(options={"map": open_map(16)})
    with pytest.raises(TypeError):
        env.reset(options={"map": m.obstacles})
    blocked = with_border(np.zeros((8, 8), dtype=bool))
    blocked[:, 3] = True
    with pytest.raises(ValueError, match="cannot be reached"):
        env.reset(options={"map": GridMap.create(blocked, (2, 1), (2, 5), check_reachable=False)})
    with pytest.raises(ValueError):
        env.reset(options={"bogus": 1})


def test_maps_dataset_and_map_index():
    maps = generate_maps(6, size=8, seed=9)
    env = gym.make("GridNav-8x8-v1", maps=maps)
    for i in (0, 5, 3):
        obs, info = env.reset(options={"map_index": i})
        assert info["map_index"] == i
        np.testing.assert_array_equal(obs[0], maps.obstacles[i])
        assert obs[2][tuple(maps.starts[i])] == 1 and obs[1][tuple(maps.goals[i])] == 1
    seen = set()
    env.reset(seed=0)
    for _ in range(30):
        _, info = env.reset()
        assert 0 <= info["map_index"] < 6
        seen.add(info["map_index"])
    assert len(seen) > 1
    for bad in (6, -1, 1.0, True):
        with pytest.raises(ValueError):
            env.reset(options={"map_index": bad})
    with pytest.raises(ValueError):
        env.reset(options={"map": maps[0], "map_index": 0})
    with pytest.raises(ValueError, match="needs an env built with maps"):
        make(8).reset(options={"map_index": 0})
    with pytest.raises(ValueError):
        make(16, maps=maps)
    with pytest.raises(TypeError):
        make(8, maps=list(maps))


def test_generated_maps_follow_the_generator_invariants():
    env = make(16)
    env.reset(seed=0)
    for _ in range(20):
        obs, info = env.reset()
        m = env.grid_map
        assert m.start != m.goal and m.is_solvable()
        assert info["optimal_path_length"] == len(shortest_path(m)) - 1


# -- episode ends and rewards -------------------------------------------------------


def test_default_budget_truncation():
    env = make(8)
    m = open_map(8)  # (1, 1) -> (6, 6): five diagonal moves
    _, info = env.reset(options={"map": m})
    assert info["optimal_path_length"] == 5
    budget = 2 * (5 + 1)
    assert info["max_steps"] == budget
    for t in range(1, budget + 1):
        _, reward, terminated, truncated, info = env.step(0)  # N into the border: always blocked
        assert not terminated
        assert truncated == (t == budget)
    assert info["is_success"] is False


def test_fixed_max_steps_truncation():
    env = gym.make("GridNav-8x8-v1", max_steps=3)
    _, info = env.reset(seed=0, options={"map": open_map(8)})
    assert info["max_steps"] == 3
    results = [env.step(3)[3] for _ in range(3)]
    assert results == [False, False, True]


def test_termination_at_goal_with_goal_reward():
    env = make(8, goal_reward=2.5, step_penalty=0.1)
    m = open_map(8, start=(1, 1), goal=(3, 5))
    env.reset(options={"map": m})
    path = shortest_path(m)
    for k, (a, b) in enumerate(zip(path, path[1:])):
        obs, reward, terminated, truncated, info = env.step(action_towards(a, b))
        last = k == len(path) - 2
        assert terminated == last and not truncated
        assert reward == pytest.approx(2.5 if last else -0.1)
        assert info["blocked"] is False
    assert info["is_success"] is True and info["distance_to_goal"] == 0.0
    assert obs[2][m.goal] == 1


def test_blocked_move_penalty():
    env = make(8, step_penalty=0.01, blocked_penalty=0.05)
    obs0, _ = env.reset(options={"map": open_map(8)})
    obs, reward, terminated, truncated, info = env.step(5)  # NW from (1, 1)
    assert info["blocked"] is True
    assert reward == pytest.approx(-0.06)
    np.testing.assert_array_equal(obs, obs0)
    obs, reward, *_ , info = env.step(6)  # SE is free
    assert info["blocked"] is False and reward == pytest.approx(-0.01)


def test_potential_based_shaping():
    scale, gamma = 0.5, 0.9
    env = make(8, shaping_scale=scale, shaping_gamma=gamma, step_penalty=0.01, blocked_penalty=0.02)
    m = open_map(8, start=(1, 1), goal=(1, 3))
    d = distances_to_goal(m.obstacles, m.goal)
    env.reset(options={"map": m})
    # a move away from the goal
    _, reward, *_ = env.step(1)  # S to (2, 1)
    assert reward == pytest.approx(-0.01 + scale * (d[1, 1] - gamma * d[2, 1]))
    # a blocked move: potential of the same cell
    _, reward, *_ = env.step(3)  # W into the border
    assert reward == pytest.approx(-0.01 - 0.02 + scale * (d[2, 1] - gamma * d[2, 1]))
    # reach the goal: the potential at the goal is 0
    env.step(4)  # NE to (1, 2)
    _, reward, terminated, *_ = env.step(2)  # E to (1, 3)
    assert terminated
    assert reward == pytest.approx(1.0 + scale * (d[1, 2] - 0.0))


def test_shaping_stays_finite_when_the_goal_is_cut_off():
    env = make(8, shaping_scale=1.0)
    env.reset(options={"map": open_map(8, start=(1, 1), goal=(6, 6))})
    env.add_obstacles([(1, 2), (2, 1), (2, 2)])  # seal the start's corner
    assert math.isinf(env.episode_info()["distance_to_goal"])
    _, reward, terminated, truncated, _ = env.step(6)
    assert math.isfinite(reward)


def test_info_keys():
    env = make(8)
    m = open_map(8, start=(2, 1), goal=(5, 6))
    _, info = env.reset(options={"map": m})
    d = distances_to_goal(m.obstacles, m.goal)
    assert set(info) == {"optimal_path_length", "optimal_path_cost", "distance_to_goal", "max_steps",
                         "map_index", "is_success"}
    assert info["optimal_path_length"] == len(shortest_path(m)) - 1 == 5
    assert info["optimal_path_cost"] == pytest.approx(d[m.start])
    assert info["distance_to_goal"] == pytest.approx(d[m.start])
    assert info["max_steps"] == 12 and info["is_success"] is False
    _, _, _, _, info = env.step(2)
    assert set(info) >= {"optimal_path_length", "blocked", "is_success", "distance_to_goal"}
    assert info["distance_to_goal"] == pytest.approx(d[2, 2])
    assert info["optimal_path_cost"] == pytest.approx(d[m.start])


def test_step_argument_checks():
    env = make(8)
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset(seed=0)
    for bad in (8, -1, 2.5, "N", True, np.bool_(False), np.int32(8), np.array([3])):
        with pytest.raises(ValueError, match=r"action must be an int in 0\.\.7"):
            env.step(bad)
    # Plain ints take a fast path past Discrete.contains; numpy integers and 0-d arrays still go through it.
    for good in (3, np.int64(3), np.int8(0), np.array(7)):
        env.step(good)


# -- add_obstacles -------------------------------------------------------------------


def _snapshot(env):
    return env.grid_map, env.unwrapped._obs.copy(), env.episode_info()


def test_add_obstacles_refusals_change_nothing():
    env = make(8)
    m = open_map(8, start=(1, 1), goal=(6, 6))
    env.reset(options={"map": m})
    env.step(6)  # agent now at (2, 2); the start (1, 1) is free again
    assert env.agent == (2, 2)
    before_map, before_obs, before_info = _snapshot(env)
    refused = [
        [(1, 1)],  # start
        [(6, 6)],  # goal
        [(2, 2)],  # agent
        [(3, 3), (2, 2)],  # a valid cell then the agent
        [(3, 3), (8, 1)],  # a valid cell then outside
        [(-1, 3)],  # outside
        [(3, 3, 3)],  # not a pair
    ]
    for cells in refused:
        with pytest.raises(ValueError):
            env.add_obstacles(cells)
        after_map, after_obs, after_info = _snapshot(env)
        assert after_map is before_map
        np.testing.assert_array_equal(after_obs, before_obs)
        assert after_info == before_info
    assert not env.grid_map.obstacles[3, 3]


def test_add_obstacles_accepted_updates_observation_and_budget():
    env = make(8)
    m = open_map(8, start=(1, 1), goal=(6, 6))
    obs0, info0 = env.reset(options={"map": m})
    cells = [(2, 2), (3, 3), (4, 4)]
    obs = env.add_obstacles(cells)
    for c in cells:
        assert obs[0][c] == 1 and env.grid_map.obstacles[c]
    np.testing.assert_array_equal(obs[1:], obs0[1:])
    assert obs.sum() == obs0.sum() + 3
    info = env.episode_info()
    new_path = shortest_path(env.grid_map)
    assert info["optimal_path_length"] == len(new_path) - 1
    assert info["max_steps"] == 2 * len(new_path)
    assert info["optimal_path_cost"] > info0["optimal_path_cost"]
    # the next step sees the new obstacle
    obs, _, _, _, info = env.step(6)  # SE into (2, 2): now blocked
    assert info["blocked"] is True and obs[0][2, 2] == 1
    # adding an existing obstacle is allowed and changes nothing more
    again = env.add_obstacles([(2, 2)])
    np.testing.assert_array_equal(again, obs)


def test_add_obstacles_fixed_budget_stays():
    env = make(8, max_steps=9)
    env.reset(options={"map": open_map(8)})
    env.add_obstacles([(3, 3)])
    assert env.episode_info()["max_steps"] == 9


def test_add_obstacles_before_reset():
    with pytest.raises(RuntimeError):
        make(8).add_obstacles([(2, 2)])


# -- rendering -----------------------------------------------------------------------


@pytest.mark.parametrize("size, cell", [(8, 56), (16, 28), (28, 16)])
def test_render_rgb_array(size, cell):
    env = gym.make(f"GridNav-{size}x{size}-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (size * cell, size * cell, 3) and frame.dtype == np.uint8  # about 448 px a side
    r, c = env.unwrapped.agent
    np.testing.assert_array_equal(frame[r * cell + cell // 2, c * cell + cell // 2], AGENT)
    env.step(env.action_space.sample())
    assert env.render().shape == (size * cell, size * cell, 3)


def test_render_cell_size():
    env = make(8, render_mode="rgb_array", cell_size=3)
    env.reset(seed=0)
    assert env.render().shape == (24, 24, 3)


def test_render_human_draws_a_matplotlib_window_without_pygame():
    env = gym.make("GridNav-8x8-v1", render_mode="human")
    assert env.reset(seed=0)[0].shape == (3, 8, 8)  # reset and step draw the window themselves
    env.step(0)
    viewer = env.unwrapped._viewer
    assert viewer is not None and viewer.image.get_array().shape == (8 * 56, 8 * 56, 3)
    assert env.render() is None
    env.close()
    assert env.unwrapped._viewer is None


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("GridNav-8x8-v1", render_mode="rgb_array"), str(tmp_path / "videos"),
                      episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    env.close()
    assert list((tmp_path / "videos").glob("*.mp4"))


def test_render_ansi():
    env = make(8, render_mode="ansi")
    m = open_map(8, start=(2, 3), goal=(5, 6))
    env.reset(options={"map": m})
    text = env.render()
    lines = text.splitlines()
    assert len(lines) == 8 and all(len(line) == 8 for line in lines)
    assert lines[2][3] == "A" and lines[5][6] == "G"
    assert lines[0] == "#" * 8 and set(text) <= set("#.AG\n")


def test_render_none_warns():
    env = make(8)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert env.render() is None


# -- constructor arguments -------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"size": 10},
        {"size": 8, "render_mode": "rgb"},
        {"size": 8, "max_steps": 0},
        {"size": 8, "max_steps": -3},
        {"size": 8, "max_steps": True},
        {"size": 8, "shaping_scale": -1.0},
        {"size": 8, "shaping_gamma": 1.5},
        {"size": 8, "goal_reward": float("nan")},
        {"size": 8, "cell_size": 0},
        {"size": 8, "maps": generate_maps(2, size=16)},
    ],
    ids=lambda k: ",".join(f"{a}={b!r}"[:20] for a, b in k.items()),
)
def test_bad_constructor_arguments(kwargs):
    with pytest.raises(ValueError):
        GridNavEnv(**kwargs)


def test_bad_arguments_through_make():
    with pytest.raises(ValueError):
        gym.make("GridNav-8x8-v1", max_steps=0)


def test_package_docstring_example():
    env = gym.make("GridNav-8x8-v1")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 8, 8)
    assert gridnav_env.__version__
    labels = expert_actions(env.unwrapped.grid_map)
    assert labels[env.unwrapped.grid_map.start] in range(8)


def test_gridnav_env_imports_without_torch():
    # The world and the environments must serve users who never install torch.
    import subprocess
    import sys

    code = "import sys, gridnav_env, gridnav_env.vector, gridnav_env.rendering; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
