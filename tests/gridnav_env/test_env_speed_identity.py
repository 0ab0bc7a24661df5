"""The fast reset changes nothing observable: the map stream of a seed, pinned, and the kernels against numpy/scipy.

``GridNavEnv.reset`` draws its maps and plans on them through the compiled
loops of :mod:`gridnav_env.kernels` when numba is installed, and through
numpy and scipy otherwise. The digests below were recorded with the numpy and
scipy code alone, before the kernels existed; both paths must still give
them: the same maps, starts, goals, budgets and ``info`` after
``reset(seed=s)`` and every further reset, the same generator state after
them, the same distance maps (and so the same shaped rewards and
``distance_to_goal`` at every step), and the same ``generate_maps`` datasets
(which the vector env's pool is drawn from).
"""

from __future__ import annotations

import hashlib
import math

import gymnasium as gym
import numpy as np
import pytest
from scipy import ndimage

from gridnav_env import generate_maps, kernels  # importing gridnav_env registers the environments
from gridnav_env.datasets import map_ids
from gridnav_env.generation import _paint_with_masks, sample_start, settings_for
from gridnav_env.grid import ACTION_COSTS, ACTIONS, EIGHT_CONNECTED, with_border
from gridnav_env.planning import distances_to_goal, distances_to_goal_batch, steps_of_cost

SEEDS = (0, 1, 12345)
SIZES = (8, 16, 28)
RESETS = 50
STEPS = 3000

#: ``size/seed``: digests of 50 resets (observations, start and goal, ``info``, the generator's final state),
#: of the distance maps of those 50 maps, and of 3,000 random steps with shaping (observations, rewards, episode
#: ends, ``info``, the resets between episodes). Recorded from the numpy and scipy code before the kernels.
STREAM_DIGESTS = {
    "8/0": ("a7ea3154d441f871ad3d89a70eb8d7c5", "946bd93645274b2f532e48774fea0487", "aa1c0f864c82711ea4262c47548fb497"),
    "8/1": ("40174f8d8cc3e0a311ac14e3545ab86f", "e2f09f66f37f44517a8f80aefb09c1b1", "1ac6cb52570fd0f1c3dd4336bfa9621f"),
    "8/12345": ("cd8574ed925b512cb812e6d629a4f0c4", "48812533b8491b9bacf27b53ec699ac6",
                "8f33d032a619990e6486e6a2fbbdd8e6"),
    "16/0": ("7b95bc5708510218529c3f03bdd3d845", "a81554ad3ab5b585d494807081779ca1",
             "b6b449c6f7a7df5d1ad3e58d35643b15"),
    "16/1": ("76f4ba682db17d654724c069360419bc", "72cbecc2820eb7a3fe8f049a8e92f5c8",
             "2e69a1a6dfa165ac590215bc008dadfa"),
    "16/12345": ("c956a45ae868a60c57fd8f441cdaf362", "7a11061fbfe4bd25b78496a54264d2e7",
                 "f8d1592d5c061a7bb18c1595eb56270b"),
    "28/0": ("1414b68c36efdff8296423af402615fd", "19e082d840da4e13fe8238e234cff66c",
             "710d4fbc673d3acb3423c37b2bd55c88"),
    "28/1": ("fdd3d7ce4caf541660f76afbd0f7115a", "1d801b5872fdd88f440122a19c5143d3",
             "0a98a2643015e22415da76c1d388490f"),
    "28/12345": ("54ca51612f0145c3f307611eb7393759", "df4e7d7243ad2d8c70632760c3ac908b",
                 "9d615c86afaea69c904a559acfd9e21b"),
}

#: ``generate_maps(200, size, seed=7, version=0)``: digests of its map ids and of ``distances_to_goal_batch`` on it.
DATASET_DIGESTS = {
    8: ("9a8f8d35dd906aa04a50c012597c1b0a", "f61644a53678b6050906acbda69ac15e"),
    16: ("4a5fe8b6895f2de6f5f768315e3dc944", "4de3d624568ffffb363bbf1cf8f67ac5"),
    28: ("7341d6ec5495a8db2d3bad7d286618cc", "f9443c3a9ef7b6b3f3414206cba79b07"),
}

#: The same for generator version 1 (the default), recorded from the numpy and scipy code.
DATASET_DIGESTS_V1 = {
    8: ("23bc804875b907f5574c1c755b61577d", "88af9ebda2c3ec086399ee94837f2319"),
    16: ("21ab01903f193046b199e8db67f72885", "c9bbada6c4523cfb19b35c24f6b456d5"),
    28: ("5ce9a2d09eb98b69baeb283654dfd460", "90ddb790e32b187678d11c59b44a6c81"),
}


@pytest.fixture(params=["numba", "numpy"])
def backend(request, monkeypatch):
    """Run a test with the kernels, or with numpy and scipy alone (the kernels then raise if called)."""
    if request.param == "numba":
        if not kernels.NUMBA_AVAILABLE:
            pytest.skip("numba is not installed")
        monkeypatch.setattr(kernels, "USE_NUMBA", True)
    else:
        monkeypatch.setattr(kernels, "USE_NUMBA", False)

        def refuse(*args, **kwargs):
            raise AssertionError("a kernel was called with USE_NUMBA = False")

        for name in ("paint_obstacles", "component_cells", "dijkstra_grid", "dijkstra_grids"):
            monkeypatch.setattr(kernels, name, refuse)
    return request.param


def _info_bytes(info: dict) -> bytes:
    return repr(sorted((k, repr(v)) for k, v in info.items())).encode()


def reset_digests(size: int, seed: int) -> tuple[str, str]:
    """Digests of ``RESETS`` resets from ``reset(seed=seed)``, and of their maps' distances."""
    env = gym.make(f"GridNav-{size}x{size}-v0")
    stream, dist = hashlib.sha256(), hashlib.sha256()
    for i in range(RESETS):
        obs, info = env.reset(seed=seed if i == 0 else None)
        m = env.unwrapped.grid_map
        stream.update(obs.tobytes())
        stream.update(repr((m.start, m.goal)).encode())
        stream.update(_info_bytes(info))
        dist.update(distances_to_goal(m.obstacles, m.goal).tobytes())
    stream.update(repr(env.unwrapped.np_random.bit_generator.state).encode())
    env.close()
    return stream.hexdigest()[:32], dist.hexdigest()[:32]


def step_digest(size: int, seed: int) -> str:
    """Digest of ``STEPS`` random steps with a shaped reward (so every distance on the way counts), resets included."""
    env = gym.make(f"GridNav-{size}x{size}-v0", shaping_scale=0.5)
    rng = np.random.default_rng(1234 + seed)
    h = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    h.update(obs.tobytes())
    h.update(_info_bytes(info))
    for a in rng.integers(0, 8, size=STEPS):
        obs, reward, terminated, truncated, info = env.step(int(a))
        h.update(obs.tobytes())
        h.update(repr((reward, terminated, truncated)).encode())
        h.update(_info_bytes(info))
        if terminated or truncated:
            obs, info = env.reset()
            h.update(obs.tobytes())
            h.update(_info_bytes(info))
    env.close()
    return h.hexdigest()[:32]


# -- the pinned streams ----------------------------------------------------------


@pytest.mark.parametrize("size", SIZES)
def test_reset_stream_is_the_recorded_one(backend, size):
    for seed in SEEDS:
        resets, dist, _ = STREAM_DIGESTS[f"{size}/{seed}"]
        assert reset_digests(size, seed) == (resets, dist), f"{size}x{size}, seed {seed}"


@pytest.mark.parametrize("size", SIZES)
def test_step_stream_is_the_recorded_one(backend, size):
    for seed in SEEDS:
        assert step_digest(size, seed) == STREAM_DIGESTS[f"{size}/{seed}"][2], f"{size}x{size}, seed {seed}"


def dataset_digests(size: int, version: int) -> tuple[str, str]:
    maps = generate_maps(200, size, seed=7, version=version)
    ids = hashlib.sha256(map_ids(maps).tobytes()).hexdigest()[:32]
    dist = hashlib.sha256(distances_to_goal_batch(maps.obstacles, maps.goals).tobytes()).hexdigest()[:32]
    return ids, dist


@pytest.mark.parametrize("size", SIZES)
def test_generated_datasets_are_the_recorded_ones(backend, size):
    assert dataset_digests(size, 0) == DATASET_DIGESTS[size]


@pytest.mark.parametrize("size", SIZES)
def test_version_1_datasets_are_the_recorded_ones(backend, size):
    assert dataset_digests(size, 1) == DATASET_DIGESTS_V1[size]


# -- the kernels against numpy and scipy, on inputs the generator never makes ----------------------


needs_numba = pytest.mark.skipif(not kernels.NUMBA_AVAILABLE, reason="numba is not installed")


def test_kernel_move_table_is_the_grid_one():
    assert np.array_equal(np.stack([kernels.MOVE_ROWS, kernels.MOVE_COLS], axis=1), ACTIONS)
    assert np.array_equal(np.array(kernels.MOVE_COSTS), ACTION_COSTS)
    # dijkstra_grid files actions 0-3 in the queue of straight moves, 4-7 in that of diagonal ones.
    assert kernels.MOVE_COSTS[:4] == (1.0,) * 4 and kernels.MOVE_COSTS[4:] == (math.sqrt(2.0),) * 4


@needs_numba
def test_paint_obstacles_matches_the_numpy_masks():
    rng = np.random.default_rng(0)
    for trial in range(600):
        n = int(rng.choice([3, 5, 8, 16, 28]))
        count = int(rng.integers(1, 30))
        is_circle = rng.random(count) < 0.5
        anchor = rng.integers(0, n, size=(count, 2))
        extent = rng.integers(0, 5, size=(count, 2))
        extra, circle_extra, keep_empty = (int(v) for v in rng.integers(0, 2, size=3))
        goal = (int(rng.integers(0, n)), int(rng.integers(0, n)))
        expected = _paint_with_masks(n, is_circle, anchor, extent, extra, circle_extra, keep_empty, goal)
        out = np.empty((n, n), dtype=bool)
        kept = kernels.paint_obstacles(is_circle, anchor, extent, extra, circle_extra, keep_empty, goal[0], goal[1],
                                       out)
        assert kept == (expected is not None), trial
        if kept:
            np.testing.assert_array_equal(out, expected, err_msg=f"trial {trial}")


def _random_obstacles(rng: np.random.Generator, border: bool) -> np.ndarray:
    h, w = int(rng.integers(3, 20)), int(rng.integers(3, 20))
    obstacles = rng.random((h, w)) < rng.uniform(0.0, 0.6)
    return with_border(obstacles) if border else obstacles


@needs_numba
@pytest.mark.parametrize("border", [True, False])
def test_component_cells_match_ndimage_label(border):
    rng = np.random.default_rng(1)
    for trial in range(300):
        obstacles = _random_obstacles(rng, border)
        free = np.argwhere(~obstacles)
        if len(free) == 0:
            continue
        goal = tuple(int(v) for v in free[rng.integers(len(free))])
        labels, _ = ndimage.label(~obstacles, structure=EIGHT_CONNECTED)
        expected = np.argwhere(labels == labels[goal])
        expected = expected[(expected[:, 0] != goal[0]) | (expected[:, 1] != goal[1])]
        cells = np.empty((obstacles.size, 2), dtype=np.int64)
        count = kernels.component_cells(obstacles, goal[0], goal[1], cells)
        np.testing.assert_array_equal(cells[:count], expected, err_msg=f"trial {trial}")


@needs_numba
@pytest.mark.parametrize("border", [True, False])
def test_dijkstra_kernel_equals_scipy_bit_for_bit(border, monkeypatch):
    rng = np.random.default_rng(2)
    for trial in range(300):
        obstacles = _random_obstacles(rng, border)
        h, w = obstacles.shape
        goal = (int(rng.integers(0, h)), int(rng.integers(0, w)))  # on an obstacle or the border too
        monkeypatch.setattr(kernels, "USE_NUMBA", False)
        expected = distances_to_goal(obstacles, goal)
        monkeypatch.setattr(kernels, "USE_NUMBA", True)
        got = distances_to_goal(obstacles, goal)
        assert got.tobytes() == expected.tobytes(), f"trial {trial}: {obstacles.shape}, goal {goal}"


@needs_numba
def test_batched_dijkstra_kernel_equals_scipy_bit_for_bit(monkeypatch):
    rng = np.random.default_rng(3)
    obstacles = rng.random((70, 12, 9)) < 0.3  # more maps than one scipy chunk, no borders
    goals = np.stack([rng.integers(0, 12, 70), rng.integers(0, 9, 70)], axis=1)
    monkeypatch.setattr(kernels, "USE_NUMBA", False)
    expected = distances_to_goal_batch(obstacles, goals)
    monkeypatch.setattr(kernels, "USE_NUMBA", True)
    assert distances_to_goal_batch(obstacles, goals).tobytes() == expected.tobytes()
    # Non-contiguous and read-only inputs give the same too.
    view = np.asfortranarray(obstacles)
    view.setflags(write=False)
    assert distances_to_goal_batch(view, goals).tobytes() == expected.tobytes()


def test_sample_start_on_a_goal_that_is_an_obstacle_keeps_the_label_reading(backend):
    # ndimage's label 0 (obstacles) is then the goal's "component"; the kernel is bypassed for such a goal.
    obstacles = with_border(np.zeros((6, 6), dtype=bool))
    obstacles[2, 2] = True
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    start = sample_start(rng_a, obstacles, (2, 2))
    labels, _ = ndimage.label(~obstacles, structure=EIGHT_CONNECTED)
    candidates = np.argwhere(labels == 0)
    candidates = candidates[(candidates[:, 0] != 2) | (candidates[:, 1] != 2)]
    assert start == tuple(int(v) for v in candidates[rng_b.integers(len(candidates))])


def test_distances_reject_a_goal_outside_the_grid(backend):
    obstacles = with_border(np.zeros((8, 8), dtype=bool))
    for goal in ((-1, 3), (8, 3), (3, 8), (3, -2)):
        with pytest.raises(ValueError, match="goal"):
            distances_to_goal(obstacles, goal)
        with pytest.raises(ValueError, match="goals must lie inside the 8x8 grid"):
            distances_to_goal_batch(obstacles[None], np.array([goal]))
    with pytest.raises(ValueError, match="goal"):
        distances_to_goal(obstacles, (1, 2, 3))


def test_steps_of_one_cost_equals_the_array_form():
    rng = np.random.default_rng(4)
    a, b = rng.integers(0, 60, 2000), rng.integers(0, 60, 2000)
    costs = np.concatenate([
        a + b * math.sqrt(2.0),  # exact decompositions, summed in one order
        np.cumsum(rng.choice([1.0, math.sqrt(2.0)], size=300)),  # summed step by step, as Dijkstra does
        rng.uniform(-3.0, 80.0, 300),  # no decomposition
        [0.0, -0.0, 1e-7, -1e-7, np.inf, -np.inf, np.nan],
    ])
    array_form = steps_of_cost(costs)
    for cost, expected in zip(costs.tolist(), array_form.tolist()):
        one = steps_of_cost(cost)
        assert one.shape == () and one.dtype == np.int64
        assert int(one) == expected, cost
    assert int(steps_of_cost(np.float64(3 + 2 * math.sqrt(2.0)))) == 5


def test_generator_settings_are_unchanged():
    # The pinned digests hold for these settings; a change of settings is a change of the stream.
    assert [settings_for(s, 0).to_dict() for s in SIZES] == [
        {"size": 8, "max_obstacles": 30, "max_obstacle_size": 0, "inclusive_rectangles": False},
        {"size": 16, "max_obstacles": 40, "max_obstacle_size": 1, "inclusive_rectangles": False},
        {"size": 28, "max_obstacles": 50, "max_obstacle_size": 2, "inclusive_rectangles": True},
    ]
    v1 = {"inclusive_rectangles": False, "version": 1, "wide_circles": True, "redraw_unreachable_start": True,
          "keep_empty_obstacles": True}
    assert [settings_for(s).to_dict() for s in SIZES] == [
        {"size": 8, "max_obstacles": 30, "max_obstacle_size": 0, **v1},
        {"size": 16, "max_obstacles": 40, "max_obstacle_size": 1, **v1},
        {"size": 28, "max_obstacles": 50, "max_obstacle_size": 2, **v1},
    ]
