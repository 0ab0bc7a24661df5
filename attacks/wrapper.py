"""``ObstacleAttackWrapper``: add the attack's obstacles on every reset, for any policy, under any wrappers.

The wrapper resets the environment below it with ``options={"attack": f}``:
the base :class:`~gridnav_env.env.GridNavEnv` draws its map as usual, calls
``f`` on it, and starts the episode on the attacked map that ``f`` returns. So
the attacked map reaches the observation through every wrapper in between
(``FlattenObservation``, ``DtypeObservation``, SB3's ``Monitor``, ...), and the
attack's record is in the ``info`` of every ``reset`` and ``step`` of the
episode, for every wrapper above the base env.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np

from agents.baselines import load_baseline, load_baseline_file
from agents.policy import VINPolicy
from gridnav_env.env import GridNavEnv
from gridnav_env.grid import GridMap
from gridnav_env.planners import Planner, PredictPlanner, SupportsPredict, as_planner
from gridnav_env.rollouts import shortest_path

from .detector import VulnerabilityDetector
from .gradient import gradient_order
from .strategies import VICTIM_STRATEGIES, AttackParams, check_strategy, choose_cells, take_cells

#: What the wrapper attacks: a planner, any object with SB3's ``predict``, a victim name (see
#: :func:`resolve_victim`), or None (the shortest path).
Victim = Planner | SupportsPredict | str | None

_VICTIM_NAMES = ("vin", "ppo", "dqn")


class VictimReference(str):
    """A victim object as recorded in the wrapper's spec: the object itself, by reference.

    It is a ``str`` (``"object:<type>"``), so ``env.spec.to_json()`` works, and
    copying it (Gymnasium deep-copies specs) keeps the same object, so no
    victim is ever copied. ``gym.make(env.spec)`` in the same process gets the
    object back; a spec read back from JSON holds only the string, which
    :func:`resolve_victim` refuses with a message saying what to pass instead.
    """

    victim: Any

    def __new__(cls, victim: Any) -> "VictimReference":
        ref = super().__new__(cls, f"object:{type(victim).__name__}")
        ref.victim = victim
        return ref

    def __deepcopy__(self, memo: dict) -> "VictimReference":
        return self

    def __copy__(self) -> "VictimReference":
        return self


@lru_cache(maxsize=16)
def _load_victim(name: str, size: int) -> Planner:
    """A named victim, loaded once per process (sub-envs share it)."""
    kind, _, path = name.partition(":")
    if kind == "vin":
        return VINPolicy.load(path, size=size) if path else VINPolicy.pretrained(size)
    model = load_baseline_file(kind, path, size=size) if path else load_baseline(kind, size)
    return PredictPlanner(model)


def resolve_victim(victim: Victim, size: int) -> Planner | None:
    """The planner a wrapper attacks, from what was passed as ``victim``.

    * ``None`` or ``"shortest"``: None, the shortest path (the optimal planner).
    * a :class:`~gridnav_env.planners.Planner` (a ``VINPolicy``) or an object with
      SB3's ``predict``: that object, by reference (:func:`~gridnav_env.planners.as_planner`).
    * ``"vin"``, ``"ppo"``, ``"dqn"``: the model the package ships for ``size``;
      ``"vin:PATH"``, ``"ppo:PATH"``, ``"dqn:PATH"``: the model in that file. Named
      victims are JSON-serialisable (specs, rl-zoo3 hyper-parameter files) and
      loaded once per process.

    Raises:
        ValueError: an unknown name, or a victim recorded as an object in a spec read back from JSON.
        TypeError: an object that is neither a planner nor has ``predict``.
    """
    if isinstance(victim, VictimReference):
        return as_planner(victim.victim, size=size)
    if victim is None or victim == "shortest":
        return None
    if isinstance(victim, str):
        if victim.startswith("object:"):
            raise ValueError(
                f"victim {victim!r} was a Python object recorded in a spec that has been serialised; pass the "
                f"victim again, or name it: {', '.join(map(repr, _VICTIM_NAMES))} (shipped) or 'vin:PATH' etc."
            )
        if victim.partition(":")[0] not in _VICTIM_NAMES:
            raise ValueError(
                f"victim {victim!r} is not a known name: expected 'shortest', {', '.join(map(repr, _VICTIM_NAMES))}, "
                f"or one of them with ':PATH' (a model file)"
            )
        return _load_victim(victim, int(size))
    return as_planner(victim, size=size)


@lru_cache(maxsize=8)
def _load_detector(path: str) -> VulnerabilityDetector:
    return VulnerabilityDetector.load(path)


def resolve_detector(detector: Any) -> VulnerabilityDetector | None:
    """The ``"learned"`` strategy's detector from what was passed: None (the shipped one), a
    :class:`~attacks.detector.VulnerabilityDetector` (by reference), or the path of a detector file
    (loaded once per process)."""
    if isinstance(detector, VictimReference):
        detector = detector.victim
    if detector is None or isinstance(detector, VulnerabilityDetector):
        return detector
    if isinstance(detector, str):
        if detector.startswith("object:"):
            raise ValueError(f"detector {detector!r} was a Python object recorded in a spec that has been "
                             "serialised; pass the detector again, or the path of its file")
        return _load_detector(detector)
    raise TypeError(f"detector must be None, an attacks.detector.VulnerabilityDetector or a file path, "
                    f"got {type(detector).__name__}")


@dataclass(frozen=True)
class AttackSpec:
    """One attack, checked: the victim as a planner (None: the shortest path), the strategy and its settings.

    Shared by :class:`ObstacleAttackWrapper` and :class:`attacks.VectorObstacleAttack`; build it with
    :meth:`create`, which names a bad argument and what is allowed.
    """

    victim: Planner | None
    n_obstacles: int
    strategy: str
    keep_solvable: bool
    params: AttackParams

    @classmethod
    def create(
        cls, victim: Victim, size: int, n_obstacles: int, strategy: str, top_k: int, keep_solvable: bool,
        scorer_params: dict[str, Any],
    ) -> "AttackSpec":
        check_strategy(strategy)
        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, (int, np.integer)) or n_obstacles < 1:
            raise ValueError(f"n_obstacles must be a positive int, got {n_obstacles!r}")
        scorer_params = dict(scorer_params)
        unknown = set(scorer_params) - {"theta1", "theta2", "omega3", "turning_radius", "detector"}
        if unknown:
            raise TypeError(
                f"unknown scorer parameters {sorted(unknown)}; allowed: theta1, theta2, omega3, turning_radius, "
                "detector"
            )
        detector = resolve_detector(scorer_params.pop("detector", None))
        if detector is not None:
            if strategy != "learned":
                raise ValueError(f"detector is used by strategy='learned' only, got strategy={strategy!r}")
            scorer_params["detector"] = detector
        planner = resolve_victim(victim, size)
        if strategy in VICTIM_STRATEGIES and not isinstance(planner, VINPolicy):
            raise ValueError(
                f"strategy {strategy!r} differentiates the victim, so victim must be a VINPolicy, "
                f"got {type(planner).__name__}"
            )
        return cls(planner, int(n_obstacles), strategy, bool(keep_solvable), AttackParams(top_k=top_k, **scorer_params))

    def choose(
        self, grid_map: GridMap, path: np.ndarray, rng: np.random.Generator, order: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The cells to add on ``grid_map`` against the victim's clean ``path``, and the attack's record.

        ``order`` is the ranking of the candidates of a strategy that ranks them ("gradient", "learned") when it
        was computed for many maps at once; by default it is computed here.
        """
        if order is not None and self.strategy not in ("gradient", "learned"):
            raise ValueError(f"order is given for ranking strategies only, not {self.strategy!r}")
        if self.strategy == "gradient" and order is None:
            order = gradient_order(self.victim, grid_map, path)
        if order is not None:
            cells = take_cells(grid_map, path, order, self.n_obstacles, keep_solvable=self.keep_solvable)
        else:
            cells = choose_cells(grid_map, path, self.n_obstacles, self.strategy, rng=rng, params=self.params,
                                 keep_solvable=self.keep_solvable)
        record = {
            "cells": [(int(r), int(c)) for r, c in cells],
            "strategy": self.strategy,
            "n_obstacles": self.n_obstacles,
            "clean_path": [(int(r), int(c)) for r, c in path],
            "clean_path_length": len(path) - 1,
        }
        return cells, record


def victim_path(
    victim: Planner | SupportsPredict | None, grid_map: GridMap, max_steps: int | None = None
) -> list[tuple[int, int]]:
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

    The victim's clean path on the episode's map is found first (see
    :func:`victim_path`); the strategy then chooses ``n_obstacles`` cells
    (free, not on that path, not the start or goal), and the episode is played
    on the map with those cells turned into obstacles (see the module
    docstring for how it reaches the observation through inner wrappers).

    Args:
        env: a GridNav environment, wrapped in anything or not.
        victim: ``None`` (attack the shortest path), a
            :class:`~gridnav_env.planners.Planner` such as a ``VINPolicy``, any
            object with SB3's ``predict``, or a name (``"vin"``, ``"ppo:PATH"``,
            ...; see :func:`resolve_victim`). An object is held by reference,
            never copied: sub-envs of ``make_vec_env`` share one model.
        n_obstacles: obstacles added per episode.
        strategy: ``"paper"`` (n of the top ``top_k`` at random, the paper's
            Algorithm 1), ``"topk"``, ``"random-turning"`` (the paper's
            baseline), ``"random"``, ``"gradient"`` (the cells where the
            gradient of the VIN's log-likelihood of its clean path is most
            negative, see :mod:`attacks.gradient`; needs a ``VINPolicy`` victim),
            or ``"learned"`` (the cells the learned detector of
            :mod:`attacks.detector` scores highest; any victim).
        top_k: size of the paper's candidate set S.
        keep_solvable: never cut the start off from the goal.
        **scorer_params: ``theta1``, ``theta2``, ``omega3`` of the scorer,
            ``turning_radius`` of the ``"random-turning"`` baseline, and
            ``detector`` of ``"learned"`` (a ``VulnerabilityDetector`` or the
            path of its file; default the shipped one).

    ``info["attack"]``, in the info of every ``reset`` and ``step`` of the
    episode, holds ``cells`` (list of ``(row, col)``), ``strategy``,
    ``n_obstacles``, ``clean_path`` (the victim's path on the clean map) and
    ``clean_path_length`` (its moves). SB3 users see it in ``evaluate_policy``
    callbacks and, with ``Monitor(info_keywords=("attack",))``, in the monitor.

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
        recorded = victim if victim is None or isinstance(victim, str) else VictimReference(victim)
        recorded_params = {k: VictimReference(v) if k == "detector" and not (v is None or isinstance(v, str)) else v
                           for k, v in scorer_params.items()}
        gym.utils.RecordConstructorArgs.__init__(
            self, _disable_deepcopy=True, victim=recorded, n_obstacles=n_obstacles, strategy=strategy, top_k=top_k,
            keep_solvable=keep_solvable, **recorded_params,
        )
        gym.Wrapper.__init__(self, env)
        if not isinstance(env.unwrapped, GridNavEnv):
            raise TypeError(f"env must wrap a GridNavEnv, got {type(env.unwrapped).__name__}")
        self.attack_spec = AttackSpec.create(victim, env.unwrapped.size, n_obstacles, strategy, top_k, keep_solvable,
                                       scorer_params)
        self.victim, self.n_obstacles, self.strategy = self.attack_spec.victim, self.attack_spec.n_obstacles, strategy
        self.keep_solvable, self.params = self.attack_spec.keep_solvable, self.attack_spec.params
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options is not None and "attack" in options:
            raise ValueError("options['attack'] is set by ObstacleAttackWrapper; do not pass it through the wrapper")
        if seed is not None:
            self._rng = np.random.default_rng([seed, 0xA77AC])
        return self.env.reset(seed=seed, options={**(options or {}), "attack": self._attack})

    def _attack(self, grid_map: GridMap) -> tuple[GridMap, dict[str, Any]]:
        """The ``options["attack"]`` callback: the attacked map and the record of the attack."""
        base: GridNavEnv = self.env.unwrapped
        if self._rng is None:
            self._rng = np.random.default_rng(base.np_random.integers(2**63))
        path = np.asarray(victim_path(self.victim, grid_map, base.step_limit), dtype=np.int64)
        _, record = self.attack_spec.choose(grid_map, path, self._rng)
        return grid_map.with_obstacles(record["cells"]), record


__all__ = [
    "AttackSpec", "ObstacleAttackWrapper", "Victim", "VictimReference", "resolve_detector", "resolve_victim",
    "victim_path",
]
