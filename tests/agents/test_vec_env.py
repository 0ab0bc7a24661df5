"""SB3's vector-env wrappers over GridNav, as docs/environment.md shows them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

import gridnav_env  # noqa: F401  (registers the ids)
from agents.vec_env import GridNavSB3VecEnv


@pytest.mark.parametrize("native", [True, False], ids=["GridNavSB3VecEnv", "make_vec_env"])
def test_frame_stack_on_the_channels(native):
    n_envs, n_stack, size = 3, 4, 8
    venv = (GridNavSB3VecEnv(gym.make_vec("GridNav-8x8-v1", num_envs=n_envs)) if native
            else make_vec_env("GridNav-8x8-v1", n_envs=n_envs, seed=0))
    # The 0-1 uint8 Box is not an image to SB3: by default the frames go on the last axis, the map's width.
    assert VecFrameStack(venv, n_stack).observation_space.shape == (3, size, n_stack * size)
    stacked = VecFrameStack(venv, n_stack, channels_order="first")
    assert stacked.observation_space.shape == (3 * n_stack, size, size)
    venv.seed(0)
    plain = venv.reset()
    venv.seed(0)
    obs = stacked.reset()
    assert obs.shape == (n_envs, 3 * n_stack, size, size) and obs.dtype == np.uint8
    assert (obs[:, : 3 * (n_stack - 1)] == 0).all()  # the frames before the first are zeros
    np.testing.assert_array_equal(obs[:, -3:], plain)  # the newest frame last, its three channels whole
    obs, *_ = stacked.step(np.zeros(n_envs, dtype=np.int64))
    assert obs.shape == (n_envs, 3 * n_stack, size, size)
    np.testing.assert_array_equal(obs[:, 3 * (n_stack - 2) : 3 * (n_stack - 1)], plain)
    stacked.close()
