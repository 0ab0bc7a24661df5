"""``GridNavVectorEnv`` and its SB3 adapter: equivalence with the single env, autoreset, API and arguments."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import gridnav_env
import gridnav_env.vector as vector_module
from gridnav_env import GridMap, GridNavEnv, GridNavVectorEnv, MapDataset, generate_maps
from gridnav_env.grid import with_border
from gridnav_env.planning import distances_to_goal, expert_actions
from gridnav_env.rollouts import optimal_steps

IDS = ["GridNav-8x8-v1", "GridNav-16x16-v1", "GridNav-28x28-v1"]


@pytest.fixture(scope="module")
def maps8():
    return generate_maps(40, 8, seed=3)


def open_map(start, goal=(6, 6), size: int = 8) -> GridMap:
    return GridMap.create(with_border(np.zeros((size, size), dtype=bool)), start, goal)


def sync_env(maps, num_envs, **kwargs) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: GridNavEnv(size=maps.size, maps=maps, **kwargs) for _ in range(num_envs)])


def run_both(native, sync, seed: int, steps: int, action_seed: int = 0):
    """Step both envs with the same random actions; yield the pairs of step results."""
    rng = np.random.default_rng(action_seed)
    yield native.reset(seed=seed), sync.reset(seed=seed)
    for _ in range(steps):
        actions = rng.integers(0, 8, size=native.num_envs)
        yield native.step(actions), sync.step(actions)


def assert_same_step(a, b):
    if len(a) == 2:  # reset
        (obs_a, info_a), (obs_b, info_b) = a, b
    else:
        obs_a, rew_a, term_a, trunc_a, info_a = a
        obs_b, rew_b, term_b, trunc_b, info_b = b
        np.testing.assert_array_equal(rew_a, rew_b)  # exact: same float arithmetic
        np.testing.assert_array_equal(term_a, term_b)
        np.testing.assert_array_equal(trunc_a, trunc_b)
    np.testing.assert_array_equal(obs_a, obs_b)
    for key in ("is_success", "optimal_path_length"):
        present = info_b[f"_{key}"]
        np.testing.assert_array_equal(info_a[f"_{key}"], present)
        np.testing.assert_array_equal(info_a[key][present], info_b[key][present])


# -- equivalence with SyncVectorEnv of GridNavEnv -----------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"shaping_scale": 0.5, "shaping_gamma": 0.9, "goal_reward": 2.0, "blocked_penalty": 0.1},
        {"max_steps": 5, "step_penalty": 0.0},
    ],
    ids=["default", "shaping", "max_steps"],
)
def test_trajectories_equal_sync_vector_env(maps8, kwargs, monkeypatch):
    # Draw ahead 3 indices at a time so that the 600 steps refill each sub-env's draws many times.
    monkeypatch.setattr(vector_module, "_DRAW_AHEAD", 3)
    native = GridNavVectorEnv(4, size=8, maps=maps8, **kwargs)
    sync = sync_env(maps8, 4, **kwargs)
    ended = {"terminated": 0, "truncated": 0}
    for a, b in run_both(native, sync, seed=11, steps=600):
        assert_same_step(a, b)
        if len(a) == 5:
            ended["terminated"] += int(a[2].sum())
            ended["truncated"] += int(a[3].sum())
    assert ended["terminated"] > 20 and ended["truncated"] > 20, ended


def test_trajectories_equal_on_author_maps_and_reseed():
    maps = gridnav_env.vin_author_test_set(16)[:50]
    native = gym.make_vec("GridNav-16x16-v1", num_envs=3, vectorization_mode="vector_entry_point", maps=maps)
    sync = gym.make_vec("GridNav-16x16-v1", num_envs=3, vectorization_mode="sync", maps=maps)
    for seed in (0, 5):  # a second seeded reset starts both over
        for a, b in run_both(native, sync, seed=seed, steps=150, action_seed=seed):
            assert_same_step(a, b)


def test_reset_mask_and_map_index_equal_sync(maps8):
    native = GridNavVectorEnv(3, size=8, maps=maps8)
    sync = sync_env(maps8, 3)
    assert_same_step(native.reset(seed=2), sync.reset(seed=2))
    assert_same_step(native.step(np.array([0, 1, 2])), sync.step(np.array([0, 1, 2])))
    mask = np.array([True, False, True])
    assert_same_step(native.reset(options={"reset_mask": mask.copy()}), sync.reset(options={"reset_mask": mask.copy()}))
    assert_same_step(native.reset(options={"map_index": 7}), sync.reset(options={"map_index": 7}))
    assert (native.map_indices == 7).all()


def test_pool_is_a_fixed_generated_dataset():
    envs = GridNavVectorEnv(2, size=8, pool_size=50, pool_seed=4)
    pool = generate_maps(50, 8, seed=4)
    np.testing.assert_array_equal(envs.maps.obstacles, pool.obstacles)
    np.testing.assert_array_equal(envs.tables.optimal_steps, optimal_steps(pool.obstacles, pool.starts, pool.goals))
    m = 17
    d = distances_to_goal(pool.obstacles[m], pool.goals[m])
    np.testing.assert_array_equal(envs.tables.distances[m].reshape(8, 8), d)
    # The same pool as GridNavEnv(maps=pool) under SyncVectorEnv.
    for a, b in run_both(envs, sync_env(pool, 2), seed=9, steps=100):
        assert_same_step(a, b)
    assert GridNavVectorEnv(2, size=8, pool_size=50, pool_seed=4).maps is envs.maps  # cached


def test_expert_actions_reach_the_goal_in_optimal_steps(maps8):
    envs = GridNavVectorEnv(len(maps8), size=8, maps=maps8)
    envs.reset(options={"map_index": np.arange(len(maps8))})
    labels = np.stack([expert_actions(m) for m in maps8])
    done = np.zeros(len(maps8), dtype=bool)
    steps = np.zeros(len(maps8), dtype=np.int64)
    while not done.all():
        cells = envs.agent_cells
        actions = np.maximum(labels[np.arange(len(maps8)), cells[:, 0], cells[:, 1]], 0)
        _, _, terminated, truncated, info = envs.step(actions)
        assert not truncated[~done].any()
        steps += ~done
        done |= terminated
    np.testing.assert_array_equal(steps, envs.tables.optimal_steps)


# -- autoreset -----------------------------------------------------------------------


def test_next_step_autoreset():
    # Open maps with the start on row 1: N (action 0) is always blocked, so every episode lasts max_steps.
    maps8 = MapDataset.from_maps([open_map((1, c)) for c in range(1, 6)])
    envs = GridNavVectorEnv(4, size=8, maps=maps8, max_steps=3)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    envs.reset(seed=0)
    for _ in range(2):
        obs, reward, terminated, truncated, _ = envs.step(np.zeros(4, dtype=np.int64))
        assert not (terminated | truncated).any()
        np.testing.assert_array_equal(reward, np.full(4, -0.01 - 0.01))
    obs, reward, terminated, truncated, _ = envs.step(np.zeros(4, dtype=np.int64))
    assert truncated.all() and not terminated.any()
    # The step after an episode's end ignores the action: two different actions give one result.
    twin = copy.deepcopy(envs)
    results = [e.step(np.full(4, a)) for e, a in ((envs, 0), (twin, 5))]
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in [results]:
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, np.zeros(4))
        np.testing.assert_array_equal(r2, np.zeros(4))
        assert not te1.any() and not tr1.any() and not te2.any() and not tr2.any()
    new_obs = results[0][0]
    for i, index in enumerate(envs.map_indices):
        grid_map = maps8[int(index)]
        np.testing.assert_array_equal(new_obs[i, 0], grid_map.obstacles)
        assert new_obs[i, 1][grid_map.goal] == 1 and new_obs[i, 1].sum() == 1
        assert new_obs[i, 2][grid_map.start] == 1 and new_obs[i, 2].sum() == 1


def test_terminal_step_returns_the_last_observation(maps8):
    envs = GridNavVectorEnv(1, size=8, maps=maps8)
    envs.reset(options={"map_index": 0})
    labels = expert_actions(maps8[0])
    while True:
        r, c = envs.agent_cells[0]
        obs, reward, terminated, truncated, info = envs.step(np.array([labels[r, c]]))
        if terminated[0]:
            break
    assert obs[0, 2][maps8[0].goal] == 1 and info["is_success"][0] and reward[0] == envs.goal_reward


# -- API --------------------------------------------------------------------------


@pytest.mark.parametrize("env_id,size", list(zip(IDS, (8, 16, 28))))
def test_make_vec_vector_entry_point(env_id, size):
    envs = gym.make_vec(env_id, num_envs=5, vectorization_mode="vector_entry_point", pool_size=16)
    assert isinstance(envs, GridNavVectorEnv) and envs.size == size
    assert envs.single_observation_space == spaces.Box(0, 1, (3, size, size), np.uint8)
    assert envs.single_action_space == spaces.Discrete(8)
    assert envs.observation_space == spaces.Box(0, 1, (5, 3, size, size), np.uint8)
    assert envs.action_space == spaces.MultiDiscrete([8] * 5)
    assert envs.single_observation_space == gym.make(env_id).observation_space
    obs, info = envs.reset(seed=0)
    assert obs.dtype == np.uint8 and obs in envs.observation_space
    envs.action_space.seed(0)
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert obs.shape == (5, 3, size, size) and obs.dtype == np.uint8 and obs in envs.observation_space
    assert reward.shape == (5,) and reward.dtype == np.float64
    assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_ and terminated.shape == (5,)
    assert info["is_success"].dtype == np.bool_ and info["optimal_path_length"].dtype == np.int64
    assert info["_is_success"].all() and info["_optimal_path_length"].all()
    assert (obs[:, 1].reshape(5, -1).sum(axis=1) == 1).all() and (obs[:, 2].reshape(5, -1).sum(axis=1) == 1).all()
    assert envs.spec is not None and envs.spec.id == env_id
    envs.close()


def test_make_vec_defaults_to_vector_entry_point_and_default_pool():
    envs = gym.make_vec("GridNav-8x8-v1", num_envs=2)
    assert isinstance(envs, GridNavVectorEnv)
    assert len(envs.maps) == vector_module.DEFAULT_POOL_SIZE == 4096 and envs.pool_seed == 0


def test_returned_observations_are_not_mutated(maps8):
    envs = GridNavVectorEnv(2, size=8, maps=maps8)
    first, _ = envs.reset(seed=0)
    kept = first.copy()
    for _ in range(20):
        envs.step(np.array([1, 2]))
    np.testing.assert_array_equal(first, kept)
    shared = GridNavVectorEnv(2, size=8, maps=maps8, copy=False)
    buf, _ = shared.reset(seed=0)
    assert shared.step(np.array([1, 2]))[0] is buf  # copy=False returns the env's own buffer


def test_seeded_runs_repeat(maps8):
    runs = []
    for _ in range(2):
        envs = GridNavVectorEnv(3, size=8, maps=maps8)
        envs.reset(seed=123)
        runs.append([envs.step(np.full(3, t % 8))[0] for t in range(40)])
    np.testing.assert_array_equal(np.stack(runs[0]), np.stack(runs[1]))


def test_render(maps8):
    envs = GridNavVectorEnv(2, size=8, maps=maps8, render_mode="ansi")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and all(f.count("A") == 1 for f in frames)
    rgb = GridNavVectorEnv(2, size=8, maps=maps8, render_mode="rgb_array", cell_size=4)
    rgb.reset(seed=0)
    assert [f.shape for f in rgb.render()] == [(32, 32, 3)] * 2


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_envs": 0}, {"num_envs": -2}, {"num_envs": 1.5}, {"num_envs": True},
        {"num_envs": 2, "size": 7}, {"num_envs": 2, "max_steps": 0}, {"num_envs": 2, "shaping_gamma": 1.5},
        {"num_envs": 2, "shaping_scale": -1.0}, {"num_envs": 2, "render_mode": "human"},
        {"num_envs": 2, "pool_size": 0}, {"num_envs": 2, "pool_size": 2.0}, {"num_envs": 2, "pool_seed": -1},
    ],
)
def test_bad_arguments_raise_value_error(kwargs):
    kwargs.setdefault("size", 8)
    with pytest.raises(ValueError):
        GridNavVectorEnv(**kwargs)


def test_bad_maps_and_calls_raise(maps8):
    with pytest.raises(ValueError, match="pool_size applies only without maps"):
        GridNavVectorEnv(2, size=8, maps=maps8, pool_size=10)
    with pytest.raises(ValueError, match="maps are 8x8"):
        GridNavVectorEnv(2, size=16, maps=maps8)
    envs = GridNavVectorEnv(3, size=8, maps=maps8)
    with pytest.raises(RuntimeError, match="reset"):
        envs.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="first reset"):
        envs.reset(options={"reset_mask": np.array([True, False, False])})
    envs.reset(seed=0)
    for bad in (np.array([0, 1]), np.array([0, 1, 8]), np.array([0, -1, 2]), np.array([0.0, 1.0, 2.0]),
                np.array([0, 1, 2], dtype=np.uint64) + np.uint64(2**63)):
        with pytest.raises(ValueError, match="actions"):
            envs.step(bad)
    for options in ({"reset_mask": np.array([1, 0, 1])}, {"reset_mask": np.zeros(3, dtype=bool)},
                    {"map_index": 40}, {"map_index": np.array([0, 1])}, {"map_index": 1.0}, {"start": 1}):
        with pytest.raises(ValueError):
            envs.reset(options=options)
    for seed in ([1, 2], 1.5, "0"):
        with pytest.raises(ValueError, match="seed"):
            envs.reset(seed=seed)


def test_failed_reset_changes_nothing(maps8):
    envs, twin = GridNavVectorEnv(3, size=8, maps=maps8), GridNavVectorEnv(3, size=8, maps=maps8)
    for e in (envs, twin):
        e.reset(seed=0)
    with pytest.raises(ValueError):
        envs.reset(seed=99, options={"map_index": 99})
    actions = np.array([1, 4, 6])
    for _ in range(30):
        np.testing.assert_array_equal(envs.step(actions)[0], twin.step(actions)[0])


# -- the SB3 adapter ----------------------------------------------------------------


def test_sb3_adapter_equals_dummy_vec_env(maps8):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.vec_env import GridNavSB3VecEnv

    ours = GridNavSB3VecEnv(GridNavVectorEnv(3, size=8, maps=maps8))
    theirs = DummyVecEnv([lambda: GridNavEnv(size=8, maps=maps8) for _ in range(3)])
    for venv in (ours, theirs):
        venv.seed(21)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(1)
    dones = 0
    for _ in range(200):
        actions = rng.integers(0, 8, size=3)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(actions), theirs.step(actions)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        assert r1.dtype == r2.dtype == np.float32
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2):
            assert a["is_success"] == b["is_success"]
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
        dones += int(d1.sum())
    assert dones > 10
    assert ours.get_attr("size") == [8, 8, 8] and ours.env_is_wrapped(gym.Wrapper) == [False] * 3
    assert ours.env_method("__repr__", indices=[0]) == [repr(ours.venv)]
    ours.set_attr("copy", True)
    with pytest.raises(ValueError, match="set_attr"):
        ours.set_attr("copy", True, indices=[1])


def test_sb3_vec_monitor_and_ppo_learn():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.vec_env import GridNavSB3VecEnv

    venv = VecMonitor(GridNavSB3VecEnv.make("GridNav-8x8-v1", num_envs=4, pool_size=64))
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256
    assert len(model.ep_info_buffer) > 0 and {"r", "l"} <= set(model.ep_info_buffer[0])
    venv.close()


def test_pickle_round_trip(maps8):
    import pickle

    envs = GridNavVectorEnv(3, size=8, maps=maps8)
    envs.reset(seed=4)
    clone = pickle.loads(pickle.dumps(envs))
    actions = np.array([2, 6, 4])
    for _ in range(30):
        np.testing.assert_array_equal(envs.step(actions)[0], clone.step(actions)[0])
