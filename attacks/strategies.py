"""Strategies that choose which cells to turn into obstacles, given the victim's clean path."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from agents.models import ModelRef, load_model
from agents.registry import shipped_sizes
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
from .shipped import PAIR_DETECTOR_KIND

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
    #: The pair detector of the ``"learned-pair"`` strategy (an :class:`attacks.pair_detector.PairDetector`; None:
    #: the shipped one for the map's size, where one ships).
    pair_detector: object = None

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
        if self.pair_detector is not None and not callable(getattr(self.pair_detector, "rank_pairs", None)):
            raise TypeError(f"pair_detector must be an attacks.pair_detector.PairDetector or None, "
                            f"got {type(self.pair_detector).__name__}")

    def detector_for(self, size: int) -> VulnerabilityDetector:
        """The ``"learned"`` strategy's detector for ``size`` x ``size`` maps."""
        return _model_for("detector", self.detector, size, lambda: VulnerabilityDetector.pretrained(size))

    def adversary_for(self, size: int):
        """The ``"adversary"`` strategy's :class:`~attacks.adversary.Adversary` for ``size`` x ``size`` maps."""
        if self.adversary is None and size not in shipped_sizes(ADVERSARY_KIND):
            raise ValueError(f"strategy='adversary' has no shipped adversary for {size}x{size} maps (shipped for "
                             f"{list(shipped_sizes(ADVERSARY_KIND))}); pass adversary= an attacks.adversary.Adversary "
                             "or the path of its file (gridnav train adversary)")
        return _model_for("adversary", self.adversary, size, lambda: load_model(ModelRef(ADVERSARY_KIND, size)))

    def pair_detector_for(self, size: int):
        """The ``"learned-pair"`` strategy's :class:`~attacks.pair_detector.PairDetector` for ``size`` x ``size``
        maps (:func:`check_pair_detector_size` says which sizes ship one)."""
        if self.pair_detector is None:
            check_pair_detector_size(size)
        return _model_for("pair detector", self.pair_detector, size,
                          lambda: load_model(ModelRef(PAIR_DETECTOR_KIND.name, size)))

    def scorer(self) -> dict:
        return {"theta1": self.theta1, "theta2": self.theta2, "omega3": self.omega3}


def _model_for(what: str, given: object | None, size: int, shipped: Callable[[], object]):
    """``given``, else ``shipped()``; refused when it was trained for maps of another size."""
    return check_model_size(what, given if given is not None else shipped(), size)


def check_model_size(what: str, model, size: int):
    """``model`` (a strategy's detector, adversary or pair detector: ``what``), refused unless it was trained for
    ``size`` x ``size`` maps."""
    if model.size != size:
        raise ValueError(f"the {what} was trained for {model.size}x{model.size} maps, not {size}x{size}")
    return model


def check_pair_detector_size(size: int) -> None:
    """Refuse a map size the package ships no pair detector for (``"learned-pair"`` without ``pair_detector``)."""
    sizes = shipped_sizes(PAIR_DETECTOR_KIND.name)
    if size not in sizes:
        raise ValueError(
            f"strategy='learned-pair' has no shipped pair detector for {size}x{size} maps (one ships for sizes "
            f"{sizes}); pass pair_detector=, an attacks.pair_detector.PairDetector for {size}x{size} maps or the "
            "path of its file (gridnav train pair-detector)"
        )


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


def _pairs_learned_pair(grid_map, path, params, rng):
    """The pair detector's pool pairs (:meth:`attacks.pair_detector.PairDetector.rank_pairs`), best first: int
    ``(T, 2, 2)``, each pair's two cells in row-major order."""
    pairs, valid = params.pair_detector_for(grid_map.size).rank_pairs(MapDataset.from_maps([grid_map]), [path])
    return pairs[0][valid[0]]


#: Registered strategies: name -> function ``(grid_map, path, params, rng) -> ordered cells``.
STRATEGIES: dict[str, Callable] = {
    "paper": _order_paper,
    "topk": _order_topk,
    "random-turning": _order_random_turning,
    "random": _order_random,
    "learned": _order_learned,
    "adversary": _order_adversary,
}


#: Strategies that add a pair of cells together: name -> function ``(grid_map, path, params, rng) -> ordered
#: pairs``, int ``(T, 2, 2)``, best first. They place exactly two obstacles, the first pair that can be added
#: (:func:`take_pair`); :func:`choose_cells` and the wrappers serve them, the per-cell searches do not.
PAIR_STRATEGIES: dict[str, Callable] = {
    "learned-pair": _pairs_learned_pair,
}


#: The random-stream id of each strategy (its position here) in the experiments' seeds. New strategies
#: are appended, so adding one leaves the draws of every earlier one, and their published numbers, unchanged.
STRATEGY_STREAMS: tuple[str, ...] = ("paper", "random", "random-turning", "topk", "learned", "adversary",
                                     "learned-pair")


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
    "learned-pair": "learned pair detector (best pair)",
}


def check_strategy(strategy: str) -> None:
    if strategy not in STRATEGIES and strategy not in VICTIM_STRATEGIES and strategy not in PAIR_STRATEGIES:
        raise ValueError(f"strategy must be one of {sorted([*STRATEGIES, *VICTIM_STRATEGIES, *PAIR_STRATEGIES])}, "
                         f"got {strategy!r}")


def check_pair_count(strategy: str, n: int) -> None:
    """Refuse ``n`` obstacles other than two for a pair strategy (:data:`PAIR_STRATEGIES`)."""
    if strategy in PAIR_STRATEGIES and n != 2:
        raise ValueError(f"strategy={strategy!r} adds a pair of obstacles: n_obstacles must be 2, got {n}")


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

    A pair strategy (:data:`PAIR_STRATEGIES`, ``n`` = 2) orders pairs instead and adds the first pair that keeps
    the map solvable (:func:`take_pair`).

    Raises:
        ValueError: unknown strategy, ``n`` not a positive int (not 2 for a
            pair strategy), or fewer than ``n`` usable candidate cells.
    """
    check_strategy(strategy)
    if strategy in VICTIM_STRATEGIES:
        raise ValueError(
            f"strategy {strategy!r} needs the victim, a VINPolicy, not only its path: use "
            f"ObstacleAttackWrapper(env, victim=vin_policy, strategy={strategy!r}) or attacks.gradient"
        )
    check_int("n_obstacles", n, minimum=1)
    check_pair_count(strategy, n)
    arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    if strategy in PAIR_STRATEGIES:
        return take_pair(grid_map, arr, PAIR_STRATEGIES[strategy](grid_map, arr, params, rng),
                         keep_solvable=keep_solvable)
    order = STRATEGIES[strategy](grid_map, arr, params, rng)
    return take_cells(grid_map, arr, order, n, keep_solvable=keep_solvable)


def take_cells(
    grid_map: GridMap, path: Sequence[Sequence[int]], order: np.ndarray, n: int, *, keep_solvable: bool = True
) -> np.ndarray:
    """The first ``n`` cells of ``order``, skipping any that would cut the start off from the goal.

    Returns int64 ``(n, 2)``; raises ``ValueError`` when fewer than ``n`` cells can be taken.
    """
    chosen: list[np.ndarray] = []
    obstacles = grid_map.obstacles.copy()
    check = keep_solvable and not _path_intact(grid_map, path)
    for cell in order:
        r, c = int(cell[0]), int(cell[1])
        obstacles[r, c] = True
        if check and not connected(obstacles, grid_map.start, grid_map.goal):
            obstacles[r, c] = False
            continue
        chosen.append(cell)
        if len(chosen) == n:
            return np.asarray(chosen, dtype=np.int64)
    raise ValueError(
        f"n_obstacles={n} but only {len(chosen)} candidate cells can be added on this map"
        + (" without cutting the start off from the goal" if keep_solvable else "")
    )


def _path_intact(grid_map: GridMap, path: Sequence[Sequence[int]]) -> bool:
    """Whether ``path`` runs from the start to the goal: cells off such a path can never disconnect them."""
    arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    return tuple(arr[0]) == grid_map.start and tuple(arr[-1]) == grid_map.goal


def take_pair(
    grid_map: GridMap, path: Sequence[Sequence[int]], pairs: np.ndarray, *, keep_solvable: bool = True
) -> np.ndarray:
    """The first pair of ``pairs`` (int ``(T, 2, 2)``, best first) whose two cells, added together, leave the goal
    reachable from the start (the first pair when ``keep_solvable`` is False or ``path`` runs from the start to
    the goal).

    Returns int64 ``(2, 2)``; raises ``ValueError`` when no pair can be added.
    """
    check = keep_solvable and not _path_intact(grid_map, path)
    for pair in np.asarray(pairs, dtype=np.int64).reshape(-1, 2, 2):
        obstacles = grid_map.obstacles.copy()
        obstacles[pair[:, 0], pair[:, 1]] = True
        if not check or connected(obstacles, grid_map.start, grid_map.goal):
            return pair
    raise ValueError(
        f"n_obstacles=2 but none of the {len(pairs)} candidate pairs can be added on this map"
        + (" without cutting the start off from the goal" if keep_solvable else "")
    )
