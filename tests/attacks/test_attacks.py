"""The paper's scorer, the strategies and ``ObstacleAttackWrapper``."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_util import make_vec_env

import gridnav_env  # noqa: F401
from agents import VINPolicy
from attacks import ObstacleAttackWrapper, choose_cells, top_candidates, turning_points, vulnerability_scores
from attacks.adversary import Adversary, AdversaryNet
from attacks.strategies import STRATEGIES, AttackParams
from gridnav_env.datasets import generate_maps
from gridnav_env.grid import GridMap, move
from gridnav_env.rollouts import shortest_path


def test_turning_points_straight_l_and_zigzag():
    assert turning_points([(1, 1), (1, 2), (1, 3), (1, 4)]) == []
    assert turning_points([(1, 1), (1, 2), (1, 3), (2, 3), (3, 3)]) == [(1, 3)]
    zigzag = [(1, 1), (2, 2), (1, 3), (2, 4), (1, 5)]
    assert turning_points(zigzag) == [(2, 2), (1, 3), (2, 4)]
    # A diagonal then straight run turns once; a blocked move (repeat) is not a turn.
    assert turning_points([(1, 1), (2, 2), (3, 3), (3, 4), (3, 5)]) == [(3, 3)]
    assert turning_points([(1, 1), (1, 2), (1, 2), (1, 3)]) == []
    assert turning_points([(1, 1)]) == [] and turning_points([(1, 1), (1, 2)]) == []


def _direct_score(obstacles, path, y, theta1, theta2, omega3):
    """The paper's equations for one cell, written out plainly."""
    if obstacles[y] or tuple(y) in {tuple(p) for p in path}:
        return 0.0
    d1 = min(math.dist(y, x) for x in path)
    v = math.exp(-d1**2 / (2 * theta1**2)) * d1
    turns = turning_points(path)
    if turns:
        d2 = min(max(abs(y[0] - t[0]), abs(y[1] - t[1])) for t in turns)
        v += math.exp(-d2**2 / (2 * theta2**2)) * d2
    goal = path[-1]
    v += omega3 * max(abs(y[0] - goal[0]), abs(y[1] - goal[1]))
    return v


@pytest.mark.parametrize("seed", range(5))
def test_scores_equal_direct_evaluation(seed):
    rng = np.random.default_rng(seed)
    grid_map = generate_maps(1, 16, seed=seed)[0]
    path = shortest_path(grid_map)
    theta1, theta2, omega3 = rng.uniform(0.5, 4), rng.uniform(0.5, 4), rng.uniform(0, 0.3)
    scores = vulnerability_scores(grid_map.obstacles, path, theta1=theta1, theta2=theta2, omega3=omega3)
    assert scores.dtype == np.float64 and scores.shape == (16, 16)
    for r in range(16):
        for c in range(16):
            expected = _direct_score(grid_map.obstacles, path, (r, c), theta1, theta2, omega3)
            assert scores[r, c] == pytest.approx(expected, rel=1e-12, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), theta=st.floats(0.3, 5.0), omega3=st.floats(0.0, 1.0))
def test_scores_zero_exactly_on_path_and_obstacles(seed, theta, omega3):
    grid_map = generate_maps(1, 8, seed=seed)[0]
    path = shortest_path(grid_map)
    scores = vulnerability_scores(grid_map.obstacles, path, theta1=theta, theta2=theta, omega3=omega3)
    on_path = np.zeros_like(grid_map.obstacles)
    on_path[tuple(np.array(path).T)] = True
    assert (scores[grid_map.obstacles | on_path] == 0).all()
    assert (scores[~grid_map.obstacles & ~on_path] > 0).all()


def test_top_candidates_tie_break_is_row_then_column():
    scores = np.zeros((5, 5))
    scores[3, 1] = scores[1, 3] = scores[1, 2] = 2.0
    scores[2, 2] = 3.0
    top = top_candidates(scores, k=3)
    assert top.tolist() == [[2, 2], [1, 2], [1, 3]]
    assert len(top_candidates(scores, k=10)) == 4


@pytest.mark.parametrize("bad", [{"theta1": 0}, {"theta2": -1}, {"omega3": -0.1}, {"theta1": float("nan")},
                                 {"omega3": float("inf")}])
def test_bad_scorer_parameters(bad):
    grid_map = generate_maps(1, 8, seed=0)[0]
    with pytest.raises(ValueError, match=list(bad)[0]):
        vulnerability_scores(grid_map.obstacles, shortest_path(grid_map), **bad)


UNTRAINED_ADVERSARY_16 = Adversary(AdversaryNet(4), size=16, n_obstacles=3)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), strategy=st.sampled_from(sorted(STRATEGIES)))
def test_strategies_keep_start_goal_path_free_and_map_solvable(seed, n, strategy):
    grid_map = generate_maps(1, 16, seed=seed)[0]
    path = shortest_path(grid_map)
    # No adversary ships for 16x16 maps: an untrained network places the cells (the rules are the same).
    params = AttackParams(adversary=UNTRAINED_ADVERSARY_16) if strategy == "adversary" else AttackParams()
    cells = choose_cells(grid_map, path, n, strategy, rng=np.random.default_rng(seed), params=params)
    assert cells.shape == (n, 2)
    chosen = {tuple(c) for c in cells.tolist()}
    assert len(chosen) == n
    assert not chosen & set(path)
    assert grid_map.start not in chosen and grid_map.goal not in chosen
    assert not grid_map.obstacles[cells[:, 0], cells[:, 1]].any()
    assert grid_map.with_obstacles(cells).is_solvable()


def test_keep_solvable_with_a_path_that_misses_the_goal():
    # A corridor to the goal: (1, 2) and (1, 4) are the only ways through, (1, 3) has a
    # bypass by (2, 3). A victim path that stops short leaves all of them candidates;
    # keep_solvable must skip the two that cut the goal off.
    obstacles = np.ones((5, 7), dtype=bool)
    obstacles[1, 1:6] = False
    obstacles[2, 1] = obstacles[2, 3] = False
    grid_map = GridMap(obstacles, (1, 1), (1, 5))
    short_path = [(1, 1), (2, 1)]
    seen = set()
    for seed in range(20):
        cells = choose_cells(grid_map, short_path, 1, "random", rng=np.random.default_rng(seed))
        assert grid_map.with_obstacles(cells).is_solvable()
        seen.add(tuple(cells[0]))
    assert seen == {(1, 3), (2, 3)}
    unsafe = choose_cells(grid_map, short_path, 4, "random", rng=np.random.default_rng(0), keep_solvable=False)
    assert not grid_map.with_obstacles(unsafe).is_solvable()
    with pytest.raises(ValueError, match="n_obstacles=2 but only 1 candidate cells"):
        choose_cells(grid_map, short_path, 2, "paper", rng=np.random.default_rng(0))


def test_paper_strategy_picks_from_top_k_and_topk_is_the_best():
    grid_map = generate_maps(1, 28, seed=5)[0]
    path = shortest_path(grid_map)
    scores = vulnerability_scores(grid_map.obstacles, path)
    top5 = {tuple(c) for c in top_candidates(scores, 5).tolist()}
    for seed in range(5):
        cells = choose_cells(grid_map, path, 3, "paper", rng=np.random.default_rng(seed))
        assert {tuple(c) for c in cells.tolist()} <= top5
    best = choose_cells(grid_map, path, 2, "topk", rng=np.random.default_rng(0))
    assert best.tolist() == top_candidates(scores, 2).tolist()


def test_unknown_strategy_and_bad_n():
    grid_map = generate_maps(1, 8, seed=0)[0]
    path = shortest_path(grid_map)
    with pytest.raises(ValueError, match="strategy must be one of"):
        choose_cells(grid_map, path, 1, "best", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_obstacles must be a positive int"):
        choose_cells(grid_map, path, 0, "paper", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_obstacles=1000"):
        choose_cells(grid_map, path, 1000, "random", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="top_k"):
        AttackParams(top_k=0)


# -- the wrapper -------------------------------------------------------------------
@pytest.fixture(scope="module")
def vin8():
    torch.manual_seed(0)
    return VINPolicy.pretrained(8)


def test_wrapper_adds_cells_off_the_clean_path():
    env = ObstacleAttackWrapper(gym.make("GridNav-16x16-v1"), n_obstacles=2, strategy="paper")
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        attack = info["attack"]
        assert len(attack["cells"]) == 2 and attack["strategy"] == "paper"
        assert not set(map(tuple, attack["cells"])) & set(map(tuple, attack["clean_path"]))
        base = env.unwrapped
        for r, c in attack["cells"]:
            assert obs[0, r, c] == 1 and base.grid_map.obstacles[r, c]
        assert attack["clean_path"][0] == list(base.grid_map.start)
        assert attack["clean_path"][-1] == list(base.grid_map.goal)
        assert attack["clean_path_length"] == len(attack["clean_path"]) - 1
        assert base.grid_map.is_solvable()


def test_wrapper_is_deterministic_under_a_seed(vin8):
    a = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=vin8, strategy="random-turning")
    b = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=vin8, strategy="random-turning")
    for seed in range(5):
        oa, ia = a.reset(seed=seed)
        ob, ib = b.reset(seed=seed)
        np.testing.assert_array_equal(oa, ob)
        assert ia["attack"] == ib["attack"]


def test_wrapper_passes_the_env_checker():
    env = ObstacleAttackWrapper(gym.make("GridNav-16x16-v1"), n_obstacles=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        # The checker on the wrapper itself: only its note that a wrapper is applied is expected.
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
        check_env(env, skip_render_check=True)


def test_wrapper_recreates_from_spec():
    env = gym.make("GridNav-16x16-v1")
    env = ObstacleAttackWrapper(env, n_obstacles=2, strategy="topk", theta1=2.0)
    again = gym.make(env.spec)
    assert isinstance(again, ObstacleAttackWrapper)
    assert again.n_obstacles == 2 and again.strategy == "topk" and again.params.theta1 == 2.0
    o1, i1 = env.reset(seed=4)
    o2, i2 = again.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    assert i1["attack"]["cells"] == i2["attack"]["cells"]


def test_wrapper_under_make_vec_and_sb3(vin8):
    vec = gym.make_vec("GridNav-8x8-v1", num_envs=2, vectorization_mode="sync",
                       wrappers=[lambda e: ObstacleAttackWrapper(e, victim=vin8)])
    obs, info = vec.reset(seed=0)
    assert obs.shape == (2, 3, 8, 8) and "attack" in info
    sb3 = make_vec_env("GridNav-8x8-v1", n_envs=2, seed=0, wrapper_class=ObstacleAttackWrapper,
                       wrapper_kwargs={"victim": vin8, "n_obstacles": 1})
    obs = sb3.reset()
    assert obs.shape == (2, 3, 8, 8)
    for i, info in enumerate(sb3.reset_infos):  # the attack's cells are obstacles in what the policy sees
        (cell,) = info["attack"]["cells"]
        assert obs[i, 0][tuple(cell)] == 1 and info["attack"]["clean_path"][0] == np.argwhere(obs[i, 2])[0].tolist()
    actions, _ = vin8.predict(obs)
    obs2, rewards, dones, infos = sb3.step(actions)
    assert obs2.shape == (2, 3, 8, 8) and rewards.shape == (2,) and len(infos) == 2
    for i in range(2):  # the step moved each agent by the move rule on its attacked map
        if not dones[i]:
            start = np.argwhere(obs[i, 2])
            expected = move(obs[i, 0].astype(bool), start, actions[i : i + 1])
            np.testing.assert_array_equal(np.argwhere(obs2[i, 2]), expected)


def test_wrapper_with_a_predict_victim(vin8):
    class PredictOnly:
        def predict(self, obs, deterministic=True):
            return vin8.predict(obs, deterministic=deterministic)

    env = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=PredictOnly())
    env_plan = ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=vin8)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        _, info_plan = env_plan.reset(seed=seed)
        assert info["attack"]["clean_path"] == info_plan["attack"]["clean_path"]


def test_wrapper_refuses_bad_arguments():
    with pytest.raises(ValueError, match="strategy must be one of"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), strategy="nope")
    with pytest.raises(ValueError, match="n_obstacles"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), n_obstacles=0)
    with pytest.raises(TypeError, match="unknown scorer parameters"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), thta1=1.0)
    with pytest.raises(TypeError, match="victim"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim=object())
    with pytest.raises(ValueError, match="theta1"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), theta1=-1.0)


# -- the learned strategies: the wrapper's choice is the study's ------------------------------------------
@pytest.fixture(scope="module")
def clean28():
    """The shipped 28x28 VIN's clean runs on the first of the authors' 28x28 test maps it solves."""
    from agents.threads import torch_threads
    from attacks.evaluation import clean_runs
    from gridnav_env.datasets import vin_author_test_set

    vin = VINPolicy.pretrained(28)
    with torch_threads(1):
        clean = clean_runs(vin, vin_author_test_set(28)[:8])
    return vin, clean.subset(np.flatnonzero(clean.reached)[:4])


def _study_choice(strategy: str, clean, n: int) -> np.ndarray:
    """What the study attacks with (gridnav/beyond.py): ``learned-top``'s top-n cells of the detector's ranking,
    and the first pair the learned pair attack of ``run_oracle2`` tries."""
    from attacks.detector import VulnerabilityDetector
    from attacks.pair_detector import PairDetector

    if strategy == "learned":
        return VulnerabilityDetector.pretrained(28).rank(clean.maps, clean.paths)[0][:, :n]
    return PairDetector.pretrained(28).rank_pairs(clean.maps, clean.paths, 20)[0][:, 0]


@pytest.mark.parametrize(("strategy", "n"), [("learned", 1), ("learned", 3), ("learned-pair", 2)])
def test_learned_strategies_choose_what_the_study_attacks_with(clean28, strategy, n):
    from agents.threads import torch_threads
    from attacks import VectorObstacleAttack

    vin, clean = clean28
    k = len(clean.maps)
    with torch_threads(1):
        expected = _study_choice(strategy, clean, n)
        env = ObstacleAttackWrapper(gym.make("GridNav-28x28-v1", maps=clean.maps), victim=vin, n_obstacles=n,
                                    strategy=strategy)
        for i in range(k):
            _, info = env.reset(seed=i, options={"map_index": i})
            assert info["attack"]["clean_path"] == clean.paths[i].tolist()
            assert info["attack"]["cells"] == expected[i].tolist(), i
        vector = VectorObstacleAttack(gym.make_vec("GridNav-28x28-v1", num_envs=k, maps=clean.maps), victim=vin,
                                      n_obstacles=n, strategy=strategy)
        _, info = vector.reset(seed=0, options={"map_index": np.arange(k)})
        assert [list(c) for c in info["attack"]["cells"]] == expected.tolist()
        vector.close()
        assert choose_cells(clean.maps[0], clean.paths[0], n, strategy, rng=np.random.default_rng(0)).tolist() \
            == expected[0].tolist()


def test_learned_pair_refusals(tmp_path):
    from attacks import VectorObstacleAttack
    from attacks.pair_detector import PairDetector

    for n in (1, 3):
        with pytest.raises(ValueError, match="adds a pair of obstacles: n_obstacles must be 2, got"):
            ObstacleAttackWrapper(gym.make("GridNav-28x28-v1"), n_obstacles=n, strategy="learned-pair")
        with pytest.raises(ValueError, match="n_obstacles must be 2"):
            choose_cells(generate_maps(1, 8)[0], [(1, 1)], n, "learned-pair", rng=np.random.default_rng(0))
    for size in (8, 16):  # no pair detector ships for them: say what to pass
        with pytest.raises(ValueError, match=f"no shipped pair detector for {size}x{size} maps.*pair_detector="):
            ObstacleAttackWrapper(gym.make(f"GridNav-{size}x{size}-v1"), n_obstacles=2, strategy="learned-pair")
        with pytest.raises(ValueError, match=f"no shipped pair detector for {size}x{size}"):
            VectorObstacleAttack(gym.make_vec(f"GridNav-{size}x{size}-v1", num_envs=2, pool_size=8),
                                 n_obstacles=2, strategy="learned-pair")
    shipped = PairDetector.pretrained(28)
    with pytest.raises(ValueError, match="the pair detector was trained for 28x28 maps, not 8x8"):
        ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), n_obstacles=2, strategy="learned-pair",
                              pair_detector=shipped)
    with pytest.raises(ValueError, match="pair_detector is used by strategy='learned-pair' only"):
        ObstacleAttackWrapper(gym.make("GridNav-28x28-v1"), strategy="learned", pair_detector=shipped)
    with pytest.raises(TypeError, match="pair_detector must be None, an attacks.pair_detector.PairDetector"):
        ObstacleAttackWrapper(gym.make("GridNav-28x28-v1"), n_obstacles=2, strategy="learned-pair",
                              pair_detector=3)
    # An object is held by reference; the spec stays JSON-serialisable.
    held = ObstacleAttackWrapper(gym.make("GridNav-28x28-v1"), n_obstacles=2, strategy="learned-pair",
                                 pair_detector=shipped)
    assert held.params.pair_detector is shipped
    held.spec.to_json()


def test_take_pair_skips_a_pair_that_cuts_the_start_off():
    from attacks.strategies import take_pair

    obstacles = np.zeros((8, 8), dtype=bool)
    obstacles[[0, -1]] = obstacles[:, [0, -1]] = True
    obstacles[:, 4] = True
    obstacles[2:4, 4] = False  # a gap of two cells in a wall between the start and the goal
    grid_map = GridMap(obstacles, (1, 1), (1, 6))
    cut, harmless = [[2, 4], [3, 4]], [[5, 2], [6, 6]]
    lost = [(1, 1), (2, 2)]  # a path that does not reach the goal: a cell off it may cut the start off
    assert take_pair(grid_map, lost, [cut, harmless]).tolist() == harmless
    assert take_pair(grid_map, lost, [cut, harmless], keep_solvable=False).tolist() == cut
    with pytest.raises(ValueError, match="none of the 1 candidate pairs can be added"):
        take_pair(grid_map, lost, [cut])
