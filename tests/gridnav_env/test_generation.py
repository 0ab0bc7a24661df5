"""The authors' map generator: densities, invariants, determinism, arguments."""

from __future__ import annotations

import numpy as np
import pytest

from gridnav_env import AUTHOR_SETTINGS, MapDataset, generate_maps
from gridnav_env.generation import GeneratorSettings, sample_problem, settings_for
from gridnav_env.planning import distances_to_goal_batch

#: Mean interior obstacle density of the authors' test sets (section 1 of the spec
#: gives 20.7% at 28x28; the 16x16 and 8x8 values are measured on their files).
AUTHOR_DENSITY = {28: 0.207, 16: 0.200, 8: 0.108}


@pytest.fixture(scope="module", params=[8, 16, 28])
def maps(request) -> MapDataset:
    return generate_maps(2000, size=request.param, seed=0)


def test_mean_density_matches_the_authors(maps):
    density = maps.obstacles[:, 1:-1, 1:-1].mean()
    assert abs(density - AUTHOR_DENSITY[maps.size]) <= 0.02, density


def test_borders_are_always_obstacle(maps):
    o = maps.obstacles
    assert o[:, 0].all() and o[:, -1].all() and o[:, :, 0].all() and o[:, :, -1].all()


def test_start_and_goal_free_distinct_and_connected(maps):
    idx = np.arange(len(maps))
    assert not maps.obstacles[idx, maps.starts[:, 0], maps.starts[:, 1]].any()
    assert not maps.obstacles[idx, maps.goals[:, 0], maps.goals[:, 1]].any()
    assert ((maps.starts != maps.goals).any(axis=1)).all()
    # goals are interior cells
    assert ((maps.goals >= 1) & (maps.goals <= maps.size - 2)).all()
    dist = distances_to_goal_batch(maps.obstacles, maps.goals)
    assert np.isfinite(dist[idx, maps.starts[:, 0], maps.starts[:, 1]]).all()


def test_metadata_and_dtypes(maps):
    assert maps.obstacles.dtype == bool and maps.starts.dtype == np.int64 and maps.goals.dtype == np.int64
    assert maps.metadata["source"] == "generator" and maps.metadata["seed"] == 0
    assert maps.metadata["generator"] == AUTHOR_SETTINGS[maps.size].to_dict()


def test_maps_are_valid_gridmaps():
    data = generate_maps(20, size=8, seed=5)
    for m in data:
        assert m.is_solvable()


def test_same_seed_same_maps_and_different_seed_different_maps():
    a = generate_maps(60, size=16, seed=7)
    b = generate_maps(60, size=16, seed=7)
    c = generate_maps(60, size=16, seed=8)
    for name in ("obstacles", "starts", "goals"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.obstacles, c.obstacles)


@pytest.mark.parametrize("size", [8, 28])
def test_prefix_property(size):
    small = generate_maps(50, size=size, seed=3)
    large = generate_maps(100, size=size, seed=3)
    for name in ("obstacles", "starts", "goals"):
        np.testing.assert_array_equal(getattr(small, name), getattr(large, name)[:50])


@pytest.mark.parametrize("size", [0, 3, 10, 32, -8])
def test_bad_size_raises_value_error(size):
    with pytest.raises(ValueError):
        generate_maps(5, size=size)


def test_non_int_size_raises():
    with pytest.raises(TypeError):
        settings_for("28")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        settings_for(True)  # type: ignore[arg-type]


@pytest.mark.parametrize("n", [0, -1, 2.5, True, "3"])
def test_bad_n_raises_value_error(n):
    with pytest.raises(ValueError):
        generate_maps(n, size=8)  # type: ignore[arg-type]


def test_numpy_int_arguments_are_accepted():
    data = generate_maps(np.int64(3), size=np.int64(8), seed=0)
    assert len(data) == 3 and data.size == 8


def test_author_settings():
    assert AUTHOR_SETTINGS[28] == GeneratorSettings(28, 50, 2, inclusive_rectangles=True)
    assert (AUTHOR_SETTINGS[16].max_obstacles, AUTHOR_SETTINGS[16].max_obstacle_size) == (40, 1)
    assert (AUTHOR_SETTINGS[8].max_obstacles, AUTHOR_SETTINGS[8].max_obstacle_size) == (30, 0)


def test_sample_problem_uses_the_given_generator():
    a = sample_problem(np.random.default_rng(11), AUTHOR_SETTINGS[8])
    b = sample_problem(np.random.default_rng(11), AUTHOR_SETTINGS[8])
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]
