"""``ObstacleAttackWrapper``: add the attack's obstacles on every reset, for any policy."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from agents.policy import VINPolicy
from gridnav_env.env import GridNavEnv
from gridnav_env.grid import GridMap
from gridnav_env.planners import Planner, SupportsPredict, as_planner
from gridnav_env.rollouts import shortest_path

from .gradient import gradient_order
from .strategies import VICTIM_STRATEGIES, AttackParams, check_strategy, choose_cells, take_cells

#: What the wrapper attacks: a planner, any object with SB3's ``predict``, or None (the shortest path).
Victim = Planner | SupportsPredict | None


def victim_path(victim: Victim, grid_map: GridMap, max_steps: int | None = None) -> list[tuple[int, int]]:
    """The victim's clean greedy path on ``grid_map``, start first.

    * ``None``: the shortest path (the optimal planner).
    * anything else: its greedy rollout as a :class:`~gridnav_env.planners.Planner`
      (:func:`~gridnav_env.planners.as_planner`: a ``VINPolicy`` plans with
      one VI pass, an SB3 model is stepped through ``predict``), with the
      step budget ``max_steps`` (default: the environment's).
    """
    if victim is None:
        return shortest_path(grid_map)
    trajectory, steps, _ = as_planner(victim, size=grid_map.size).plan_arrays([grid_map], max_steps)
    return [(int(r), int(c)) for r, c in trajectory[0, : steps[0] + 1]]


class ObstacleAttackWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """On every reset, add the obstacles an attack strategy picks against the victim.

    The victim's clean path on the new map is found first (see
    :func:`victim_path`); the strategy then chooses ``n_obstacles`` cells
    (free, not on that path, not the start or goal), which are added through
    ``env.unwrapped.add_obstacles`` before the first observation is returned.

    Args:
        env: a GridNav environment (possibly wrapped).
        victim: ``None`` (attack the shortest path), a
            :class:`~gridnav_env.planners.Planner` such as a ``VINPolicy``, or
            any object with SB3's ``predict`` (see :func:`victim_path`).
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
        victim: Victim = None,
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
        if victim is not None:
            as_planner(victim, size=env.unwrapped.size)  # a TypeError or ValueError now rather than at reset
        if strategy in VICTIM_STRATEGIES:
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
        path = victim_path(self.victim, clean_map, base.max_steps)
        if self.strategy == "gradient":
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
