"""A learned vulnerability detector: which added obstacle fools the planner, read off one map.

The exhaustive oracle (:func:`attacks.search.oracle`) finds every cell whose
obstacle fools the victim, at one query per candidate cell (about 520 a map at
28x28). The detector predicts the oracle's answer from one pass over cheap
signals, so that a handful of queries, its best cells tried one at a time,
find most of what the oracle finds.

Its input, per map (:data:`FEATURES`, one channel each):

* the map: obstacles, start, goal, the candidate cells;
* the victim's clean path and the Chebyshev distance to it;
* the paper's vulnerability score (:func:`attacks.scoring.vulnerability_scores_batch`);
* a *reference VIN*'s planning on the clean map: its value map, the margin of
  its chosen action over the runner-up at every path cell, and the gradient
  of its log-likelihood of the path with respect to the obstacle channel
  (:func:`attacks.gradient.path_gradients`).

The reference VIN is the network the detector was trained against (the shipped
VIN for the shipped detector). Against that VIN the features are white-box;
against any other victim (PPO, DQN, a VIN of another seed) the path is the
victim's own and the VIN channels come from the reference, a surrogate.

The network is a small fully convolutional net (:class:`DetectorNet`, about
60,000 parameters) with two output channels, one logit per cell for each
success criterion (``steps`` and ``cost``, :data:`attacks.evaluation.CRITERIA`).
Cells outside the candidate set (obstacles, the start, the goal, the clean
path) are never proposed: their scores are ``-inf``.
"""

from __future__ import annotations

import io
import json
import os
from typing import Callable, ClassVar, Sequence, TypeVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.learned import check_weights
from agents.models import ModelRef, load_model
from agents.policy import VINPolicy, load_torch_file, save_torch_file, torch_error_line
from agents.registry import check_model_file, shipped_sizes
from agents.vin import GOAL_VALUE, VIN
from gridnav_env.checks import check_int, check_number
from gridnav_env.datasets import MapDataset
from gridnav_env.generation import check_size

from .gradient import path_states
from .scoring import DEFAULT_OMEGA3, DEFAULT_THETA1, DEFAULT_THETA2, candidate_masks, vulnerability_scores_batch
from .settings import HEADS, MAX_DETECTOR_DROPOUT, MAX_DETECTOR_WIDTH, RANKINGS

#: The input channels of the detector, in order.
FEATURES = (
    "obstacle", "start", "goal", "candidate", "path", "path_distance", "paper_score", "value", "margin", "gradient",
    "gradient_log",
)

# The output channels, HEADS (one logit per cell for each success criterion), and how cells are ordered, RANKINGS,
# are in attacks.settings (no torch) and imported above.

#: Chebyshev distances to the path are clipped here (cells farther away look alike).
MAX_PATH_DISTANCE = 4

#: Maps per feature pass (one VIN forward and backward each).
FEATURE_CHUNK = 128

CHECKPOINT_KIND = "gridnav-vulnerability-detector"
CHECKPOINT_VERSION = 1


def _padded_cells(paths: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """All cells of all paths, concatenated, and the map of each."""
    arrs = [np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in paths]
    cells = np.concatenate([np.zeros((0, 2), np.int64), *arrs])
    return cells, np.repeat(np.arange(len(arrs)), [len(a) for a in arrs])


def path_distance(shape: tuple[int, int, int], paths: Sequence[np.ndarray], cap: int = MAX_PATH_DISTANCE) -> np.ndarray:
    """Chebyshev distance of every cell to its map's path, clipped at ``cap``: int ``(N, H, W)``.

    ``cap`` rounds of a 3x3 dilation of the path mask, as arrays.
    """
    n, h, w = shape
    cells, which = _padded_cells(paths)
    reached = np.zeros((n, h + 2, w + 2), dtype=bool)
    reached[which, cells[:, 0] + 1, cells[:, 1] + 1] = True
    dist = np.full((n, h, w), cap, dtype=np.int64)
    dist[reached[:, 1:-1, 1:-1]] = 0
    for d in range(1, cap):
        grown = reached.copy()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                grown[:, 1:-1, 1:-1] |= reached[:, 1 + dr : h + 1 + dr, 1 + dc : w + 1 + dc]
        dist[grown[:, 1:-1, 1:-1] & ~reached[:, 1:-1, 1:-1]] = d
        reached = grown
    return dist


def _vin_signals(
    vin: VIN, obstacles: np.ndarray, goals: np.ndarray, paths: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference VIN's value map, action margin on the path and path log-likelihood gradient.

    One forward and one backward pass per chunk of maps: the gradient is that of
    :func:`attacks.gradient.path_gradients` (the actions the path takes, the
    VIN's greedy action for a blocked move); the margin is the gap between the
    two largest logits at each path state, painted on its cell (0 elsewhere).
    """
    param = next(vin.parameters())
    n, h, w = obstacles.shape
    value = np.zeros((n, h, w), np.float32)
    margin = np.zeros((n, h, w), np.float32)
    grads = np.zeros((n, h, w), np.float32)
    for lo in range(0, n, FEATURE_CHUNK):
        hi = min(lo + FEATURE_CHUNK, n)
        which, cells, actions = (torch.from_numpy(a).to(param.device) for a in path_states(paths[lo:hi]))
        x0 = torch.tensor(obstacles[lo:hi], dtype=param.dtype, device=param.device).requires_grad_(True)
        g = torch.from_numpy(np.asarray(goals[lo:hi], dtype=np.int64)).to(param.device)
        with torch.enable_grad():
            goal = torch.zeros_like(x0)
            goal[torch.arange(hi - lo, device=g.device), g[:, 0], g[:, 1]] = GOAL_VALUE
            q = vin.q_map(torch.stack([x0, goal], dim=1), fold=True)
            logits = torch.einsum("ac,bchw->bahw", vin.fc.weight, q)
            at = logits[which, :, cells[:, 0], cells[:, 1]]  # (S, 8)
            logp = F.log_softmax(at, dim=1)
            used = torch.where(actions >= 0, actions, at.detach().argmax(dim=1))
            objective = logp.gather(1, used[:, None]).sum()
            (grad,) = torch.autograd.grad(objective, x0)
        top2 = at.detach().topk(2, dim=1).values
        m = np.zeros((hi - lo, h, w), np.float32)
        m[which.numpy(), cells[:, 0].numpy(), cells[:, 1].numpy()] = (top2[:, 0] - top2[:, 1]).cpu().numpy()
        value[lo:hi] = q.detach().amax(dim=1).cpu().numpy()
        margin[lo:hi] = m
        grads[lo:hi] = grad.detach().cpu().numpy()
    return value, margin, grads


def detector_features(
    reference: VINPolicy | VIN,
    maps: MapDataset,
    paths: Sequence[np.ndarray],
    *,
    theta1: float = DEFAULT_THETA1,
    theta2: float = DEFAULT_THETA2,
    omega3: float = DEFAULT_OMEGA3,
) -> np.ndarray:
    """The detector's input channels (:data:`FEATURES`) of many maps: float32 ``(N, C, H, W)``.

    Args:
        reference: the VIN whose planning signals are read (a policy or its network).
        maps: the clean maps; paths: the victim's clean path on each, start first.
        theta1, theta2, omega3: the paper's scorer settings.

    Every channel is scaled to about unit range per map where its raw scale is
    the network's business only (the value map, the gradient); the margin and
    the log-gradient keep their absolute size, which says how sure the VIN is.
    """
    vin = reference.vin if isinstance(reference, VINPolicy) else reference
    if not isinstance(vin, VIN):
        raise TypeError(f"reference must be an agents.VINPolicy or agents.vin.VIN, got {type(reference).__name__}")
    if not isinstance(maps, MapDataset):
        raise TypeError(f"maps must be a MapDataset, got {type(maps).__name__}")
    paths = [np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in paths]
    if len(paths) != len(maps):
        raise ValueError(f"paths must hold one path per map ({len(maps)}), got {len(paths)}")
    obstacles, starts, goals = maps.obstacles, maps.starts, maps.goals
    n, h, w = obstacles.shape
    rows = np.arange(n)
    out = np.zeros((n, len(FEATURES), h, w), np.float32)
    channel = {name: out[:, i] for i, name in enumerate(FEATURES)}
    channel["obstacle"][:] = obstacles
    channel["start"][rows, starts[:, 0], starts[:, 1]] = 1.0
    channel["goal"][rows, goals[:, 0], goals[:, 1]] = 1.0
    candidates = candidate_masks(obstacles, starts, goals, paths)
    channel["candidate"][:] = candidates
    cells, which = _padded_cells(paths)
    channel["path"][which, cells[:, 0], cells[:, 1]] = 1.0
    channel["path_distance"][:] = path_distance(obstacles.shape, paths) / MAX_PATH_DISTANCE
    channel["paper_score"][:] = vulnerability_scores_batch(obstacles, paths, theta1=theta1, theta2=theta2,
                                                           omega3=omega3)
    value, margin, grads = _vin_signals(vin, obstacles, goals, paths)
    free = ~obstacles
    span = np.maximum(np.abs(np.where(free, value, 0)).reshape(n, -1).max(axis=1), 1e-6)
    channel["value"][:] = np.where(free, value, 0) / span[:, None, None]
    channel["margin"][:] = np.log1p(margin)
    scale = np.maximum(np.abs(grads).reshape(n, -1).max(axis=1), 1e-12)
    channel["gradient"][:] = grads / scale[:, None, None]
    channel["gradient_log"][:] = np.sign(grads) * np.log1p(np.abs(grads))
    return out


def candidate_log_softmax(logits: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
    """Log-softmax of ``(B, K, H, W)`` logits over each map's candidate cells (bool ``(B, H, W)``); ``-inf`` elsewhere.

    A map without candidates gets ``-inf`` everywhere.
    """
    b, k, h, w = logits.shape
    masked = logits.masked_fill(~candidates[:, None], float("-inf")).reshape(b, k, h * w)
    norm = torch.logsumexp(masked, dim=2, keepdim=True)
    out = masked - torch.where(torch.isfinite(norm), norm, torch.zeros_like(norm))
    return out.reshape(b, k, h, w)


#: The most convolutions of a :class:`DetectorNet`, and the largest dilation (the largest map side). The width
#: and the dropout are bounded by :data:`attacks.settings.MAX_DETECTOR_WIDTH` and ``MAX_DETECTOR_DROPOUT``; the
#: shipped detectors have 7 convolutions of width 32, dilations up to 8, no dropout.
MAX_DETECTOR_LAYERS = 32
MAX_DILATION = 28

#: The settings of a :class:`DetectorNet` that a detector file's metadata (``"net"``) holds.
NET_SETTINGS = ("in_channels", "width", "dilations", "dropout")


def check_dilations(dilations: Sequence[int]) -> tuple[int, ...]:
    """The dilations of a detector trunk's 3x3 layers as a tuple, or ``ValueError``: 1 to
    :data:`MAX_DETECTOR_LAYERS` ints in ``1..MAX_DILATION``."""
    if (isinstance(dilations, (str, bytes)) or not 0 < len(dilations) <= MAX_DETECTOR_LAYERS
            or any(not isinstance(d, int) or isinstance(d, bool) or not 1 <= d <= MAX_DILATION for d in dilations)):
        raise ValueError(f"dilations must be 1 to {MAX_DETECTOR_LAYERS} ints in 1..{MAX_DILATION} (a larger one "
                         f"sees only the padding of a 28x28 map), got {dilations!r}")
    return tuple(int(d) for d in dilations)


class DetectorNet(nn.Module):
    """A fully convolutional scorer: :data:`FEATURES` in, one logit per cell and criterion out.

    ``width``-channel 3x3 convolutions with the given dilations (a receptive
    field of ``1 + 2 * sum(dilations)`` cells), each followed by a ReLU and,
    after the first, channel dropout (training only) and a residual
    connection; then a 1x1 convolution to ``len(HEADS)`` channels.
    """

    def __init__(self, in_channels: int = len(FEATURES), width: int = 32,
                 dilations: Sequence[int] = (1, 1, 2, 4, 8, 1, 1), dropout: float = 0.0) -> None:
        super().__init__()
        check_int("width", width, minimum=1, maximum=MAX_DETECTOR_WIDTH, numpy=False)
        dilations = check_dilations(dilations)
        check_number("dropout", dropout, minimum=0, maximum=MAX_DETECTOR_DROPOUT)
        self.in_channels, self.width, self.dilations, self.dropout = int(in_channels), int(width), dilations, dropout
        self.drop = nn.Dropout2d(dropout)
        self.convs = nn.ModuleList(
            nn.Conv2d(in_channels if i == 0 else width, width, 3, padding=d, dilation=d)
            for i, d in enumerate(dilations)
        )
        self.head = nn.Conv2d(width, len(HEADS), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W)`` features to ``(B, len(HEADS), H, W)`` logits."""
        h = F.relu(self.convs[0](x))
        for conv in self.convs[1:]:
            h = h + self.drop(F.relu(conv(h)))
        return self.head(h)

    def config(self) -> dict:
        return {"in_channels": self.in_channels, "width": self.width, "dilations": list(self.dilations),
                "dropout": self.dropout}


def read_checkpoint(path: str | os.PathLike | io.BytesIO, what: str, kind: str, version: int,
                    inputs: dict, label: str, where: str | None = None) -> tuple[str, dict, dict]:
    """``(where, blob, metadata)`` of an attack model file: read with ``torch.load(weights_only=True)``, its JSON
    metadata of kind ``kind`` and format ``version``, with the ``inputs`` entries (its channels and heads) of this
    version. ``what`` names the model in messages, ``label`` the file; ``where`` how messages name the file (its
    path by default; a buffer, such as the detector inside a pair detector's file, is best named by its caller).

    Raises:
        ValueError: one line naming the file: not a torch file, not this kind, another format or other inputs.
    """
    if where is None:
        where = "the buffer" if isinstance(path, io.BytesIO) else repr(str(path))
    if not isinstance(path, io.BytesIO):
        check_model_file(path, label)
    blob = load_torch_file(path, where, label)
    try:
        meta = json.loads(blob["metadata"])
    except Exception as exc:  # not a dict, no metadata, damaged or too deeply nested JSON
        raise ValueError(torch_error_line(exc, where, label)) from None
    if not isinstance(meta, dict) or meta.get("kind") != kind:
        found = meta.get("kind") if isinstance(meta, dict) else None
        raise ValueError(f"{where} is not a {what} (kind {found!r}, expected {kind!r})")
    if meta.get("format_version") != version:
        raise ValueError(f"{where} has format_version {meta.get('format_version')!r}; this gridnav reads {version}")
    if any(meta.get(k) != v for k, v in inputs.items()):
        raise ValueError(f"{where} was trained on other input channels or heads than this version's")
    return where, blob, meta


def build_checked_net(where: str, what: str, net_class: type[nn.Module], names: Sequence[str], settings: object,
                      state: object, check: Callable[[], None] | None = None) -> nn.Module:
    """The network of an attack model file (the detector's, the pair detector's), built, loaded and checked.

    ``settings`` (the metadata's ``net``) must be a dict of exactly ``names``; ``check`` (other metadata that
    bounds the build) runs before the network is built; the network is built from ``settings`` (its constructor
    checks their bounds before any layer exists), given ``state`` and its weights checked
    (:func:`agents.learned.check_weights`). ``where`` names the file, ``what`` the model, in every message.

    Raises:
        ValueError: one line naming the file: settings that are not those names, or out of bounds, weights that
            do not fit or are not finite or implausible.
    """
    if not isinstance(state, dict):
        raise ValueError(f"{where} is damaged: its weights are missing")
    if not isinstance(settings, dict) or sorted(settings) != sorted(names):
        raise ValueError(f"{where} is damaged: its metadata's net settings are {repr(settings)[:200]}, not a "
                         f"dict of {', '.join(names)}")
    for prefix, step in (("", check), ("net ", lambda: net_class(**settings))):
        try:
            net = step() if step is not None else None
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{where} has metadata the {what} cannot be built from: {prefix}{str(exc)[:300]}") \
                from None
    try:
        net.load_state_dict(state)
    except Exception as exc:
        raise ValueError(f"{where} has weights that do not fit the {what} ({type(exc).__name__}: {exc})") from None
    check_weights(state, where)
    return net


def read_map_ids(blob: dict, where: str) -> np.ndarray | None:
    """The ids of an attack model's training maps, kept in its file (None: not recorded).

    Raises:
        ValueError: they are there but not a 1-D int64 tensor; the message names the file and what they are.
    """
    ids = blob.get("map_ids")
    if ids is None:
        return None
    if not (isinstance(ids, torch.Tensor) and ids.dtype == torch.int64 and ids.ndim == 1):
        shown = f"a {ids.dtype} tensor of shape {tuple(ids.shape)}" if isinstance(ids, torch.Tensor) else \
            f"a {type(ids).__name__}"
        raise ValueError(f"{where} is damaged: its map_ids are {shown}, not a 1-D int64 tensor of map ids")
    return ids.numpy().view(np.uint64)


_Model = TypeVar("_Model", bound="ShippedModel")


class ShippedModel:
    """What the learned models of :mod:`attacks` share (the detectors): :meth:`pretrained`, the file the package
    ships for a size under their registry kind (:data:`KIND`), and a ``repr`` with their size and parameters."""

    #: The registry kind of the model's files (:mod:`agents.registry`), and the model's name in messages.
    KIND: ClassVar[str]
    NAME: ClassVar[str]
    size: int
    net: nn.Module

    @classmethod
    def pretrained(cls: type[_Model], size: int = 28) -> _Model:
        """The shipped model for ``size`` (trained against the shipped VIN of that size), read through the door
        (:func:`agents.models.load_model`: once per process)."""
        size = check_size(size)
        sizes = shipped_sizes(cls.KIND)
        if size not in sizes:
            raise ValueError(f"a pretrained {cls.NAME} ships for sizes {sizes}, got {size}; "
                             f"train one with `gridnav train {cls.KIND} --size SIZE`")
        return load_model(ModelRef(cls.KIND, size))

    def _repr_fields(self) -> str:
        return f"size={self.size}"

    def __repr__(self) -> str:
        params = sum(p.numel() for p in self.net.parameters())
        return f"{type(self).__name__}({self._repr_fields()}, parameters={params:,})"


def load_sized(load: Callable[[str | os.PathLike], ShippedModel], ref: ModelRef, what: str) -> ShippedModel:
    """``load(ref.file)``, refused (``ValueError``) when the model it reads is for another map size than
    ``ref.size``: the body of a kind's loader (:attr:`agents.registry.ModelKind.loader`)."""
    model = load(ref.file)
    if model.size != ref.size:
        raise ValueError(f"{str(ref.file)!r} is {what} for {model.size}x{model.size} maps, not size={ref.size}")
    return model


class VulnerabilityDetector(ShippedModel):
    """A trained :class:`DetectorNet` with its reference VIN: scores and ranks the candidate cells of maps.

    Args:
        net: the network.
        reference: the VIN whose signals it reads (:func:`detector_features`).
        metadata: JSON-serialisable facts about its training.
        training_map_ids: the ids of its training maps, kept in its file so that anyone can check
            which maps it has seen.
    """

    KIND, NAME = "detector", "detector"

    def __init__(self, net: DetectorNet, reference: VINPolicy, metadata: dict | None = None,
                 training_map_ids: np.ndarray | None = None, where: str | None = None) -> None:
        if not isinstance(net, DetectorNet):
            raise TypeError(f"net must be a DetectorNet, got {type(net).__name__}")
        if not isinstance(reference, VINPolicy):
            raise TypeError(f"reference must be an agents.VINPolicy, got {type(reference).__name__}")
        self.net = net.eval()
        self.reference = reference
        #: :func:`gridnav_env.datasets.map_ids` of the maps it was trained and validated on (None: not recorded).
        self.training_map_ids = None if training_map_ids is None else np.asarray(training_map_ids, dtype=np.uint64)
        self.size = reference.size
        self.metadata = dict(metadata or {})
        #: How :meth:`rank` orders cells by default (:data:`RANKINGS`), as chosen at training.
        self.ranking = self.metadata.get("ranking", "both")
        if self.ranking not in RANKINGS:
            source = f"{where} has metadata " if where else ""
            raise ValueError(f"{source}ranking must be one of {RANKINGS}, got {self.ranking!r}")

    @torch.no_grad()
    def log_probabilities(self, maps: MapDataset, paths: Sequence[np.ndarray], chunk: int = 256) -> np.ndarray:
        """float32 ``(N, len(HEADS), H, W)``: for each criterion, the log-probability over a map's candidate cells
        that this is the cell to try (a softmax over the candidates of each map and head).

        ``-inf`` outside each map's candidate cells.
        """
        if not isinstance(maps, MapDataset):
            raise TypeError(f"maps must be a MapDataset, got {type(maps).__name__}")
        if maps.size != self.size:
            raise ValueError(f"maps are {maps.size}x{maps.size} but this detector was trained for "
                             f"{self.size}x{self.size} maps")
        feats = detector_features(self.reference, maps, paths)
        out = np.empty((len(maps), len(HEADS), *maps.obstacles.shape[1:]), np.float32)
        for lo in range(0, len(maps), chunk):
            x = torch.from_numpy(feats[lo : lo + chunk])
            out[lo : lo + chunk] = candidate_log_softmax(self.net(x), x[:, FEATURES.index("candidate")] > 0).numpy()
        return out

    def scores(self, maps: MapDataset, paths: Sequence[np.ndarray], ranking: str | None = None) -> np.ndarray:
        """float ``(N, H, W)``: the score cells are ranked by, ``-inf`` outside the candidates.

        ``ranking``: ``"steps"`` or ``"cost"`` (that head's log-probability) or
        ``"both"`` (the sum of the two: cells both heads like come first);
        ``None``: the detector's own :attr:`ranking`.
        """
        ranking = self.ranking if ranking is None else ranking
        if ranking not in RANKINGS:
            raise ValueError(f"ranking must be one of {RANKINGS}, got {ranking!r}")
        logp = self.log_probabilities(maps, paths)
        if ranking == "both":
            return logp.sum(axis=1)
        return logp[:, HEADS.index(ranking)]

    def rank(self, maps: MapDataset, paths: Sequence[np.ndarray], k: int | None = None,
             ranking: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Each map's candidate cells, best first (ties in row-major order).

        Returns:
            int ``(N, k, 2)`` cells and bool ``(N, k)`` (False past a map's candidates).
        """
        check_int("k", k, minimum=1, allow_none=True, expected="None or a positive int")
        s = self.scores(maps, paths, ranking)
        n, h, w = s.shape
        flat = -s.reshape(n, h * w)
        order = np.argsort(flat, axis=1, kind="stable")
        if k is not None:
            order = order[:, :k]
        valid = np.isfinite(np.take_along_axis(flat, order, axis=1))
        cells = np.stack(np.divmod(order, w), axis=2)
        return np.where(valid[..., None], cells, -1), valid

    # -- files -------------------------------------------------------------------
    def save(self, path: str | os.PathLike | io.BytesIO) -> None:
        """Write the detector, its reference VIN and metadata to ``path`` atomically (one torch file), or into a
        buffer."""
        meta = {"kind": CHECKPOINT_KIND, "format_version": CHECKPOINT_VERSION, "size": self.size,
                "net": self.net.config(), "features": list(FEATURES), "heads": list(HEADS), **self.metadata}
        state = {k: v.detach().cpu() for k, v in self.net.state_dict().items()}
        blob = {"metadata": json.dumps(meta, sort_keys=True), "state_dict": state,
                "reference": self.reference.checkpoint()}
        if self.training_map_ids is not None:
            blob["map_ids"] = torch.from_numpy(self.training_map_ids.view(np.int64).copy())
        if isinstance(path, io.BytesIO):  # inside another file (a pair detector's)
            torch.save(blob, path)
            return
        save_torch_file(blob, path, "detector")

    @classmethod
    def load(cls, path: str | os.PathLike | io.BytesIO, where: str | None = None) -> "VulnerabilityDetector":
        """Read a file written by :meth:`save`, with ``torch.load(weights_only=True)``: no code runs.

        ``where``: how messages name the file (its path; a buffer is named by the caller, else "the buffer").
        A file is read anew: :func:`agents.models.load_model` keeps the one a process shares.

        Raises:
            ValueError: the file is not a detector checkpoint, or its channels differ from :data:`FEATURES`.
        """
        where, blob, meta = read_checkpoint(path, "vulnerability detector", CHECKPOINT_KIND, CHECKPOINT_VERSION,
                                            {"features": list(FEATURES), "heads": list(HEADS)}, "detector checkpoint",
                                            where)
        reference = blob.get("reference")
        if not isinstance(blob.get("state_dict"), dict) or not isinstance(reference, dict):
            raise ValueError(f"{where} is damaged: its weights or its reference VIN are missing")
        settings = meta.get("net")

        def channels() -> None:
            if settings["in_channels"] != len(FEATURES) or isinstance(settings["in_channels"], bool):
                raise ValueError(f"net in_channels={settings['in_channels']!r}; a detector reads the "
                                 f"{len(FEATURES)} channels of its features")

        net = build_checked_net(where, "detector", DetectorNet, NET_SETTINGS, settings, blob["state_dict"], channels)
        policy = VINPolicy.from_checkpoint(reference, size=meta.get("size"), where=f"{where} (its reference VIN)")
        extra = {k: v for k, v in meta.items() if k not in ("kind", "format_version", "size", "net", "features",
                                                               "heads")}
        return cls(net, policy, extra, read_map_ids(blob, where), where=where)



#: Sizes with a shipped detector.
PRETRAINED_SIZES = shipped_sizes("detector")


def load_detector_ref(ref: ModelRef) -> VulnerabilityDetector:
    """The ``detector`` kind's loader (:attr:`agents.registry.ModelKind.loader`): the file of ``ref``, read anew.

    Raises:
        ValueError: not a detector, or one for another map size than ``ref.size``.
    """
    return load_sized(VulnerabilityDetector.load, ref, "a detector")


__all__ = [
    "DetectorNet", "FEATURES", "HEADS", "PRETRAINED_SIZES", "RANKINGS", "ShippedModel", "VulnerabilityDetector",
    "build_checked_net", "candidate_log_softmax", "check_dilations", "detector_features", "load_detector_ref",
    "load_sized", "path_distance", "read_checkpoint", "read_map_ids",
]
