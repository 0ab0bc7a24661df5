"""The authors' map generator: densities, invariants, determinism, arguments."""

from __future__ import annotations

import numpy as np
import pytest

from gridnav_env import AUTHOR_SETTINGS, MapDataset, generate_maps
from gridnav_env.generation import DEFAULT_GENERATOR_VERSION, GeneratorSettings, sample_problem, settings_for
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
    assert maps.metadata["generator"] == settings_for(maps.size).to_dict()
    assert maps.metadata["generator"]["version"] == DEFAULT_GENERATOR_VERSION == 1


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


# -- generator version 1: the authors' texture ----------------------------------------------


@pytest.mark.parametrize("size", [8, 16, 28])
def test_version_1_texture_is_the_authors(size):
    # 1,000 maps a size (2,000 in docs/environment.md): no two-sample test rejects at p < 0.01 and every
    # component-size bin is within 2 points of the authors' test set (a bin's share moves by about 0.7 points
    # between two draws of 1,000 maps; v0's 28x28 misses by 17).
    from gridnav_env import vin_author_test_set
    from gridnav_env.texture import compare_textures, map_texture

    authors = map_texture(vin_author_test_set(size))
    drawn = map_texture(generate_maps(1000, size, seed=3, version=1))
    p = compare_textures(drawn, authors)
    assert min(p.values()) >= 0.01, p
    assert np.abs(drawn.component_shares - authors.component_shares).max() <= 0.02


def test_version_0_28x28_texture_is_rejected():
    # The reading that matched the density alone: its component histogram is far from the authors'.
    from gridnav_env import vin_author_test_set
    from gridnav_env.texture import compare_textures, map_texture

    p = compare_textures(map_texture(generate_maps(500, 28, seed=3, version=0)), map_texture(vin_author_test_set(28)))
    assert p["components"] < 1e-6 and p["maps_with_lone"] < 1e-6


def test_version_1_shapes_are_the_authors_circles_and_rectangles():
    from gridnav_env.generation import _paint_with_masks

    def one(is_circle, extent, version):
        s = settings_for(28, version)
        return _paint_with_masks(28, np.array([is_circle]), np.array([[10, 10]]), np.array([extent]),
                                 int(s.inclusive_rectangles), int(s.wide_circles), int(s.keep_empty_obstacles),
                                 (1, 1))[1:-1, 1:-1].sum()

    assert [one(True, [r, r], 1) for r in (0, 1, 2)] == [1, 5, 21]     # a cell, a plus, 5x5 less its corners
    assert [one(True, [r, r], 0) for r in (0, 1, 2)] == [1, 5, 13]
    assert [one(False, [h, w], 1) for h, w in ((1, 1), (1, 2), (2, 2))] == [1, 2, 4]
    assert [one(False, [h, w], 0) for h, w in ((1, 1), (1, 2), (2, 2))] == [4, 6, 9]


def test_version_1_keeps_maps_of_empty_obstacles_and_starts_that_reach_the_goal():
    maps = generate_maps(2000, 8, seed=0, version=1)
    empty = ~maps.obstacles[:, 1:-1, 1:-1].any(axis=(1, 2))
    assert 0.05 < empty.mean() < 0.14                        # 9.4% of the authors' 8x8 maps
    assert not generate_maps(2000, 8, seed=0, version=0).obstacles[:, 1:-1, 1:-1].any(axis=(1, 2)).all()
    assert all(m.is_solvable() and m.start != m.goal for m in maps[:200])


def test_both_versions_are_registered_and_v1_is_the_envs_default():
    import gymnasium as gym

    from gridnav_env import GridNavEnv

    for size in (8, 16, 28):
        for version in (0, 1):
            env = gym.make(f"GridNav-{size}x{size}-v{version}")
            assert env.unwrapped.generator_version == version
    assert GridNavEnv(size=8).generator_version == 1
    env = gym.make("GridNav-28x28-v1")
    env.reset(seed=4)
    first = generate_maps(1, 28, seed=0, version=1)  # the env draws from its own generator, the same rule
    assert env.unwrapped.grid_map.obstacles.shape == first.obstacles[0].shape
    with pytest.raises(ValueError, match="version must be one of"):
        GridNavEnv(size=8, generator_version=2)
