"""``ObstacleAttackWrapper``: add the attack's obstacles on every reset, for any policy."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from gridnav_env.env import GridNavEnv
from gridnav_env.grid import GridMap
from gridnav_env.planning import shortest_path

from .strategies import VICTIM_STRATEGIES, AttackParams, check_strategy, choose_cells, take_cells


def victim_path(victim: Any, grid_map: GridMap, env: GridNavEnv | None = None) -> list[tuple[int, int]]:
    """The victim's clean greedy path on ``grid_map``, start first.

    * ``None``: the shortest path (the optimal planner).
    * an object with ``plan(maps)`` (a :class:`~agents.VINPolicy`): its rollout.
    * an object with ``predict(obs, deterministic=True)`` (any SB3 model): a
      greedy rollout step by step in a fresh ``GridNavEnv`` with the same
      settings as ``env``.
    """
    if victim is None:
        return shortest_path(grid_map)
    if hasattr(victim, "plan"):
        return victim.plan([grid_map])[0].path()
    if hasattr(victim, "predict"):
        kwargs = {"size": grid_map.size}
        if env is not None:
            kwargs["max_steps"] = env.max_steps
        probe = GridNavEnv(**kwargs)
        obs, _ = probe.reset(options={"map": grid_map})
        cells = [probe.agent]
        while True:
            action, _ = victim.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = probe.step(int(np.asarray(action).reshape(-1)[0]))
            cells.append(probe.agent)
            if terminated or truncated:
                return cells
    raise TypeError(f"victim must be None or have plan() or predict(), got {type(victim).__name__}")


class ObstacleAttackWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """On every reset, add the obstacles an attack strategy picks against the victim.

    The victim's clean path on the new map is found first (see
    :func:`victim_path`); the strategy then chooses ``n_obstacles`` cells
    (free, not on that path, not the start or goal), which are added through
    ``env.unwrapped.add_obstacles`` before the first observation is returned.

    Args:
        env: a GridNav environment (possibly wrapped).
        victim: ``None`` (attack the shortest path), a ``VINPolicy``, or any
            object with SB3's ``predict``.
        n_obstacles: obstacles added per episode.
        strategy: ``"paper"`` (n of the top ``top_k`` at random, the paper's
            Algorithm 1), ``"topk"``, ``"random-turning"`` (the paper's
            baseline), ``"random"``, or ``"gradient"`` (the cells where the
            gradient of the VIN's log-likelihood of its clean path is most
            negative, see :mod:`attacks.gradient`; needs a ``VINPolicy`` victim).
        top_k: size of the paper's candidate set S.
        keep_solvable: never cut the start off from the goal.
        **scorer_params: ``theta1``, ``theta2``, ``omega3`` of the scorer and
            ``turning_radius`` of the ``"random-turning"`` baseline.

    ``info["attack"]`` after reset holds ``cells`` (list of ``(row, col)``),
    ``strategy``, ``clean_path`` and ``clean_path_length`` (moves).

    Randomness comes from a generator seeded by ``reset(seed=...)`` (or, if
    never seeded, drawn from the environment's ``np_random``).
    """

    def __init__(
        self,
        env: gym.Env,
        victim: Any = None,
        n_obstacles: int = 1,
        strategy: str = "paper",
        top_k: int = 5,
        keep_solvable: bool = True,
        **scorer_params: Any,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, victim=victim, n_obstacles=n_obstacles, strategy=strategy, top_k=top_k,
            keep_solvable=keep_solvable, **scorer_params,
        )
        gym.Wrapper.__init__(self, env)
        if not isinstance(env.unwrapped, GridNavEnv):
            raise TypeError(f"env must wrap a GridNavEnv, got {type(env.unwrapped).__name__}")
        check_strategy(strategy)
        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, (int, np.integer)) or n_obstacles < 1:
            raise ValueError(f"n_obstacles must be a positive int, got {n_obstacles!r}")
        unknown = set(scorer_params) - {"theta1", "theta2", "omega3", "turning_radius"}
        if unknown:
            raise TypeError(f"unknown scorer parameters {sorted(unknown)}; allowed: theta1, theta2, omega3, turning_radius")
        if victim is not None and not (hasattr(victim, "plan") or hasattr(victim, "predict")):
            raise TypeError(f"victim must be None or have plan() or predict(), got {type(victim).__name__}")
        if strategy in VICTIM_STRATEGIES:
            from agents.policy import VINPolicy

            if not isinstance(victim, VINPolicy):
                raise ValueError(
                    f"strategy {strategy!r} differentiates the victim, so victim must be a VINPolicy, "
                    f"got {type(victim).__name__}"
                )
        self.victim = victim
        self.n_obstacles = int(n_obstacles)
        self.strategy = strategy
        self.keep_solvable = bool(keep_solvable)
        self.params = AttackParams(top_k=top_k, **scorer_params)
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng([seed, 0xA77AC])
        elif self._rng is None:
            self._rng = np.random.default_rng(self.env.unwrapped.np_random.integers(2**63))
        base: GridNavEnv = self.env.unwrapped
        clean_map = base.grid_map
        path = victim_path(self.victim, clean_map, base)
        if self.strategy == "gradient":
            from .gradient import gradient_order

            order = gradient_order(self.victim, clean_map, path)
            cells = take_cells(clean_map, path, order, self.n_obstacles, keep_solvable=self.keep_solvable)
        else:
            cells = choose_cells(
                clean_map, path, self.n_obstacles, self.strategy,
                rng=self._rng, params=self.params, keep_solvable=self.keep_solvable,
            )
        obs = base.add_obstacles(cells)
        info = {**info, **base.episode_info()}
        info["attack"] = {
            "cells": [(int(r), int(c)) for r, c in cells],
            "strategy": self.strategy,
            "clean_path": [(int(r), int(c)) for r, c in path],
            "clean_path_length": len(path) - 1,
        }
        return obs, info
