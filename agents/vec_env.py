"""``GridNavSB3VecEnv``: the native GridNav vector env behind Stable-Baselines3's ``VecEnv`` API.

SB3 expects same-step autoreset (the step that ends an episode returns the
first observation of the next one and keeps the last one in
``info["terminal_observation"]``) and a list of info dicts, where
:class:`~gridnav_env.vector.GridNavVectorEnv` resets on the next step and
returns a dict of arrays. The adapter steps the native env, then resets the
sub-envs that finished through ``reset(options={"reset_mask": done})``, so
the maps, seeds and trajectories stay those of the native env, and of SB3's
``DummyVecEnv`` over ``GridNavEnv(maps=...)`` with the same seed.

>>> from agents.vec_env import GridNavSB3VecEnv
>>> venv = GridNavSB3VecEnv.make("GridNav-8x8-v1", num_envs=2, pool_size=32)
>>> _ = venv.seed(0)
>>> venv.reset().shape
(2, 3, 8, 8)
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from gridnav_env.vector import GridNavVectorEnv, per_env_info


class GridNavSB3VecEnv(VecEnv):
    """A :class:`GridNavVectorEnv` as an SB3 ``VecEnv``.

    Semantics are those of SB3's ``DummyVecEnv``: ``step_wait`` returns
    ``(obs, rewards, dones, infos)`` with float32 rewards and bool dones, and
    when a sub-env's episode ends its observation is already the first of the
    next episode, the last one being in ``infos[i]["terminal_observation"]``.
    Every info dict holds ``"is_success"`` (agent at the goal) and
    ``"TimeLimit.truncated"`` (the episode ended at its step budget); the
    dicts of finished episodes also hold ``"terminal_observation"``.

    The sub-envs are rows of one native env, not objects of their own:
    ``get_attr`` returns the native env's attribute once per index,
    ``set_attr`` sets it for all sub-envs (any other ``indices`` is a
    ``ValueError``; settings read at construction, such as the rewards, are
    not changed by it), ``env_method`` calls the native method once and
    returns its result per index, and ``env_is_wrapped`` is False.

    With an attack (``GridNavSB3VecEnv(VectorObstacleAttack(gym.make_vec(...), ...))``)
    every info dict also holds ``"attack"``, the record of its episode's
    attack (the finished episode's in a dict with ``"terminal_observation"``).

    Args:
        venv: the native vector env (``copy=True`` or ``False``; the terminal
            observations are copied either way), or a vector wrapper of it such
            as :class:`attacks.vector.VectorObstacleAttack`.
    """

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        if not isinstance(getattr(venv, "unwrapped", None), GridNavVectorEnv):
            raise TypeError(f"venv must be a GridNavVectorEnv or wrap one, got {type(venv).__name__}")
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    @classmethod
    def make(cls, env_id: str, num_envs: int, **kwargs: Any) -> "GridNavSB3VecEnv":
        """Wrap ``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point", **kwargs)``."""
        venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
        return cls(venv.unwrapped)

    # -- stepping -----------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options
        if all(not o for o in options):
            native_options = None
        elif all(o == options[0] for o in options):
            native_options = dict(options[0])
        else:
            raise ValueError("GridNavSB3VecEnv passes one options dict to all sub-envs; got different ones")
        obs, info = self.venv.reset(seed=seeds, options=native_options)
        self.reset_infos = self._infos(info, {"is_success": info["is_success"].tolist()})
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        actions, self._actions = np.asarray(self._actions), None
        obs, reward, terminated, truncated, info = self.venv.step(actions.reshape(self.num_envs))
        dones = terminated | truncated
        infos = self._infos(
            info, {"is_success": info["is_success"].tolist(), "TimeLimit.truncated": truncated.tolist()}
        )
        if dones.any():
            envs = np.flatnonzero(dones)
            for i in envs.tolist():
                infos[i]["terminal_observation"] = obs[i].copy()
            obs, reset_info = self.venv.reset(options={"reset_mask": dones})
            fresh = self._infos(reset_info, {"is_success": reset_info["is_success"].tolist()})
            for i in envs.tolist():
                self.reset_infos[i] = fresh[i]
        return obs, reward.astype(np.float32), dones, infos

    def _infos(self, info: dict[str, np.ndarray], columns: dict[str, list]) -> list[dict[str, Any]]:
        """One dict per sub-env of ``columns``, and its attack record where it has one."""
        if "attack" in info:
            columns["attack"] = per_env_info(info, "attack", self.num_envs)  # Gymnasium's merged layout, unmerged
        keys = list(columns)
        return [dict(zip(keys, values)) for values in zip(*columns.values())]

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset``: sub-env ``i`` gets ``seed + i`` (a random ``seed`` if None)."""
        return super().seed(seed)

    # -- sub-env access -----------------------------------------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv.unwrapped, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(
                f"the sub-envs share one GridNavVectorEnv; set_attr applies to all of them, got indices={indices!r}"
            )
        setattr(self.venv.unwrapped, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv.unwrapped, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.venv.unwrapped.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())


__all__ = ["GridNavSB3VecEnv"]
