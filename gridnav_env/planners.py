"""What "a policy that can be attacked" is: a :class:`Planner`, and the adapter that makes one of any ``predict``.

A planner rolls itself out greedily on a batch of maps and returns the
trajectories as arrays. The attacks, their evaluation, the robustness study
and :class:`~attacks.ObstacleAttackWrapper` take planners, and accept any
victim that :func:`as_planner` turns into one:

* an object that already is a :class:`Planner` (``size`` and
  ``plan_arrays``), such as :class:`agents.VINPolicy`, which plans every map
  with one value-iteration pass;
* any object with Stable-Baselines3's ``predict(observation, deterministic=True)``
  (an SB3 model, or a user's own policy): :class:`PredictPlanner` rolls it
  out on all maps at once in one :class:`~gridnav_env.vector.GridNavVectorEnv`,
  one batched ``predict`` per time step for the episodes still running.

>>> import numpy as np
>>> from gridnav_env import generate_maps
>>> class North:  # a user's policy: always step north
...     def predict(self, observation, state=None, episode_start=None, deterministic=True):
...         return np.zeros(len(observation), dtype=np.int64), None
>>> planner = as_planner(North(), size=8)
>>> isinstance(planner, Planner)
True
>>> trajectory, steps, reached = planner.plan_arrays(generate_maps(3, 8, seed=0))
>>> trajectory.shape[0], steps.shape, reached.dtype
(3, (3,), dtype('bool'))
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np
from gymnasium import spaces

from .datasets import MapDataset, as_dataset
from .generation import check_size
from .grid import GridMap
from .planning import default_budgets
from .rollouts import Rollout, TrajectoryBuffer, optimal_steps, to_rollouts
from .vector import GridNavVectorEnv

Maps = MapDataset | GridMap | Sequence[GridMap]


@runtime_checkable
class Planner(Protocol):
    """Rolls out greedily on a batch of maps of side ``size``.

    ``plan_arrays(maps, max_steps=None)`` returns ``(trajectory, steps,
    reached)``: int64 ``(B, T + 1, 2)`` cells (entries after an episode's end
    repeat its last cell), int64 ``(B,)`` moves taken and bool ``(B,)`` goal
    reached, ``T`` the longest episode's moves (at most the largest budget). ``max_steps`` is one budget or one per
    map; ``None`` means the environment's, 2 x the number of states of the
    map's optimal trajectory (:func:`gridnav_env.planning.default_budgets`).
    """

    size: int

    def plan_arrays(
        self, maps: Maps, max_steps: int | np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@runtime_checkable
class SupportsPredict(Protocol):
    """Stable-Baselines3's policy interface: ``predict(observation, state, episode_start, deterministic)``."""

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]: ...


def budgets_for(maps: MapDataset, max_steps: int | np.ndarray | None) -> np.ndarray:
    """int64 ``(B,)`` budgets: the environment's default, or ``max_steps`` (one, or one per map) checked."""
    if max_steps is None:
        return default_budgets(optimal_steps(maps.obstacles, maps.starts, maps.goals))
    budgets = np.asarray(max_steps)
    if not np.issubdtype(budgets.dtype, np.integer) or budgets.ndim > 1 or (budgets < 0).any():
        raise ValueError(f"max_steps must be a non-negative int or one per map, got {max_steps!r}")
    try:
        return np.broadcast_to(budgets.astype(np.int64), (len(maps),)).copy()
    except ValueError:
        raise ValueError(
            f"max_steps must be one int or {len(maps)} ints (one per map), got shape {budgets.shape}"
        ) from None


def _observation_size(policy: object) -> int | None:
    """The map side of an SB3-style ``observation_space`` of GridNav's shape, if the policy has one."""
    space = getattr(policy, "observation_space", None)
    shape = getattr(space, "shape", None) if isinstance(space, spaces.Space) else None
    if shape is None:
        return None
    if len(shape) != 3 or shape[0] != 3 or shape[1] != shape[2]:
        raise ValueError(f"policy must act on GridNav observations (3, size, size), got observation shape {shape}")
    return int(shape[1])


class PredictPlanner:
    """Any SB3-style policy as a :class:`Planner`, rolled out in one native vector env.

    Each call to :meth:`plan_arrays` builds a
    :class:`~gridnav_env.vector.GridNavVectorEnv` over the maps (sub-env ``i``
    plays map ``i``), and at each time step calls ``policy.predict`` once on
    the observations of the episodes still running. The observations are
    exactly those of ``GridNavEnv(...).reset(options={"map": m})`` and its
    steps.

    Args:
        policy: anything with ``predict`` (an SB3 model, a :class:`agents.VINPolicy`, a user's object).
        size: the map side it acts on; read from ``policy.observation_space``
            when it has one (an SB3 model) and checked against it when both are given.
        deterministic: ``predict``'s argument: greedy actions (default) or sampled ones.
    """

    def __init__(self, policy: SupportsPredict, size: int | None = None, deterministic: bool = True) -> None:
        if not callable(getattr(policy, "predict", None)):
            raise TypeError(
                f"policy must have SB3's predict(observation, deterministic=...), got {type(policy).__name__}"
            )
        seen = _observation_size(policy)
        if size is None and seen is None:
            raise ValueError(
                f"size is needed: {type(policy).__name__} has no GridNav observation_space to read it from"
            )
        if size is not None:
            size = check_size(size)
            if seen is not None and seen != size:
                raise ValueError(f"size={size} but the policy acts on {seen}x{seen} observations")
        self.policy = policy
        self.size = int(size if size is not None else seen)
        self.deterministic = bool(deterministic)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The policy's own ``predict``, unchanged."""
        return self.policy.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)

    def plan(self, maps: Maps, max_steps: int | np.ndarray | None = None) -> list[Rollout]:
        """:meth:`plan_arrays` as one :class:`~gridnav_env.rollouts.Rollout` per map."""
        return to_rollouts(*self.plan_arrays(maps, max_steps))

    def plan_arrays(
        self, maps: Maps, max_steps: int | np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rollouts as arrays; see :class:`Planner`."""
        ds = as_dataset(maps)
        if ds.size != self.size:
            raise ValueError(f"maps are {ds.size}x{ds.size} but this policy acts on {self.size}x{self.size}")
        budgets = budgets_for(ds, max_steps)
        b = len(ds)
        horizon = int(budgets.max(initial=0))
        # A fixed budget no smaller than any episode's: the env never truncates before we stop an episode.
        envs = GridNavVectorEnv(b, size=self.size, maps=ds, max_steps=max(horizon, 1))
        obs, _ = envs.reset(options={"map_index": np.arange(b)})
        pos = ds.starts.copy()
        trajectory = TrajectoryBuffer(pos, horizon)  # grows with the steps taken, not the budget
        steps = np.zeros(b, dtype=np.int64)
        reached = (pos == ds.goals).all(axis=1)
        done = reached | (budgets == 0)
        actions = np.zeros(b, dtype=np.int64)
        for _ in range(horizon):
            running = ~done
            if not running.any():
                break
            chosen, _ = self.policy.predict(obs[running], deterministic=self.deterministic)
            actions[:] = 0  # finished episodes step too; what they do is ignored
            actions[running] = np.asarray(chosen).reshape(-1)
            obs, _, terminated, _, _ = envs.step(actions)
            pos = np.where(running[:, None], envs.agent_cells, pos)
            steps += running
            reached |= running & terminated
            done |= reached | (steps >= budgets)
            trajectory.append(pos)
        envs.close()
        return trajectory.result(), steps, reached

    def __repr__(self) -> str:
        return f"PredictPlanner({type(self.policy).__name__}, size={self.size})"


def as_planner(victim: Planner | SupportsPredict, size: int | None = None) -> Planner:
    """``victim`` as a :class:`Planner`: itself if it is one, else a :class:`PredictPlanner` over its ``predict``.

    Args:
        victim: a planner, or an object with SB3's ``predict``.
        size: the map side, for a ``predict``-only object without an
            ``observation_space``; checked against a planner's own ``size``.

    Raises:
        TypeError: ``victim`` has neither ``plan_arrays`` nor ``predict``.
        ValueError: ``size`` disagrees with the victim's.
    """
    if isinstance(victim, Planner):
        if size is not None and victim.size != size:
            raise ValueError(f"the victim plans on {victim.size}x{victim.size} maps, not size={size}")
        return victim
    if isinstance(victim, SupportsPredict):
        return PredictPlanner(victim, size=size)
    raise TypeError(
        f"victim must be a Planner (size and plan_arrays) or have SB3's predict(), got {type(victim).__name__}"
    )


__all__ = ["Planner", "PredictPlanner", "SupportsPredict", "as_planner", "budgets_for"]
