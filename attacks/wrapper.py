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

import inspect
import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from agents.models import ModelRef, load_model
from agents.policy import VINPolicy
from agents.registry import SHIPPED_VICTIMS
from agents.victims import load_victim
from gridnav_env.checks import check_int
from gridnav_env.env import GridNavEnv, JSONRecord
from gridnav_env.grid import GridMap
from gridnav_env.planners import Planner, SupportsPredict, as_planner
from gridnav_env.rollouts import shortest_path

from .detector import VulnerabilityDetector
from .gradient import gradient_order
from .settings import ADVERSARY_KIND, MAX_ADVERSARY_OBSTACLES
from .shipped import PAIR_DETECTOR_KIND
from .strategies import (
    PAIR_STRATEGIES,
    VICTIM_STRATEGIES,
    AttackParams,
    check_model_size,
    check_pair_count,
    check_pair_detector_size,
    check_strategy,
    choose_cells,
    take_cells,
    take_pair,
)

#: What the wrapper attacks: a planner, any object with SB3's ``predict``, a victim name (see
#: :func:`resolve_victim`), or None (the shortest path).
Victim = Planner | SupportsPredict | str | None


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


class PredictVictim:
    """A user's ``predict`` object as SB3's ``predict``: called the way its signature allows, its actions checked.

    :func:`resolve_victim` puts it around every ``predict`` victim that is not SB3's own (a model or a policy),
    so that a custom victim needs only ``predict(observation)`` returning ``(actions, state)``:

    * ``deterministic=True`` is passed only if ``predict`` takes that keyword (or ``**kwargs``), as read once
      from its signature;
    * the actions must be one int in 0..7 (N, S, E, W, NE, NW, SE, SW) per observation, of shape ``(B,)`` or
      ``(B, 1)`` for ``B`` observations; anything else is a ``ValueError`` naming the shape received.

    >>> import numpy as np
    >>> class North:  # no deterministic keyword
    ...     def predict(self, observation):
    ...         return np.zeros((len(observation), 1), dtype=np.int64), None
    >>> PredictVictim(North()).predict(np.zeros((2, 3, 8, 8), np.uint8))[0]
    array([0, 0])

    Raises:
        TypeError: ``policy`` has no ``predict``, or one that cannot be called as ``predict(observation)``.
    """

    def __init__(self, policy: SupportsPredict) -> None:
        predict = getattr(policy, "predict", None)
        if not callable(predict):
            raise TypeError(f"victim must be a Planner (size and plan_arrays) or have SB3's predict(), "
                            f"got {type(policy).__name__}")
        self.policy = policy
        self._name = f"{type(policy).__name__}.predict"
        try:
            signature = inspect.signature(predict)
        except (TypeError, ValueError):  # a builtin without a signature: assume SB3's
            signature = None
        self.takes_deterministic = signature is None or any(
            p.kind is p.VAR_KEYWORD or (p.name == "deterministic" and p.kind is not p.POSITIONAL_ONLY)
            for p in signature.parameters.values()
        )
        if signature is not None:
            try:
                signature.bind(None, **({"deterministic": True} if self.takes_deterministic else {}))
            except TypeError:
                raise TypeError(
                    f"victim {self._name}{signature} cannot be called as predict(observation) or "
                    "predict(observation, deterministic=True); SB3's is predict(observation, state=None, "
                    "episode_start=None, deterministic=False)"
                ) from None

    @property
    def observation_space(self) -> Any:
        """The policy's own ``observation_space``, if it has one (it gives the map size)."""
        return getattr(self.policy, "observation_space", None)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The policy's ``predict(observation[, deterministic])``: int64 ``(B,)`` actions and its state."""
        out = self.policy.predict(observation, deterministic=deterministic) if self.takes_deterministic \
            else self.policy.predict(observation)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise ValueError(f"victim {self._name} must return (actions, state) as SB3's predict does, "
                             f"got {type(out).__name__}")
        actions, n = np.asarray(out[0]), len(observation)
        if actions.shape not in ((n,), (n, 1)) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(
                f"victim {self._name} returned actions of shape {actions.shape} and dtype {actions.dtype} for {n} "
                f"observations; allowed: ints in 0..7 of shape ({n},) or ({n}, 1), one action per observation"
            )
        if n and (actions.min() < 0 or actions.max() > 7):
            bad = sorted({int(a) for a in actions.reshape(-1) if not 0 <= a <= 7})
            raise ValueError(f"victim {self._name} returned actions {bad[:5]}; allowed: ints in 0..7 "
                             "(N, S, E, W, NE, NW, SE, SW)")
        return actions.reshape(n).astype(np.int64, copy=False), out[1]

    def __repr__(self) -> str:
        return f"PredictVictim({type(self.policy).__name__})"


def as_victim_planner(victim: Planner | SupportsPredict, size: int | None = None) -> Planner:
    """``victim`` as a :class:`~gridnav_env.planners.Planner`; a user's ``predict`` object via :class:`PredictVictim`.

    A planner (a ``VINPolicy``) is itself, an SB3 model or policy a ``PredictPlanner`` over it, any other object
    with ``predict`` a ``PredictPlanner`` over its :class:`PredictVictim`.

    Raises:
        TypeError: ``victim`` has neither ``plan_arrays`` nor ``predict``, or a ``predict`` that cannot take a batch.
        ValueError: ``size`` disagrees with the victim's.
    """
    if isinstance(victim, (Planner, BaseAlgorithm, BasePolicy)) or not callable(getattr(victim, "predict", None)):
        return as_planner(victim, size=size)
    return as_planner(PredictVictim(victim), size=size)


def resolve_victim(victim: Victim, size: int) -> Planner | None:
    """The planner a wrapper attacks, from what was passed as ``victim``.

    * ``None`` or ``"shortest"``: None, the shortest path (the optimal planner).
    * a :class:`~gridnav_env.planners.Planner` (a ``VINPolicy``) or an object with
      SB3's ``predict``: that object, by reference (:func:`as_victim_planner`; a user's
      ``predict`` need not take ``deterministic``, see :class:`PredictVictim`).
    * ``"vin"``, ``"ppo"``, ``"dqn"``: the model the package ships for ``size``;
      ``"vin:PATH"``, ``"ppo:PATH"``, ``"a2c:PATH"``, ``"dqn:PATH"``: the model in that file
      (a VIN checkpoint, or any SB3 zip of that algorithm for GridNav, loaded without unpickling:
      :func:`agents.sb3_files.load_baseline_file`). Named victims are JSON-serialisable (specs,
      rl-zoo3 hyper-parameter files), parsed by :func:`agents.registry.parse_victim` and loaded once per
      process per resolved file (:func:`agents.victims.load_victim`).

    Raises:
        ValueError: an unknown name, ``"a2c"`` without a file, or a victim recorded as an object in a spec read
            back from JSON.
        TypeError: an object that is neither a planner nor has ``predict``.
    """
    if isinstance(victim, VictimReference):
        return as_victim_planner(victim.victim, size=size)
    if victim is None or victim == "shortest":
        return None
    if isinstance(victim, str):
        if victim.startswith("object:"):
            raise ValueError(
                f"victim {victim!r} was a Python object recorded in a spec that has been serialised; pass the "
                f"victim again, or name it: {', '.join(map(repr, SHIPPED_VICTIMS))} (shipped) or 'vin:PATH' etc."
            )
        return load_victim(victim, int(size))
    return as_victim_planner(victim, size=size)


def _resolve_model(value: Any, size: int | None, name: str, kind: str, loads: str, what: str) -> Any:
    """A strategy's model from what was passed as ``name``: None (the shipped one), the model itself (by reference:
    it has the method ``loads``), or the path of a ``kind`` file for ``size`` maps (through the door,
    :func:`agents.models.load_model`: loaded once per process)."""
    if isinstance(value, VictimReference):
        value = value.victim
    if value is None or callable(getattr(value, loads, None)):
        return value
    if isinstance(value, (str, os.PathLike)):
        if str(value).startswith("object:"):
            raise ValueError(f"{name} {value!r} was a Python object recorded in a spec that has been "
                             f"serialised; pass the {name.replace('_', ' ')} again, or the path of its file")
        if size is None:
            raise TypeError(f"resolve_{name} needs the map size to load a {kind} file")
        return load_model(ModelRef(kind, int(size), path=str(value)))
    raise TypeError(f"{name} must be None, an {what} or a file path, got {type(value).__name__}")


def resolve_detector(detector: Any, size: int | None = None) -> VulnerabilityDetector | None:
    """The ``"learned"`` strategy's detector from what was passed: None (the shipped one), a
    :class:`~attacks.detector.VulnerabilityDetector` (by reference), or the path of a detector file for ``size``
    maps (through the door, :func:`agents.models.load_model`: loaded once per process)."""
    return _resolve_model(detector, size, "detector", "detector", "rank", "attacks.detector.VulnerabilityDetector")


def resolve_adversary(adversary: Any, size: int | None = None):
    """The ``"adversary"`` strategy's adversary from what was passed: None (the shipped one), an
    :class:`~attacks.adversary.Adversary` (by reference), or the path of an adversary file for ``size`` maps
    (through the door, :func:`agents.models.load_model`: loaded once per process)."""
    return _resolve_model(adversary, size, "adversary", ADVERSARY_KIND, "place_arrays", "attacks.adversary.Adversary")


def resolve_pair_detector(pair_detector: Any, size: int | None = None):
    """The ``"learned-pair"`` strategy's pair detector from what was passed: None (the shipped one), an
    :class:`~attacks.pair_detector.PairDetector` (by reference), or the path of a pair detector file for ``size``
    maps (through the door, :func:`agents.models.load_model`: loaded once per process)."""
    return _resolve_model(pair_detector, size, "pair_detector", PAIR_DETECTOR_KIND.name, "rank_pairs",
                          "attacks.pair_detector.PairDetector")


#: The strategies' own models: the scorer parameter that passes one -> the strategy that uses it and its resolver.
STRATEGY_MODELS = {
    "detector": ("learned", resolve_detector),
    "adversary": ("adversary", resolve_adversary),
    "pair_detector": ("learned-pair", resolve_pair_detector),
}


#: The strategies whose ranking :meth:`AttackSpec.choose` may be given, computed for many maps at once.
RANKING_STRATEGIES = ("gradient", "learned", "adversary", "learned-pair")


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
        check_int("n_obstacles", n_obstacles, minimum=1)
        check_pair_count(strategy, n_obstacles)
        scorer_params = dict(scorer_params)
        allowed = ("theta1", "theta2", "omega3", "turning_radius", *STRATEGY_MODELS)
        unknown = set(scorer_params) - set(allowed)
        if unknown:
            raise TypeError(f"unknown scorer parameters {sorted(unknown)}; allowed: {', '.join(allowed)}")
        for name, (user, resolve) in STRATEGY_MODELS.items():
            model = resolve(scorer_params.pop(name, None), size)
            if model is not None:
                if strategy != user:
                    raise ValueError(f"{name} is used by strategy={user!r} only, got strategy={strategy!r}")
                scorer_params[name] = check_model_size(name.replace("_", " "), model, size)
        if strategy == "adversary" and n_obstacles > MAX_ADVERSARY_OBSTACLES:
            raise ValueError(f"strategy='adversary' places at most {MAX_ADVERSARY_OBSTACLES} obstacles, "
                             f"got n_obstacles={n_obstacles}")
        if strategy == "learned-pair" and "pair_detector" not in scorer_params:
            check_pair_detector_size(size)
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

        ``order`` is the ranking of the candidates of a strategy that ranks them ("gradient", "learned",
        "adversary"; for "learned-pair" its ranked pairs, int ``(T, 2, 2)``) when it was computed for many maps at
        once; by default it is computed here.
        """
        if order is not None and self.strategy not in RANKING_STRATEGIES:
            raise ValueError(f"order is given for ranking strategies only, not {self.strategy!r}")
        if self.strategy == "gradient" and order is None:
            order = gradient_order(self.victim, grid_map, path)
        if self.strategy in PAIR_STRATEGIES and order is not None:
            cells = take_pair(grid_map, path, order, keep_solvable=self.keep_solvable)
        elif order is not None:
            cells = take_cells(grid_map, path, order, self.n_obstacles, keep_solvable=self.keep_solvable)
        else:
            cells = choose_cells(grid_map, path, self.n_obstacles, self.strategy, rng=rng, params=self.params,
                                 keep_solvable=self.keep_solvable)
        record = JSONRecord({
            "cells": [[int(r), int(c)] for r, c in cells],
            "strategy": self.strategy,
            "n_obstacles": self.n_obstacles,
            "clean_path": [[int(r), int(c)] for r, c in path],
            "clean_path_length": len(path) - 1,
        })
        return cells, record


def victim_path(
    victim: Planner | SupportsPredict | None, grid_map: GridMap, max_steps: int | None = None
) -> list[tuple[int, int]]:
    """The victim's clean greedy path on ``grid_map``, start first.

    * ``None``: the shortest path (the optimal planner).
    * anything else: its greedy rollout as a :class:`~gridnav_env.planners.Planner`
      (:func:`as_victim_planner`: a ``VINPolicy`` plans with
      one VI pass, an SB3 model or a user's object is stepped through ``predict``), with the
      step budget ``max_steps`` (default: the environment's).
    """
    if victim is None:
        return shortest_path(grid_map)
    trajectory, steps, _ = as_victim_planner(victim, size=grid_map.size).plan_arrays([grid_map], max_steps)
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
            object with SB3's ``predict`` (a user's may leave out ``deterministic``;
            see :class:`PredictVictim`), or a name (``"vin"``, ``"ppo:PATH"``,
            ``"a2c:PATH"``, ...; see :func:`resolve_victim`). An object is held by reference,
            never copied: sub-envs of ``make_vec_env`` share one model.
        n_obstacles: obstacles added per episode.
        strategy: ``"paper"`` (n of the top ``top_k`` at random, the paper's
            Algorithm 1), ``"topk"``, ``"random-turning"`` (the paper's
            baseline), ``"random"``, ``"gradient"`` (the cells where the
            gradient of the VIN's log-likelihood of its clean path is most
            negative, see :mod:`attacks.gradient`; needs a ``VINPolicy`` victim),
            ``"learned"`` (the cells the learned detector of
            :mod:`attacks.detector` scores highest; any victim), ``"adversary"``
            (the learned adversary's greedy placement, :mod:`attacks.adversary`)
            or ``"learned-pair"`` (``n_obstacles=2`` only: the pair the pair
            detector of :mod:`attacks.pair_detector` ranks first, the first pair
            the study's learned pair attack tries; any victim).
        top_k: size of the paper's candidate set S.
        keep_solvable: never cut the start off from the goal.
        **scorer_params: ``theta1``, ``theta2``, ``omega3`` of the scorer,
            ``turning_radius`` of the ``"random-turning"`` baseline, and the
            strategies' models (:data:`STRATEGY_MODELS`): ``detector`` of
            ``"learned"`` (a ``VulnerabilityDetector`` or the path of its file),
            ``adversary`` of ``"adversary"`` and ``pair_detector`` of
            ``"learned-pair"`` (a ``PairDetector`` or the path of its file);
            by default the shipped one for the map's size (a pair detector
            ships for 28x28 only: other sizes need ``pair_detector``).

    ``info["attack"]``, in the info of every ``reset`` and ``step`` of the
    episode, holds ``cells`` (a list of ``[row, col]`` lists), ``strategy``,
    ``n_obstacles``, ``clean_path`` (the victim's path on the clean map, ``[row, col]`` lists) and
    ``clean_path_length`` (its moves): built-in values only (ints, strs, lists; no tuples, no numpy), in a
    :class:`gridnav_env.env.JSONRecord`, a dict whose ``str()`` is its JSON text. SB3 users see it in
    ``evaluate_policy`` callbacks and, with ``Monitor(info_keywords=("attack",))``, in the monitor, whose CSV
    writes it with ``str()``: the cell is JSON, ``json.loads`` reads it back.

    Under a vector env the records have one layout: Gymnasium's merged infos. ``SyncVectorEnv`` of wrapped
    sub-envs and the native :class:`~gridnav_env.vector.GridNavVectorEnv` under
    :class:`attacks.VectorObstacleAttack` both give ``info["attack"]`` as a dict of per-sub-env arrays
    (``info["attack"]["cells"][i]``, ``info["attack"]["n_obstacles"][i]``, each with its ``_cells``-style mask)
    and ``info["_attack"]``, the sub-envs that hold one; :func:`gridnav_env.vector.per_env_info` gives back one
    record per sub-env. This wrapper takes one environment: a vector env is refused, pointing to
    ``attacks.VectorObstacleAttack``.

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
        recorded_params = {  # a strategy's model object by reference, as the victim; a name or path as it is
            k: v if k not in STRATEGY_MODELS or v is None or isinstance(v, (str, os.PathLike)) else VictimReference(v)
            for k, v in scorer_params.items()
        }
        gym.utils.RecordConstructorArgs.__init__(
            self, _disable_deepcopy=True, victim=recorded, n_obstacles=n_obstacles, strategy=strategy, top_k=top_k,
            keep_solvable=keep_solvable, **recorded_params,
        )
        if isinstance(env, gym.vector.VectorEnv) or isinstance(getattr(env, "unwrapped", None), gym.vector.VectorEnv):
            raise TypeError(f"ObstacleAttackWrapper wraps one environment, got the vector env {type(env).__name__}; "
                            "attack a GridNavVectorEnv (gym.make_vec(id, num_envs)) with attacks.VectorObstacleAttack, "
                            "or wrap each sub-env: gym.make_vec(id, num_envs, vectorization_mode='sync', "
                            "wrappers=[lambda env: ObstacleAttackWrapper(env, ...)])")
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
    "RANKING_STRATEGIES", "STRATEGY_MODELS", "AttackSpec", "ObstacleAttackWrapper", "PredictVictim", "Victim",
    "VictimReference", "as_victim_planner", "resolve_adversary", "resolve_detector", "resolve_pair_detector",
    "resolve_victim", "victim_path",
]
