"""Adversarial training data: maps on which one added obstacle fools the VIN as it is now.

:class:`AdversarialAugment` is a :class:`agents.training.TrainingAugment`: before an
epoch it draws a sample of training maps, attacks the current network on the
ones it solves, and returns the attacked maps (one fooling cell added to each),
which the trainer labels with the expert's optimal trajectories on the attacked
map, from the map's own start and from random starts. So the network is shown,
on exactly the maps that fool it, what the shortest path is.

Three attacks find the cells:

* ``"oracle"``: every candidate cell alone (:func:`attacks.search.oracle_labels`):
  all the one-obstacle vulnerabilities of the sample, at about 520 queries a
  28x28 map;
* ``"learned"``: the learned detector's top 5 (:mod:`attacks.detector`), tried
  alone: about 100 times cheaper, and it finds most of them;
* ``"greedy"``: greedy search over the paper's top 20 cells
  (:func:`attacks.search.greedy_search`) for a set of ``obstacles`` cells, the
  multi-obstacle attacks of Table 1 (20 + 19 queries a map for two).

A cell (or set) counts as fooling under either criterion (``steps`` or
``cost``). Of a map's fooling cells, the ``cells_per_map`` that hurt most are
kept (no longer reaching the goal first, then the larger step increase, then
row-major order); greedy keeps its one best set per fooled map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.policy import VINPolicy
from agents.training import ADVERSARIAL_ATTACKS
from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset

from .detector import VulnerabilityDetector
from .evaluation import clean_runs
from .search import DEFAULT_TRIES, evaluate_sets, greedy_search, oracle_labels

#: Step increase recorded when the victim no longer reaches the goal (:func:`attacks.search.oracle_labels`).
UNREACHED = 999


@dataclass
class AdversarialAugment:
    """Attacked training maps for adversarial training of a VIN (see the module docstring).

    Args:
        maps: the training maps to draw from.
        sample: maps drawn (without replacement) per round.
        cells_per_map: fooling cells kept per fooled map, each its own attacked map.
        every: a round before every ``every``-th epoch (epoch 0 included).
        attack: ``"oracle"``, ``"learned"`` or ``"greedy"``.
        obstacles: cells per attacked map of the ``"greedy"`` attack (the others add one).
        seed: the draws' seed.
        detector: the ``"learned"`` attack's detector (default: the shipped one for the maps' size).
    """

    maps: MapDataset
    sample: int = 1_000
    cells_per_map: int = 3
    every: int = 1
    attack: str = "oracle"
    seed: int = 0
    detector: VulnerabilityDetector | None = None
    obstacles: int = 2

    def __post_init__(self) -> None:
        if not isinstance(self.maps, MapDataset) or len(self.maps) == 0:
            raise TypeError(f"maps must be a non-empty MapDataset, got {self.maps!r:.80}")
        for name in ("sample", "cells_per_map", "every", "obstacles"):
            value = getattr(self, name)
            check_int(name, value, minimum=1)
        if self.attack not in ADVERSARIAL_ATTACKS:
            raise ValueError(f"attack must be one of {ADVERSARIAL_ATTACKS}, got {self.attack!r}")
        if self.attack == "learned" and self.detector is None:
            self.detector = VulnerabilityDetector.pretrained(self.maps.size)
        #: Per round: (epoch, maps attacked, maps fooled, attacked maps returned).
        self.rounds: list[dict] = []

    def identity(self) -> dict:
        out = {"kind": "adversarial", "sample": int(self.sample), "cells_per_map": int(self.cells_per_map),
               "every": int(self.every), "attack": self.attack, "seed": int(self.seed), "maps": len(self.maps)}
        if self.attack == "greedy":
            out["obstacles"] = int(self.obstacles)
        return out

    def __call__(self, policy: VINPolicy, epoch: int) -> MapDataset | None:
        if epoch % self.every:
            return None
        rng = np.random.default_rng([self.seed, epoch, 0xDEF])
        idx = np.sort(rng.choice(len(self.maps), min(self.sample, len(self.maps)), replace=False))
        maps, cells = adversarial_cells(policy, self.maps[idx], self.cells_per_map, self.attack, self.detector,
                                        self.obstacles)
        self.rounds.append({"epoch": int(epoch), "attacked": int(len(idx)), "fooled": int(len(np.unique(maps))),
                            "added": int(len(maps))})
        if not len(maps):
            return None
        source = self.maps[idx[maps]]
        obstacles = source.obstacles.copy()
        rows = np.repeat(np.arange(len(cells)), cells.shape[1])
        obstacles[rows, cells[..., 0].ravel(), cells[..., 1].ravel()] = True
        out = MapDataset(obstacles, source.starts, source.goals, validate=False)
        out.metadata = {"source": "adversarial", "epoch": int(epoch), "attack": self.attack,
                        "from_maps": idx[maps].tolist()}
        return out


def adversarial_cells(
    policy: VINPolicy, maps: MapDataset, cells_per_map: int, attack: str = "oracle",
    detector: VulnerabilityDetector | None = None, obstacles: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Fooling cells of ``maps`` against ``policy``: the ``cells_per_map`` that hurt most on each fooled map
    (``"greedy"``: its fooling set of ``obstacles`` cells).

    Only maps the policy solves clean are attacked.

    Returns:
        int ``(Q,)`` map indices into ``maps`` (sorted) and int ``(Q, K, 2)`` cells, the K added obstacles
        of each attacked map (K = 1, or ``obstacles`` for ``"greedy"``).
    """
    clean = clean_runs(policy, maps)
    solved = np.flatnonzero(clean.reached)
    clean = clean.subset(solved)
    n, h, w = clean.maps.obstacles.shape
    if attack == "greedy":
        check_int("obstacles", obstacles, minimum=1)
        res = greedy_search(policy, clean, int(obstacles))
        hit = np.flatnonzero(res["success_steps"] | res["success_cost"])
        return solved[hit], res["cells"][hit]
    if attack == "oracle":
        labels = oracle_labels(policy, clean)
        fooling = labels["success_steps"] | labels["success_cost"]
        which, rows, cols = np.nonzero(fooling)
        harm = labels["step_increase"][which, rows, cols].astype(np.int64)
    elif attack == "learned":
        if detector is None:
            raise ValueError("attack 'learned' needs a detector")
        top, valid = detector.rank(clean.maps, clean.paths, DEFAULT_TRIES)
        which, t = np.nonzero(valid)
        cells = top[which, t]
        res = evaluate_sets(policy, clean, which, cells[:, None, :])
        hit = res["success_steps"] | res["success_cost"]
        which, rows, cols = which[hit], cells[hit, 0], cells[hit, 1]
        harm = np.where(res["reached_after"][hit], res["step_increase"][hit], UNREACHED)
    else:
        raise ValueError(f"attack must be one of {ADVERSARIAL_ATTACKS}, got {attack!r}")
    order = np.lexsort((rows * w + cols, -harm, which))
    which, rows, cols = which[order], rows[order], cols[order]
    first = np.ones(len(which), dtype=bool)
    first[1:] = which[1:] != which[:-1]
    starts = np.flatnonzero(first)
    rank = np.arange(len(which)) - starts[np.cumsum(first) - 1]
    keep = rank < cells_per_map
    return solved[which[keep]], np.stack([rows[keep], cols[keep]], axis=1)[:, None, :]


__all__ = ["AdversarialAugment", "adversarial_cells"]
