"""``VectorObstacleAttack``: the obstacle attack for the native vector env, batched across sub-envs.

It sets :attr:`gridnav_env.vector.GridNavVectorEnv.attack`: whenever sub-envs
start episodes (on ``reset`` and on autoreset inside ``step``), the vector env
hands the clean maps of all of them to the attack in one call; the victim's
clean paths come from one batched rollout (one VI pass per map for a VIN, one
batched ``predict`` per time step for an SB3 model), the strategy chooses the
cells of every map, and the episodes are played on the attacked maps. Wrap it
in :class:`agents.vec_env.GridNavSB3VecEnv` to train or evaluate SB3 models
under attack at vector speed.

>>> import gymnasium as gym
>>> import gridnav_env
>>> envs = VectorObstacleAttack(gym.make_vec("GridNav-8x8-v1", num_envs=4, pool_size=64), n_obstacles=2)
>>> obs, info = envs.reset(seed=0)
>>> [len(cells) for cells in info["attack"]["cells"]]
[2, 2, 2, 2]
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv

from gridnav_env.datasets import MapDataset
from gridnav_env.planning import default_budgets
from gridnav_env.rollouts import optimal_rollouts, optimal_steps
from gridnav_env.vector import GridNavVectorEnv

from .gradient import path_gradients, rank_by_gradient
from .scoring import candidate_masks
from .wrapper import AttackSpec, Victim


class VectorObstacleAttack(gym.vector.VectorWrapper):
    """On every episode start of every sub-env, add the obstacles an attack strategy picks against the victim.

    The same attack as :class:`~attacks.ObstacleAttackWrapper` (same arguments,
    same records, in the info of every ``reset`` and ``step``), for a
    :class:`~gridnav_env.vector.GridNavVectorEnv` (``gym.make_vec(id,
    num_envs)``'s default mode). ``info["attack"]`` has the layout a
    ``SyncVectorEnv`` of :class:`~attacks.ObstacleAttackWrapper` sub-envs gives
    (Gymnasium's merged infos): a dict of per-sub-env arrays,
    ``info["attack"]["cells"][i]`` and so on, each with its mask
    (``info["attack"]["_cells"]``), and ``info["_attack"]``, the sub-envs that
    hold a record; :func:`gridnav_env.vector.per_env_info` gives one record per
    sub-env back. The values are built-ins (lists of ``[row, col]``, ints,
    strs), as JSON writes them.

    Args:
        env: a ``GridNavVectorEnv``, possibly wrapped.
        victim, n_obstacles, strategy, top_k, keep_solvable, **scorer_params:
            as :class:`~attacks.ObstacleAttackWrapper`.
    """

    def __init__(
        self,
        env: VectorEnv,
        victim: Victim = None,
        n_obstacles: int = 1,
        strategy: str = "paper",
        top_k: int = 5,
        keep_solvable: bool = True,
        **scorer_params: Any,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, GridNavVectorEnv):
            raise TypeError(f"env must wrap a GridNavVectorEnv, got {type(base).__name__}")
        if base.attack is not None:
            raise ValueError("env is already attacked by another VectorObstacleAttack")
        self.attack_spec = AttackSpec.create(
            victim, base.size, n_obstacles, strategy, top_k, keep_solvable, scorer_params
        )
        self.victim, self.n_obstacles, self.strategy = self.attack_spec.victim, self.attack_spec.n_obstacles, strategy
        self._rng: np.random.Generator | None = None
        base.attack = self._attack

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            first = seed if isinstance(seed, (int, np.integer)) else next((s for s in seed if s is not None), None)
            if first is not None:
                self._rng = np.random.default_rng([int(first), 0xA77AC, 1])
        return self.env.reset(seed=seed, options=options)

    def _clean_paths(self, maps: MapDataset) -> list[np.ndarray]:
        limit = self.env.unwrapped.max_steps
        if self.victim is None:
            trajectory, steps, _ = optimal_rollouts(maps.obstacles, maps.starts, maps.goals)
        else:
            budgets = limit if limit else default_budgets(optimal_steps(maps.obstacles, maps.starts, maps.goals))
            trajectory, steps, _ = self.victim.plan_arrays(maps, budgets)
        return [trajectory[i, : steps[i] + 1] for i in range(len(maps))]

    def _attack(self, maps: MapDataset) -> tuple[MapDataset, list[dict[str, Any]]]:
        """:attr:`GridNavVectorEnv.attack`: the attacked maps of all starting sub-envs and their records."""
        if self._rng is None:
            self._rng = np.random.default_rng(self.env.unwrapped.np_random.integers(2**63))
        paths = self._clean_paths(maps)
        orders: list[np.ndarray | None] = [None] * len(maps)
        if self.strategy == "gradient":  # one backward pass ranks the candidates of every map
            grads, _ = path_gradients(self.victim, maps.obstacles, maps.goals, paths)
            ranked, valid = rank_by_gradient(grads, candidate_masks(maps.obstacles, maps.starts, maps.goals, paths))
            orders = [ranked[i][valid[i]] for i in range(len(maps))]
        elif self.strategy == "learned":  # one detector pass scores every map
            ranked, valid = self.attack_spec.params.detector_for(maps.size).rank(maps, paths)
            orders = [ranked[i][valid[i]] for i in range(len(maps))]
        elif self.strategy == "adversary":  # one adversary pass an obstacle places on every map
            placed = self.attack_spec.params.adversary_for(maps.size).place_arrays(maps, paths, self.n_obstacles)
            orders = list(placed[:, 0])
        elif self.strategy == "learned-pair":  # one pair detector pass ranks the pool pairs of every map
            pairs, valid = self.attack_spec.params.pair_detector_for(maps.size).rank_pairs(maps, paths)
            orders = [pairs[i][valid[i]] for i in range(len(maps))]
        chosen, records = zip(
            *(self.attack_spec.choose(maps[i], paths[i], self._rng, orders[i]) for i in range(len(maps)))
        )
        cells = np.stack(chosen)
        obstacles = maps.obstacles.copy()
        obstacles[
            np.repeat(np.arange(len(maps)), self.n_obstacles), cells[..., 0].ravel(), cells[..., 1].ravel()
        ] = True
        return MapDataset(obstacles, maps.starts, maps.goals, validate=False), list(records)

    def close(self, **kwargs: Any) -> None:
        self.env.unwrapped.attack = None
        super().close(**kwargs)


__all__ = ["VectorObstacleAttack"]
