"""The one definition of the move rule and its fast forms.

``Planner`` and the batched ``predict`` engine; the protocol.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import VINPolicy
from gridnav.studies.protocol import MapProtocol
from gridnav_env import GridNavVectorEnv, vin_author_test_set
from gridnav_env.datasets import MapDataset, generate_maps
from gridnav_env.grid import ACTIONS, GridMap, move, move_one, with_border
from gridnav_env.planners import Planner, PredictPlanner, as_planner, budgets_for
from gridnav_env.vector import MapTables


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), size=st.sampled_from([8, 16]))
def test_move_one_is_move_on_every_cell_and_action(seed, size):
    rng = np.random.default_rng(seed)
    obstacles = with_border(rng.random((size, size)) < 0.3)
    cells = np.argwhere(np.ones((size, size), bool))
    for a in range(len(ACTIONS)):
        batched = move(obstacles, cells, np.full(len(cells), a))
        for cell, expected in zip(cells, batched):
            got, blocked = move_one(obstacles, (int(cell[0]), int(cell[1])), a)
            assert got == tuple(expected) and blocked == (got == tuple(cell))


def test_vector_env_steps_by_the_move_rule():
    """The native env's flat-index step (its fast form of the rule) against :func:`move`, on 64 maps for 40 steps."""
    maps = generate_maps(64, 16, seed=3)
    envs = GridNavVectorEnv(64, size=16, maps=maps, max_steps=1_000)
    envs.reset(options={"map_index": np.arange(64)})
    rng = np.random.default_rng(0)
    pos = maps.starts.copy()
    done = np.zeros(64, bool)
    for _ in range(40):
        actions = rng.integers(0, 8, 64)
        _, _, terminated, _, _ = envs.step(actions)
        expected = np.stack([move(maps.obstacles[i], pos[i : i + 1], actions[i : i + 1])[0] for i in range(64)])
        live = ~done
        np.testing.assert_array_equal(envs.agent_cells[live], expected[live])
        pos = np.where(live[:, None], expected, pos)
        done |= terminated


def test_vin_is_a_planner_and_its_predict_rollout_equals_its_plan():
    """The batched predict engine over the VIN's own predict gives exactly the VIN's one-VI-pass rollouts."""
    vin = VINPolicy.pretrained(28)
    assert isinstance(vin, Planner) and as_planner(vin) is vin
    maps = vin_author_test_set(28)[:150]
    planned = vin.plan_arrays(maps)
    stepped = PredictPlanner(vin, size=28).plan_arrays(maps)
    for a, b in zip(planned, stepped):
        np.testing.assert_array_equal(a, b)


def test_as_planner_adapts_any_predict_and_names_what_is_wrong():
    class North:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(len(observation), dtype=np.int64), None

    planner = as_planner(North(), size=8)
    assert isinstance(planner, PredictPlanner) and planner.size == 8
    trajectory, steps, reached = planner.plan_arrays(generate_maps(5, 8, seed=0), max_steps=3)
    assert trajectory.shape == (5, 4, 2) and (steps == 3).all()
    with pytest.raises(ValueError, match="size is needed"):
        as_planner(North())
    with pytest.raises(TypeError, match="victim must be a Planner"):
        as_planner(object())
    with pytest.raises(ValueError, match="not size=8"):
        as_planner(VINPolicy.pretrained(16), size=8)
    with pytest.raises(ValueError, match="maps are 16x16"):
        planner.plan_arrays(generate_maps(2, 16))


def test_budgets_are_the_environments_unless_given():
    maps = generate_maps(4, 8, seed=1)
    default = budgets_for(maps, None)
    tables = MapTables.from_dataset(maps)
    np.testing.assert_array_equal(default, 2 * (tables.optimal_steps + 1))
    np.testing.assert_array_equal(budgets_for(maps, 7), [7, 7, 7, 7])
    np.testing.assert_array_equal(budgets_for(maps, np.array([1, 2, 3, 4])), [1, 2, 3, 4])
    for bad in (-1, 2.5, np.array([1, 2])):
        with pytest.raises(ValueError, match="max_steps"):
            budgets_for(maps, bad)


def test_a_cut_off_map_can_be_played_with_a_fixed_budget():
    obstacles = with_border(np.zeros((8, 8), bool))
    obstacles[:, 4] = True  # a wall: the goal cannot be reached
    grid_map = GridMap.create(obstacles, (2, 2), (2, 6), check_reachable=False)
    maps = MapDataset.from_maps([grid_map])
    with pytest.raises(ValueError, match="cannot be reached"):
        GridNavVectorEnv(1, size=8, maps=maps)
    trajectory, steps, reached = VINPolicy.pretrained(8).plan_arrays(maps, max_steps=5)
    stepped = PredictPlanner(VINPolicy.pretrained(8), size=8).plan_arrays(maps, max_steps=5)
    assert not reached[0] and steps[0] == 5
    np.testing.assert_array_equal(trajectory, stepped[0])


def test_protocol_slices_one_seeded_set():
    protocol = MapProtocol(size=8, total=300, train=200, test=50)
    every = generate_maps(300, 8, seed=0)
    held = protocol.held_out_maps(30)
    np.testing.assert_array_equal(held.obstacles, every.obstacles[200:230])
    np.testing.assert_array_equal(protocol.train_maps(20).starts, every.starts[:20])
    assert held.metadata["slice"] == [200, 230] and protocol.held_out_count == 100
    assert protocol.describe_held_out(30) == "generate_maps(300, 8, 0, version=1)[200:230]"
    v0 = MapProtocol(size=8, total=300, train=200, test=50, version=0)
    every_v0 = generate_maps(300, 8, seed=0, version=0)
    np.testing.assert_array_equal(v0.held_out_maps(30).obstacles, every_v0.obstacles[200:230])
    assert len(protocol.vin_validation_maps()) == 1_000
    with pytest.raises(ValueError, match="at most 100"):
        protocol.held_out_maps(101)
    with pytest.raises(ValueError, match="at most 200"):
        protocol.train_maps(201)
    with pytest.raises(ValueError, match="train .* must be below total"):
        MapProtocol(total=100, train=100)
    with pytest.raises(ValueError, match="size must be one of"):
        MapProtocol(size=12)
