"""Strategies that choose which cells to turn into obstacles, given the victim's clean path."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from agents.models import ModelRef, load_model
from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset
from gridnav_env.grid import GridMap, connected

from .detector import VulnerabilityDetector
from .scoring import (
    DEFAULT_OMEGA3,
    DEFAULT_THETA1,
    DEFAULT_THETA2,
    candidate_mask,
    check_scorer_params,
    rank_candidates,
    turning_points,
    vulnerability_scores,
)
from .settings import ADVERSARY_KIND, MAX_ADVERSARY_OBSTACLES

#: Default Chebyshev radius around turning points of the ``"random-turning"`` baseline.
DEFAULT_TURNING_RADIUS = 2


@dataclass(frozen=True)
class AttackParams:
    """Everything a strategy may use besides the map and the path."""

    top_k: int = 5
    theta1: float = DEFAULT_THETA1
    theta2: float = DEFAULT_THETA2
    omega3: float = DEFAULT_OMEGA3
    turning_radius: int = DEFAULT_TURNING_RADIUS
    #: The detector of the ``"learned"`` strategy (None: the shipped one for the map's size).
    detector: VulnerabilityDetector | None = None
    #: The adversary of the ``"adversary"`` strategy (an :class:`attacks.adversary.Adversary`; None: the shipped
    #: one for the map's size).
    adversary: object | None = None

    def __post_init__(self) -> None:
        check_int("top_k", self.top_k, minimum=1)
        check_scorer_params(self.theta1, self.theta2, self.omega3)
        r = self.turning_radius
        check_int("turning_radius", r, minimum=1)
        if self.detector is not None and not isinstance(self.detector, VulnerabilityDetector):
            raise TypeError(f"detector must be an attacks.detector.VulnerabilityDetector or None, "
                            f"got {type(self.detector).__name__}")
        if self.adversary is not None and not callable(getattr(self.adversary, "place_arrays", None)):
            raise TypeError(f"adversary must be an attacks.adversary.Adversary or None, "
                            f"got {type(self.adversary).__name__}")

    def detector_for(self, size: int) -> VulnerabilityDetector:
        """The ``"learned"`` strategy's detector for ``size`` x ``size`` maps."""
        detector = self.detector if self.detector is not None else VulnerabilityDetector.pretrained(size)
        if detector.size != size:
            raise ValueError(f"the detector was trained for {detector.size}x{detector.size} maps, not {size}x{size}")
        return detector

    def adversary_for(self, size: int):
        """The ``"adversary"`` strategy's :class:`~attacks.adversary.Adversary` for ``size`` x ``size`` maps."""
        adversary = self.adversary if self.adversary is not None else load_model(ModelRef(ADVERSARY_KIND, size))
        if adversary.size != size:
            raise ValueError(f"the adversary was trained for {adversary.size}x{adversary.size} maps, not {size}x{size}")
        return adversary

    def scorer(self) -> dict:
        return {"theta1": self.theta1, "theta2": self.theta2, "omega3": self.omega3}


def _ranked(grid_map: GridMap, path: np.ndarray, params: AttackParams) -> np.ndarray:
    scores = vulnerability_scores(grid_map.obstacles, path, **params.scorer())
    return rank_candidates(scores, candidate_mask(grid_map, path))


def _order_paper(grid_map, path, params, rng):
    """The paper's Algorithm 1: the top-k cells in random order, then the rest by score."""
    ranked = _ranked(grid_map, path, params)
    head = ranked[: params.top_k]
    return np.concatenate([head[rng.permutation(len(head))], ranked[params.top_k :]])


def _order_topk(grid_map, path, params, rng):
    """The best cells by score."""
    return _ranked(grid_map, path, params)


def _order_random(grid_map, path, params, rng):
    """Candidate cells in uniformly random order."""
    cells = np.argwhere(candidate_mask(grid_map, path))
    return cells[rng.permutation(len(cells))]


def _order_random_turning(grid_map, path, params, rng):
    """The paper's baseline: random candidates within ``turning_radius`` of a turning point.

    Near-path cells (within the radius of any path cell) follow when there
    are not enough, then every other candidate, each group in random order.
    """
    mask = candidate_mask(grid_map, path)
    cells = np.argwhere(mask)
    turns = np.asarray(turning_points(path), dtype=np.int64).reshape(-1, 2)
    anchors = turns if len(turns) else path
    near_turn = np.abs(cells[:, None] - anchors[None]).max(axis=2).min(axis=1) <= params.turning_radius
    near_path = np.abs(cells[:, None] - path[None]).max(axis=2).min(axis=1) <= params.turning_radius
    groups = [cells[near_turn], cells[~near_turn & near_path], cells[~near_turn & ~near_path]]
    return np.concatenate([g[rng.permutation(len(g))] for g in groups])


def _order_learned(grid_map, path, params, rng):
    """Candidate cells by the learned detector's score (:mod:`attacks.detector`), best first."""
    detector = params.detector_for(grid_map.size)
    cells, valid = detector.rank(MapDataset.from_maps([grid_map]), [path])
    return cells[0][valid[0]]


def _order_adversary(grid_map, path, params, rng):
    """The learned adversary's greedy placement (:mod:`attacks.adversary`): its cells in the order it places them
    (the first n are its n-obstacle attack)."""
    adversary = params.adversary_for(grid_map.size)
    return adversary.place_arrays(MapDataset.from_maps([grid_map]), [path], MAX_ADVERSARY_OBSTACLES)[0, 0]


#: Registered strategies: name -> function ``(grid_map, path, params, rng) -> ordered cells``.
STRATEGIES: dict[str, Callable] = {
    "paper": _order_paper,
    "topk": _order_topk,
    "random-turning": _order_random_turning,
    "random": _order_random,
    "learned": _order_learned,
    "adversary": _order_adversary,
}


#: The random-stream id of each strategy (its position here) in the experiments' seeds. New strategies
#: are appended, so adding one leaves the draws of every earlier one, and their published numbers, unchanged.
STRATEGY_STREAMS: tuple[str, ...] = ("paper", "random", "random-turning", "topk", "learned", "adversary")


def strategy_stream(strategy: str) -> int:
    """The stream id of ``strategy`` (:data:`STRATEGY_STREAMS`)."""
    return STRATEGY_STREAMS.index(strategy)


#: Strategies that need the victim itself, not only its path: name -> what they do.
#: They are served by :class:`~attacks.ObstacleAttackWrapper` (and their own
#: modules), not by :func:`choose_cells`.
VICTIM_STRATEGIES: dict[str, str] = {
    "gradient": "cells by the gradient of a VIN victim's log-likelihood of its path (attacks.gradient)",
}


#: Names of the strategies in tables and figures.
STRATEGY_LABELS: dict[str, str] = {
    "paper": "paper method (n of top-5)",
    "topk": "top-n by score",
    "random-turning": "random near turning points",
    "random": "random candidate",
    "learned": "learned detector (top-n)",
    "adversary": "learned adversary (greedy)",
}


def check_strategy(strategy: str) -> None:
    if strategy not in STRATEGIES and strategy not in VICTIM_STRATEGIES:
        raise ValueError(f"strategy must be one of {sorted([*STRATEGIES, *VICTIM_STRATEGIES])}, got {strategy!r}")


def choose_cells(
    grid_map: GridMap,
    path: Sequence[Sequence[int]],
    n: int,
    strategy: str = "paper",
    *,
    rng: np.random.Generator,
    params: AttackParams = AttackParams(),
    keep_solvable: bool = True,
) -> np.ndarray:
    """Choose ``n`` cells to add as obstacles on ``grid_map`` against the victim path ``path``.

    The strategy orders the candidate cells (free, not on the path, not the
    start or goal); cells are taken in that order, skipping any that would
    cut the start off from the goal when ``keep_solvable`` is True.

    Returns:
        int64 ``(n, 2)``.

    Raises:
        ValueError: unknown strategy, ``n`` not a positive int, or fewer than
            ``n`` usable candidate cells.
    """
    check_strategy(strategy)
    if strategy in VICTIM_STRATEGIES:
        raise ValueError(
            f"strategy {strategy!r} needs the victim, a VINPolicy, not only its path: use "
            f"ObstacleAttackWrapper(env, victim=vin_policy, strategy={strategy!r}) or attacks.gradient"
        )
    check_int("n_obstacles", n, minimum=1)
    arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    order = STRATEGIES[strategy](grid_map, arr, params, rng)
    return take_cells(grid_map, arr, order, n, keep_solvable=keep_solvable)


def take_cells(
    grid_map: GridMap, path: Sequence[Sequence[int]], order: np.ndarray, n: int, *, keep_solvable: bool = True
) -> np.ndarray:
    """The first ``n`` cells of ``order``, skipping any that would cut the start off from the goal.

    Returns int64 ``(n, 2)``; raises ``ValueError`` when fewer than ``n`` cells can be taken.
    """
    arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    chosen: list[np.ndarray] = []
    obstacles = grid_map.obstacles.copy()
    path_intact = tuple(arr[0]) == grid_map.start and tuple(arr[-1]) == grid_map.goal
    for cell in order:
        r, c = int(cell[0]), int(cell[1])
        obstacles[r, c] = True
        # Cells off an intact start-to-goal path can never disconnect it.
        if keep_solvable and not path_intact and not connected(obstacles, grid_map.start, grid_map.goal):
            obstacles[r, c] = False
            continue
        chosen.append(cell)
        if len(chosen) == n:
            return np.asarray(chosen, dtype=np.int64)
    raise ValueError(
        f"n_obstacles={n} but only {len(chosen)} candidate cells can be added on this map"
        + (" without cutting the start off from the goal" if keep_solvable else "")
    )
