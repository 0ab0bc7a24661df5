"""A learned pair attack: which two added obstacles fool the planner, proposed from one map.

The exhaustive pair oracle (:func:`attacks.search.oracle_pairs`) tries every pair of a map's candidate cells,
about 120,000 victim queries at 28x28. The pair detector proposes pairs instead, best first, so that a handful
of queries finds what the oracle finds.

*The pool.* A pair is drawn from the single-cell detector's (:class:`attacks.detector.VulnerabilityDetector`)
``pool_size`` best cells of the map, the *pool* (32 by default: 496 pairs). A pair outside the pool is never
proposed; how much of the oracle that costs is measured, not assumed (``docs/results/beyond.md``).

*The network* (:class:`PairDetectorNet`) reads the single-cell detector's input channels
(:data:`attacks.detector.FEATURES`) and its two log-probability maps, runs a fully convolutional trunk to an
``embed``-channel vector at every cell, and scores a pair ``(a, b)`` with a small MLP over ``e_a + e_b``,
``e_a * e_b`` (symmetric in the two cells) and the pair's geometry (its row and column offsets and Chebyshev
distance): one logit per success criterion (:data:`attacks.settings.HEADS`).

*The labels* are exact: every pool pair of every training map is judged by the victim
(:func:`pool_labels`; with a :class:`~agents.VINPolicy` on the numba kernel through the bit-exact pair kernel
of :mod:`attacks.pairs`). Training is listwise, as the single-cell detector's: per map and head, the negative
log-probability that a softmax over the map's pool pairs picks a fooling pair.
"""

from __future__ import annotations

import io
import json
import os
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.models import ModelRef
from agents.policy import VINPolicy, save_torch_file
from agents.vi_kernel import KernelWeights
from gridnav_env.checks import check_int
from gridnav_env.datasets import MapDataset

from .detector import (
    FEATURES,
    ShippedModel,
    VulnerabilityDetector,
    build_checked_net,
    candidate_log_softmax,
    check_dilations,
    detector_features,
    load_sized,
    read_checkpoint,
    read_map_ids,
)
from .evaluation import CleanRuns
from .pairs import FixedActionMaps, pair_action_maps
from .search import evaluate_sets
from .settings import DEFAULT_POOL_SIZE, HEADS, MAX_DETECTOR_WIDTH, MAX_EMBED, MAX_POOL_SIZE

#: The floor that stands in for ``-inf`` (a cell off the candidates) in the log-probability input channels.
LOGP_FLOOR = -30.0

#: Input channels: the single-cell detector's features, then its log-probability per head (scaled to ``[-1, 0]``).
INPUTS = (*FEATURES, *(f"detector_logp_{h}" for h in HEADS))

#: Geometry features of a pair: the absolute row and column offsets and the Chebyshev distance (each over the
#: map side), and whether the two cells touch.
GEOMETRY = ("row_offset", "column_offset", "chebyshev", "adjacent")

CHECKPOINT_KIND = "gridnav-pair-detector"
CHECKPOINT_VERSION = 1
NET_SETTINGS = ("in_channels", "width", "embed", "dilations")


def pool_pairs(pool_size: int) -> np.ndarray:
    """int ``(M, 2)``: the pairs ``i < j`` of ``pool_size`` ranked cells, ``M = P (P - 1) / 2``, ordered by
    ``i + j`` then ``i`` (pairs of better-ranked cells first: the order of the pool alone, without the network)."""
    check_int("pool_size", pool_size, minimum=2, maximum=MAX_POOL_SIZE)
    a, b = np.triu_indices(pool_size, 1)
    order = np.lexsort((a, a + b))
    return np.stack([a[order], b[order]], axis=1).astype(np.int64)


def detector_pools(
    detector: VulnerabilityDetector, maps: MapDataset, paths: Sequence[np.ndarray], pool_size: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each map's pool and the pair network's input.

    Returns:
        ``(cells, valid, inputs)``: int ``(N, P, 2)`` the detector's ``pool_size`` best cells (its own ranking,
        ties in row-major order), bool ``(N, P)`` (False past a map's candidates) and float32 ``(N, len(INPUTS),
        H, W)`` the network's input channels.
    """
    check_int("pool_size", pool_size, minimum=2, maximum=MAX_POOL_SIZE)
    feats = detector_features(detector.reference, maps, paths)
    n, _, h, w = feats.shape
    logp = np.empty((n, len(HEADS), h, w), np.float32)
    with torch.no_grad():
        for lo in range(0, n, 256):
            x = torch.from_numpy(feats[lo : lo + 256])
            logp[lo : lo + 256] = candidate_log_softmax(detector.net(x), x[:, FEATURES.index("candidate")] > 0).numpy()
    score = logp.sum(axis=1) if detector.ranking == "both" else logp[:, HEADS.index(detector.ranking)]
    flat = -score.reshape(n, h * w)
    order = np.argsort(flat, axis=1, kind="stable")[:, :pool_size]
    valid = np.isfinite(np.take_along_axis(flat, order, axis=1))
    cells = np.where(valid[..., None], np.stack(np.divmod(order, w), axis=2), -1)
    scaled = np.maximum(logp, LOGP_FLOOR) / -LOGP_FLOOR
    return cells.astype(np.int64), valid, np.concatenate([feats, scaled], axis=1)


def pool_labels(victim, clean: CleanRuns, cells: np.ndarray, valid: np.ndarray, pairs: np.ndarray,
                threads: int | None = None) -> np.ndarray:
    """bool ``(N, M, len(HEADS))``: whether pool pair ``pairs[m]`` of map ``i`` fools ``victim``, per criterion.

    Every pair of valid cells is judged by the victim (False where a cell is missing). A
    :class:`~agents.VINPolicy` on the numba kernel is asked through :func:`attacks.pairs.pair_action_maps` (its
    action maps bit-for-bit the kernel's); any other victim plans every pair map with ``plan_arrays``.
    """
    n, p = valid.shape
    index = np.full((p, p), -1, dtype=np.int64)  # pool indices (i, j), i < j, to the pair's row in ``pairs``
    index[pairs[:, 0], pairs[:, 1]] = np.arange(len(pairs))
    out = np.zeros((n, len(pairs), len(HEADS)), dtype=bool)
    fast = isinstance(victim, VINPolicy) and victim.uses_numba
    weights = KernelWeights.from_vin(victim.vin) if fast else None
    threads = torch.get_num_threads() if threads is None else threads
    for i in range(n):
        have = np.flatnonzero(valid[i])
        if len(have) < 2:
            continue
        cand = cells[i, have]
        if fast:
            for found, actions in pair_action_maps(clean.maps.obstacles[i], clean.maps.goals[i], cand, weights,
                                                   threads):
                res = evaluate_sets(FixedActionMaps(actions), clean, np.full(len(found), i), cand[found],
                                    max(len(found), 1))
                _store(out[i], index, have[found], res)
        else:
            a, b = np.triu_indices(len(have), 1)
            found = np.stack([a, b], axis=1)
            res = evaluate_sets(victim, clean, np.full(len(found), i), cand[found])
            _store(out[i], index, have[found], res)
    return out


def _store(out: np.ndarray, index: np.ndarray, found: np.ndarray, res: dict) -> None:
    rows = index[found[:, 0], found[:, 1]]
    for k, h in enumerate(HEADS):
        out[rows, k] = res[f"success_{h}"]


def pair_geometry(cells: torch.Tensor, pairs: torch.Tensor, size: int) -> torch.Tensor:
    """float ``(B, M, len(GEOMETRY))`` of the pairs ``pairs`` (``(M, 2)`` pool indices) of ``cells`` ``(B, P, 2)``."""
    a, b = cells[:, pairs[:, 0]], cells[:, pairs[:, 1]]
    d = (a - b).abs().float()
    cheb = d.max(dim=2).values
    return torch.stack([d[..., 0] / size, d[..., 1] / size, cheb / size, (cheb <= 1).float()], dim=2)


class PairDetectorNet(nn.Module):
    """A per-cell embedding trunk and a symmetric pair head: :data:`INPUTS` and pool pairs in, logits out.

    The trunk is the single-cell detector's (``width``-channel 3x3 convolutions with ``dilations``, ReLU,
    residual after the first), then a 1x1 convolution to ``embed`` channels. The head is an MLP over
    ``[e_a + e_b, e_a * e_b, geometry]`` with one hidden layer of ``embed`` units.
    """

    def __init__(self, in_channels: int = len(INPUTS), width: int = 32, embed: int = 32,
                 dilations: Sequence[int] = (1, 1, 2, 4, 8, 1)) -> None:
        super().__init__()
        check_int("in_channels", in_channels, minimum=1, maximum=len(INPUTS), numpy=False)
        check_int("width", width, minimum=1, maximum=MAX_DETECTOR_WIDTH, numpy=False)
        check_int("embed", embed, minimum=1, maximum=MAX_EMBED, numpy=False)
        self.in_channels, self.width, self.embed = in_channels, width, embed
        self.dilations = check_dilations(dilations)
        self.convs = nn.ModuleList(nn.Conv2d(in_channels if i == 0 else width, width, 3, padding=d, dilation=d)
                                   for i, d in enumerate(self.dilations))
        self.to_embed = nn.Conv2d(width, embed, 1)
        self.head = nn.Sequential(nn.Linear(2 * embed + len(GEOMETRY), embed), nn.ReLU(), nn.Linear(embed, len(HEADS)))

    def embeddings(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W)`` inputs to ``(B, embed, H, W)`` cell embeddings."""
        h = F.relu(self.convs[0](x))
        for conv in self.convs[1:]:
            h = h + F.relu(conv(h))
        return self.to_embed(h)

    def forward(self, x: torch.Tensor, cells: torch.Tensor, pairs: torch.Tensor) -> torch.Tensor:
        """Logits ``(B, M, len(HEADS))`` of the pairs ``pairs`` (``(M, 2)``) of each map's pool ``cells``
        (``(B, P, 2)``, any valid cell where the pool is short: the caller masks those pairs)."""
        e = self.embeddings(x)
        b, k, h, w = e.shape
        flat = cells[..., 0].clamp(min=0) * w + cells[..., 1].clamp(min=0)  # (B, P)
        pooled = torch.gather(e.flatten(2), 2, flat[:, None, :].expand(b, k, -1)).transpose(1, 2)  # (B, P, E)
        ea, eb = pooled[:, pairs[:, 0]], pooled[:, pairs[:, 1]]
        z = torch.cat([ea + eb, ea * eb, pair_geometry(cells, pairs, h)], dim=2)
        return self.head(z)

    def config(self) -> dict:
        return {"in_channels": self.in_channels, "width": self.width, "embed": self.embed,
                "dilations": list(self.dilations)}


def pair_log_softmax(logits: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Log-softmax of ``(B, M, K)`` pair logits over each map's valid pairs (bool ``(B, M)``); ``-inf`` elsewhere."""
    masked = logits.masked_fill(~valid[..., None], float("-inf"))
    out = torch.log_softmax(masked, dim=1)
    return torch.where(valid[..., None], out, torch.full_like(out, float("-inf")))


def pair_listwise_loss(logits: torch.Tensor, valid: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean over (map, head) with a fooling pair of ``-log P(the softmax over its pool pairs picks one)``."""
    logp = pair_log_softmax(logits, valid)
    pos = labels & valid[..., None]
    hit = torch.logsumexp(logp.masked_fill(~pos, float("-inf")), dim=1)  # (B, K)
    has = pos.any(dim=1)
    if not has.any():
        return logits.sum() * 0.0
    return -hit[has].mean()


class PairDetector(ShippedModel):
    """A trained :class:`PairDetectorNet` with the single-cell detector whose pool it ranks.

    Args:
        net: the pair network.
        detector: the single-cell detector (its pool, its input channels and its reference VIN).
        pool_size: cells of the detector's ranking that pairs are drawn from.
        metadata: JSON-serialisable facts about its training.
        training_map_ids: :func:`gridnav_env.datasets.map_ids` of its training and validation maps.
    """

    KIND, NAME = "pair-detector", "pair detector"

    def __init__(self, net: PairDetectorNet, detector: VulnerabilityDetector, pool_size: int = DEFAULT_POOL_SIZE,
                 metadata: dict | None = None, training_map_ids: np.ndarray | None = None) -> None:
        if not isinstance(net, PairDetectorNet):
            raise TypeError(f"net must be a PairDetectorNet, got {type(net).__name__}")
        if not isinstance(detector, VulnerabilityDetector):
            raise TypeError(f"detector must be an attacks.VulnerabilityDetector, got {type(detector).__name__}")
        check_int("pool_size", pool_size, minimum=2, maximum=MAX_POOL_SIZE)
        self.net = net.eval()
        self.detector = detector
        self.pool_size = int(pool_size)
        self.pairs = pool_pairs(self.pool_size)
        self.size = detector.size
        self.metadata = dict(metadata or {})
        self.training_map_ids = None if training_map_ids is None else np.asarray(training_map_ids, dtype=np.uint64)

    @torch.no_grad()
    def pair_log_probabilities(self, maps: MapDataset, paths: Sequence[np.ndarray], chunk: int = 128
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(cells, valid, logp)``: each map's pool (:func:`detector_pools`) and float32 ``(N, M, len(HEADS))``
        the log-probability, per head, that pool pair ``self.pairs[m]`` is the one to try (``-inf`` where a cell
        of the pair is missing)."""
        if not isinstance(maps, MapDataset):
            raise TypeError(f"maps must be a MapDataset, got {type(maps).__name__}")
        if maps.size != self.size:
            raise ValueError(f"maps are {maps.size}x{maps.size} but this pair detector was trained for "
                             f"{self.size}x{self.size} maps")
        cells, valid, inputs = detector_pools(self.detector, maps, paths, self.pool_size)
        pairs = torch.from_numpy(self.pairs)
        pair_valid = valid[:, self.pairs[:, 0]] & valid[:, self.pairs[:, 1]]
        out = np.empty((len(maps), len(self.pairs), len(HEADS)), np.float32)
        for lo in range(0, len(maps), chunk):
            sl = slice(lo, lo + chunk)
            logits = self.net(torch.from_numpy(inputs[sl]), torch.from_numpy(cells[sl]), pairs)
            out[sl] = pair_log_softmax(logits, torch.from_numpy(pair_valid[sl])).numpy()
        return cells, valid, out

    def rank_pairs(self, maps: MapDataset, paths: Sequence[np.ndarray], k: int | None = None,
                   ranking: str = "both") -> tuple[np.ndarray, np.ndarray]:
        """Each map's pool pairs, best first by ``ranking`` (``"steps"``, ``"cost"`` or ``"both"``: the sum of the
        heads' log-probabilities); ties in :func:`pool_pairs` order.

        Returns:
            int ``(N, k, 2, 2)`` the two cells of each pair (row-major within the pair; -1 past a map's pairs)
            and bool ``(N, k)``.
        """
        check_int("k", k, minimum=1, allow_none=True, expected="None or a positive int")
        if ranking not in ("both", *HEADS):
            raise ValueError(f"ranking must be one of {('both', *HEADS)}, got {ranking!r}")
        cells, _, logp = self.pair_log_probabilities(maps, paths)
        score = logp.sum(axis=2) if ranking == "both" else logp[..., HEADS.index(ranking)]
        order = np.argsort(-score, axis=1, kind="stable")
        if k is not None:
            order = order[:, :k]
        ok = np.isfinite(np.take_along_axis(score, order, axis=1))
        chosen = self.pairs[order]  # (N, k, 2) pool indices
        rows = np.arange(len(maps))[:, None, None]
        two = cells[rows, chosen]  # (N, k, 2, 2)
        flat = two[..., 0] * self.size + two[..., 1]
        two = np.where((flat[..., :1] > flat[..., 1:])[..., None], two[..., ::-1, :], two)
        return np.where(ok[..., None, None], two, -1), ok

    # -- files -------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the pair detector with its single-cell detector's file inside, atomically (one torch file)."""
        meta = {"kind": CHECKPOINT_KIND, "format_version": CHECKPOINT_VERSION, "size": self.size,
                "net": self.net.config(), "inputs": list(INPUTS), "heads": list(HEADS), "pool_size": self.pool_size,
                **self.metadata}
        buffer = io.BytesIO()  # the single-cell detector without the ids of its own training maps (1.4 MB at 28x28)
        VulnerabilityDetector(self.detector.net, self.detector.reference, self.detector.metadata).save(buffer)
        blob = {"metadata": json.dumps(meta, sort_keys=True),
                "state_dict": {k: v.detach().cpu() for k, v in self.net.state_dict().items()},
                "detector": torch.frombuffer(bytearray(buffer.getvalue()), dtype=torch.uint8)}
        if self.training_map_ids is not None:
            blob["map_ids"] = torch.from_numpy(self.training_map_ids.view(np.int64).copy())
        save_torch_file(blob, path, "pair detector")

    @classmethod
    def load(cls, path: str | os.PathLike | io.BytesIO) -> "PairDetector":
        """Read a file written by :meth:`save`, with ``torch.load(weights_only=True)``: no code runs.

        Raises:
            ValueError: the file is not a pair detector, is damaged, or its metadata is out of bounds.
        """
        where, blob, meta = read_checkpoint(path, "pair detector", CHECKPOINT_KIND, CHECKPOINT_VERSION,
                                            {"inputs": list(INPUTS), "heads": list(HEADS)}, "pair detector checkpoint")
        settings, state, inner = meta.get("net"), blob.get("state_dict"), blob.get("detector")
        if not isinstance(state, dict) or not isinstance(inner, torch.Tensor) or inner.dtype != torch.uint8:
            raise ValueError(f"{where} is damaged: its weights or its single-cell detector are missing")
        pool = meta.get("pool_size")
        net = build_checked_net(where, "pair detector", PairDetectorNet, NET_SETTINGS, settings, state,
                                lambda: check_int("pool_size", pool, minimum=2, maximum=MAX_POOL_SIZE, numpy=False))
        detector = VulnerabilityDetector.load(io.BytesIO(inner.numpy().tobytes()),
                                              where=f"{where} (its single-cell detector)")
        if detector.size != meta.get("size"):
            raise ValueError(f"{where} is damaged: its single-cell detector is for {detector.size}x{detector.size} "
                             f"maps, its metadata says {meta.get('size')!r}")
        extra = {k: v for k, v in meta.items()
                 if k not in ("kind", "format_version", "size", "net", "inputs", "heads", "pool_size")}
        return cls(net, detector, pool, extra, read_map_ids(blob, where))

    def _repr_fields(self) -> str:
        return f"size={self.size}, pool_size={self.pool_size}"


def load_pair_detector_ref(ref: ModelRef) -> PairDetector:
    """The ``pair-detector`` kind's loader (:attr:`agents.registry.ModelKind.loader`): the file of ``ref``, anew.

    Raises:
        ValueError: not a pair detector, or one for another map size than ``ref.size``.
    """
    return load_sized(PairDetector.load, ref, "a pair detector")


def first_pair_success(victim, clean: CleanRuns, cells: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """Try the pairs ``cells[i, 0]``, ``cells[i, 1]``, ... (int ``(N, T, 2, 2)``, bool ``valid`` ``(N, T)``) on map
    ``i`` in order; per criterion, the queries until the first success.

    Returns:
        ``queries_steps``, ``queries_cost``: int ``(N,)``, the 1-based index of the first pair that succeeds
        under that criterion, 0 where none of the tries does.
    """
    maps, t = np.nonzero(valid)
    res = evaluate_sets(victim, clean, maps, cells[maps, t])
    n, tries = valid.shape
    out = {}
    for h in HEADS:
        hit = np.zeros((n, tries), dtype=bool)
        hit[maps, t] = res[f"success_{h}"]
        first = np.argmax(hit, axis=1) + 1
        out[f"queries_{h}"] = np.where(hit.any(axis=1), first, 0)
    return out


__all__ = [
    "DEFAULT_POOL_SIZE", "GEOMETRY", "INPUTS", "MAX_POOL_SIZE", "PairDetector", "PairDetectorNet",
    "detector_pools", "first_pair_success", "load_pair_detector_ref", "pair_listwise_loss", "pair_log_softmax",
    "pool_labels", "pool_pairs",
]
