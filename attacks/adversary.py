"""A learned adversary: a fully convolutional policy that places obstacles, trained with MaskablePPO.

The network (:class:`AdversaryNet`) reads the attack env's five channels
(:data:`attacks.adversary_env.CHANNELS`) and gives one logit per cell, so
the policy is as wide as the map and needs no dense layer over cells: four
3x3 convolutions with dilations 1, 2, 4 and 8 (a 31-cell receptive field,
the whole 28x28 map from any cell) and a 1x1 convolution to the logits.
The critic reads the mean- and max-pooled features.

* :func:`attacks.adversary_training.train_adversary` trains it with
  sb3-contrib's ``MaskablePPO`` on :class:`~attacks.adversary_env.ObstacleAttackEnv`.
* :class:`Adversary` plays a trained network against any victim on a batch
  of maps: greedy (one victim query a map: the attacked rollout) or the
  best of ``tries`` sampled placements (``tries`` queries).

The shipped file is read with ``weights_only=True``: no pickled code.
"""

from __future__ import annotations

import json
import os

import numpy as np
import torch
from torch import nn

from agents.learned import load_torch_file, save_torch_file
from agents.models import ModelRef, load_model
from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset

from .evaluation import CleanRuns, rollout_outcomes
from .scoring import candidate_masks
from .settings import ADVERSARY_CHANNELS as CHANNELS
from .settings import ADVERSARY_KIND
from .settings import MAX_ADVERSARY_OBSTACLES as MAX_OBSTACLES

#: Dilations of the four 3x3 convolutions: the receptive field is 1 + 2 * (1 + 2 + 4 + 8) = 31 cells.
DILATIONS = (1, 2, 4, 8)


class AdversaryNet(nn.Module):
    """Five channels in, one logit a cell out (see the module); ``features`` also gives the pooled trunk."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        check_int("width", width, minimum=1, maximum=512)
        self.width = int(width)
        layers: list[nn.Module] = []
        channels = len(CHANNELS)
        for d in DILATIONS:
            layers += [nn.Conv2d(channels, width, 3, padding=d, dilation=d), nn.ReLU()]
            channels = width
        self.trunk = nn.Sequential(*layers)
        self.logit = nn.Conv2d(width, 1, 1)

    def features(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(logits (B, H * W), pooled (B, 2 * width))`` of float observations ``(B, 5, H, W)``."""
        h = self.trunk(obs)
        pooled = torch.cat((h.mean(dim=(2, 3)), h.amax(dim=(2, 3))), dim=1)
        return self.logit(h).flatten(1), pooled

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.features(obs)[0]


def attack_observations(maps: MapDataset, paths) -> tuple[np.ndarray, np.ndarray]:
    """The attack env's first observation of every map (float32 ``(N, 5, H, W)``, nothing placed) and its allowed
    cells (bool ``(N, H * W)``: the attack's candidates), against the victim's clean ``paths``."""
    paths = [np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in paths]
    count, h, w = maps.obstacles.shape
    base = np.zeros((count, len(CHANNELS), h, w), dtype=np.float32)
    rows = np.arange(count)
    base[:, 0] = maps.obstacles
    base[rows, 2, maps.goals[:, 0], maps.goals[:, 1]] = 1
    base[rows, 3, maps.starts[:, 0], maps.starts[:, 1]] = 1
    for i, path in enumerate(paths):
        base[i, 4, path[:, 0], path[:, 1]] = 1
    return base, candidate_masks(maps.obstacles, maps.starts, maps.goals, paths).reshape(count, -1)


class Adversary:
    """A trained :class:`AdversaryNet` that attacks any victim on a batch of maps."""

    def __init__(self, net: AdversaryNet, size: int, n_obstacles: int, metadata: dict | None = None) -> None:
        self.net = net.eval()
        self.size, self.n_obstacles = int(size), int(n_obstacles)
        self.metadata = dict(metadata or {})

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Adversary":
        """Read an adversary file written by :meth:`save` (``weights_only=True``: no code runs)."""
        blob = load_torch_file(path, repr(str(path)), "adversary file")
        if not isinstance(blob, dict) or blob.get("kind") != ADVERSARY_KIND or "state_dict" not in blob:
            raise ValueError(f"{str(path)!r} is not a gridnav adversary file (no kind {ADVERSARY_KIND!r})")
        try:
            meta = json.loads(blob["metadata"])
            net = AdversaryNet(int(meta["width"]))
            net.load_state_dict(blob["state_dict"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{str(path)!r} is a damaged adversary file ({str(exc).splitlines()[0]})") from None
        if not all(torch.isfinite(p).all() for p in net.parameters()):
            raise ValueError(f"{str(path)!r} holds non-finite weights")
        return cls(net, int(meta["size"]), int(meta["n_obstacles"]), meta)

    def save(self, path: str | os.PathLike) -> None:
        meta = {**self.metadata, "size": self.size, "n_obstacles": self.n_obstacles, "width": self.net.width}
        save_torch_file({"kind": ADVERSARY_KIND, "state_dict": self.net.state_dict(),
                         "metadata": json.dumps(meta, sort_keys=True)}, path, "adversary file")

    @classmethod
    def pretrained(cls, size: int = 28) -> "Adversary":
        """The adversary the package ships for ``size`` (``attacks/checkpoints``), read through the door
        (:func:`agents.models.load_model`)."""
        return load_model(ModelRef(ADVERSARY_KIND, int(size)))

    def place(self, clean: CleanRuns, n: int | None = None, tries: int = 1,
              rng: np.random.Generator | None = None) -> np.ndarray:
        """:meth:`place_arrays` on the maps and clean paths of ``clean``."""
        return self.place_arrays(clean.maps, clean.paths, n, tries, rng)

    @torch.no_grad()
    def place_arrays(self, maps: MapDataset, paths, n: int | None = None, tries: int = 1,
                     rng: np.random.Generator | None = None) -> np.ndarray:
        """Cells ``(N, tries, n, 2)`` on ``maps`` against the victim's clean ``paths`` (one ``(L, 2)`` a map).

        The first try is greedy (the network's best cell at each step), the other ``tries - 1`` are sampled
        from its softmax. Each placement adds one cell at a time, the network seeing the cells placed so far,
        among the attack's candidates (:func:`attacks.scoring.candidate_masks`) not yet taken; so the first k
        cells of a greedy placement of n are the greedy placement of k.

        Raises:
            ValueError: ``n`` or ``tries`` out of range, maps of another size, or a map with fewer than ``n``
                candidate cells.
        """
        n = self.n_obstacles if n is None else int(n)
        check_int("n", n, minimum=1, maximum=MAX_OBSTACLES)
        check_int("tries", tries, minimum=1)
        if maps.size != self.size:
            raise ValueError(f"the adversary attacks {self.size}x{self.size} maps, got {maps.size}x{maps.size}")
        rng = np.random.default_rng(0) if rng is None else rng
        count, h, w = maps.obstacles.shape
        rows = np.arange(count)
        base, allowed0 = attack_observations(maps, paths)
        short = np.flatnonzero(allowed0.sum(axis=1) < n)
        if len(short):
            raise ValueError(f"map {int(short[0])} has fewer than n={n} candidate cells (free, off the clean path)")
        out = np.zeros((count, tries, n, 2), dtype=np.int64)
        for t in range(tries):
            obs, allowed = base.copy(), allowed0.copy()
            for k in range(n):
                logits = self.net(torch.from_numpy(obs)).numpy().astype(np.float64)
                logits[~allowed] = -np.inf
                if t == 0:
                    pick = logits.argmax(axis=1)
                else:
                    z = logits - logits.max(axis=1, keepdims=True)
                    p = np.exp(z)
                    p /= p.sum(axis=1, keepdims=True)
                    total = p.cumsum(axis=1)  # scaled by its own end, so rounding never lands past the last cell
                    pick = (total > rng.random((count, 1)) * total[:, -1:]).argmax(axis=1)
                r, c = np.divmod(pick, w)
                out[:, t, k] = np.stack((r, c), axis=1)
                obs[rows, 1, r, c] = 1
                allowed[rows, pick] = False
        return out

    def attack(self, victim, clean: CleanRuns, n: int | None = None, tries: int | np.ndarray = 1,
               rng: np.random.Generator | None = None, chunk: int = 4096) -> dict[str, np.ndarray]:
        """The adversary against ``victim`` on every map of ``clean``, with ``tries`` victim queries a map.

        ``tries`` is one budget for every map or an int array ``(N,)`` of budgets (a comparison at equal queries
        gives each map the queries another attack spent on it). The first try is the greedy placement, the
        others are sampled (:meth:`place_arrays`); each is one rollout of the victim on the attacked map.

        Returns per-map arrays, as :func:`attacks.search.first_success` counts them: ``success_steps`` and
        ``success_cost`` (some try fools under that criterion), the outcome arrays of
        :func:`attacks.evaluation.rollout_outcomes` for the chosen try (the first that fools under ``steps``,
        else the first under ``cost``, else the greedy one), ``cells`` ``(N, n, 2)`` its cells, and ``queries`` /
        ``queries_cost`` (tries until the first success under each criterion; the whole budget where none).
        """
        budget = np.broadcast_to(np.asarray(tries, dtype=np.int64), (len(clean.steps),)).copy()
        if len(budget) and budget.min() < 1:
            raise ValueError(f"tries must be at least 1 a map, got {int(budget.min())}")
        most = int(budget.max()) if len(budget) else 1
        cells = self.place(clean, n, most, rng)
        count = len(cells)
        maps, t = np.nonzero(np.arange(most)[None, :] < budget[:, None])
        outcome: dict[str, np.ndarray] = {}
        for lo in range(0, len(maps), chunk):
            sl = slice(lo, lo + chunk)
            part = rollout_outcomes(victim, clean.subset(maps[sl]), cells[maps[sl], t[sl]])
            for k, v in part.items():
                outcome.setdefault(k, []).append(v)
        res = {k: np.concatenate(v) for k, v in outcome.items()}
        out: dict[str, np.ndarray] = {}
        first = {}
        for crit in ("steps", "cost"):
            hit = res[f"success_{crit}"]
            when = np.full(count, most, dtype=np.int64)
            np.minimum.at(when, maps[hit], t[hit])
            first[crit] = when
            out[f"success_{crit}"] = when < most
        pick = np.where(first["steps"] < most, first["steps"], np.where(first["cost"] < most, first["cost"], 0))
        row = np.concatenate(([0], np.cumsum(budget)[:-1])) + pick  # each map's tries are consecutive rows
        for k, v in res.items():
            if not k.startswith("success_"):
                out[k] = v[row]
        out["cells"] = cells[np.arange(count), pick]
        out["queries"] = np.where(out["success_steps"], first["steps"] + 1, budget)
        out["queries_cost"] = np.where(out["success_cost"], first["cost"] + 1, budget)
        return out


def load_adversary_ref(ref: ModelRef) -> Adversary:
    """The ``adversary`` kind's loader (:attr:`agents.registry.ModelKind.loader`): the file of ``ref``, read anew.

    Raises:
        ValueError: not an adversary file, or one for another map size than ``ref.size``.
    """
    adversary = Adversary.load(ref.file)
    if adversary.size != ref.size:
        raise ValueError(f"{str(ref.file)!r} is an adversary for {adversary.size}x{adversary.size} maps, not "
                         f"size={ref.size}")
    return adversary


__all__ = ["ADVERSARY_KIND", "Adversary", "AdversaryNet", "DILATIONS", "attack_observations", "load_adversary_ref"]
