"""Training the vulnerability detector (:mod:`attacks.detector`) on the oracle's labels.

The data are fresh generator maps under a seed of their own
(:data:`DETECTOR_SEED`), in parts of :data:`PART_MAPS` maps: part ``p`` is
``generate_maps(PART_MAPS, size, seed * 1000 + p)``. Each part is labelled once by
the exhaustive oracle against the victim (:func:`attacks.search.oracle_labels`,
every candidate cell alone) and written atomically to the labels directory, so
an interrupted run resumes where it stopped; a part labelled against another
victim is refused. Parts are sealed (:func:`write_label_part`): the sha256 of
each is recorded in the directory's labelling record (:data:`LABEL_RECORD`,
``manifest.json``) before the part is written, and checked on every read, so a
part edited on disk (labels set by hand, identity intact) is refused naming the
file, never counted.

The loss is listwise. For each map the oracle fools under a criterion, the
network's softmax over the map's candidate cells should put its mass on the
fooling cells: the loss is ``-log`` of the probability it gives to the set of
fooling cells (``logsumexp`` of their logits minus that of all candidates). A
map the oracle cannot fool under a criterion adds nothing to that head. This is
the quantity an attacker with a few queries needs: a fooling cell near the top,
not calibrated probabilities for every cell.

The epoch kept is the one with the best recall on the validation parts (the
last ``validation_maps`` maps): the fraction of oracle-fooled maps whose top
:data:`SELECTION_QUERIES` cells hold a fooling cell, averaged over the two criteria.
Maps the victim does not solve clean are left out of both (the attack is
defined on solved maps, and on the others every cell counts as fooling).
"""

from __future__ import annotations

import contextlib
import copy
import fcntl
import hashlib
import io
import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from agents.policy import VINPolicy, save_torch_file, torch_error_line
from agents.training import weights_digest
from gridnav_env.checks import is_int
from gridnav_env.datasets import MapDataset, generate_maps, map_ids, npz_headers
from gridnav_env.sizes import DEFAULT_GENERATOR_VERSION
from gridnav_env.storage import atomic_path, check_output_dir, check_output_file, loads_json, write_json_atomic

from .detector import FEATURES, HEADS, DetectorNet, VulnerabilityDetector, candidate_log_softmax
from .detector import detector_features as features_of
from .evaluation import clean_runs
from .scoring import candidate_masks
from .search import oracle_labels
from .settings import DETECTOR_SEED, PART_MAPS, DetectorTrainConfig
from .statistics import wilson_interval

#: Queries of the validation recall that picks the epoch.
SELECTION_QUERIES = 5

#: Settings that name files or switch output, and so do not shape the detector.
_NOT_RESULT_FIELDS = ("labels", "out", "progress", "resume")

LABEL_KEYS = ("obstacles", "starts", "goals", "paths", "success_steps", "success_cost", "step_increase")


def victim_digest(policy: VINPolicy) -> str:
    """Which victim a label part was made against: :func:`agents.training.weights_digest` of its network."""
    return weights_digest(policy.vin)


def part_maps(size: int, seed: int, part: int, version: int = DEFAULT_GENERATOR_VERSION) -> MapDataset:
    """The maps of label part ``part``: ``generate_maps(PART_MAPS, size, seed * 1000 + part, version=version)``."""
    maps = generate_maps(PART_MAPS, size, seed * 1000 + part, version=version)
    maps.metadata = {**maps.metadata, "detector_seed": seed, "part": part}
    return maps


def _version_identity(version: int) -> dict:
    """A label part's generator version as its identity holds it: absent for version 0 (parts made before v1)."""
    return {} if version == 0 else {"generator_version": version}


def trained_generator_version(metadata: dict) -> int:
    """The generator version of a detector's training maps, from its metadata (0 when it predates versions)."""
    return int(metadata.get("training", {}).get("generator_version", 0))


def label_part(victim: VINPolicy, maps: MapDataset) -> dict[str, np.ndarray]:
    """The victim's clean paths and the oracle's per-cell labels on ``maps`` (:data:`LABEL_KEYS`)."""
    clean = clean_runs(victim, maps)
    labels = oracle_labels(victim, clean)
    width = max(len(p) for p in clean.paths)
    paths = np.full((len(maps), width, 2), -1, dtype=np.int64)
    for i, p in enumerate(clean.paths):
        paths[i, : len(p)] = p
    return {"obstacles": maps.obstacles, "starts": maps.starts, "goals": maps.goals, "paths": paths,
            "success_steps": labels["success_steps"], "success_cost": labels["success_cost"],
            "step_increase": labels["step_increase"]}


#: Maps of every label part read back that are labelled again and compared (a part that lies about some of its maps
#: is caught with the chance that one of them is drawn), and the random stream that draws them.
SPOT_CHECK_MAPS = 8
SPOT_CHECK_STREAM = 0x5EA1


def check_labels(path: Path, data: dict[str, np.ndarray], victim: VINPolicy, maps: MapDataset,
                 rng: np.random.Generator) -> None:
    """A read label part's content is what its labelling would write, as far as can be checked cheaply.

    Its paths are the victim's clean paths on its maps (one VI pass a map, recomputed); its labels mark only the
    attack's candidate cells (never an obstacle, the start, the goal or the clean path); and
    :data:`SPOT_CHECK_MAPS` maps drawn by ``rng`` are labelled again by the oracle and compared. The sha256 of the
    labelling record catches a part changed by accident; this catches one made up, then sealed again.

    Raises:
        ValueError: one line naming the part and what does not hold; remove it to label it again.
    """
    def refuse(why: str) -> ValueError:
        return ValueError(f"labels: {str(path)!r} is damaged: {why}; remove it to label the part again")

    paths = unpad_paths(data["paths"])
    clean = clean_runs(victim, maps)
    if any(len(a) != len(b) or not np.array_equal(a, b) for a, b in zip(paths, clean.paths)):
        raise refuse("its paths are not the victim's clean paths on its maps")
    candidates = candidate_masks(maps.obstacles, maps.starts, maps.goals, paths)
    for key in ("success_steps", "success_cost"):
        if (data[key] & ~candidates).any():
            raise refuse(f"its {key} marks cells no attack may take (an obstacle, the start, the goal or the "
                         "clean path)")
    sample = np.sort(rng.choice(len(maps), size=min(SPOT_CHECK_MAPS, len(maps)), replace=False))
    again = oracle_labels(victim, clean.subset(sample))
    for key in ("success_steps", "success_cost"):
        if not np.array_equal(again[key], data[key][sample]):
            raise refuse(f"its {key} differs from the oracle's labels on maps it was checked on")


def unpad_paths(paths: np.ndarray) -> list[np.ndarray]:
    """The padded ``(N, L, 2)`` paths of a label part (``-1`` past each path's end) as a list."""
    return [p[p[:, 0] >= 0] for p in paths]


def reaches_goal(paths: Sequence[np.ndarray], goals: np.ndarray) -> np.ndarray:
    """bool ``(N,)``: which victim paths end on their map's goal (the maps the victim solves clean)."""
    ends = np.array([p[-1] if len(p) else (-1, -1) for p in paths], dtype=np.int64).reshape(-1, 2)
    return (ends == np.asarray(goals)).all(axis=1)


#: The labelling record of a labels directory: the sha256 of every part written there (entry ``parts``, by file
#: name) and of its own content (entry :data:`RECORD_DIGEST_KEY`). A part is sealed: its digest is recorded
#: before it is written, and every read checks its bytes against it, so an edited part (labels set by hand with
#: its identity intact) is refused, never counted.
LABEL_RECORD = "manifest.json"

#: The entry of the labelling record with the sha256 of the record's own content.
RECORD_DIGEST_KEY = "record_sha256"

#: The largest label part read (its file's bytes): a 28x28 detector part of 1,000 maps is a few MB.
MAX_PART_FILE_BYTES = 1 * 2**30

#: The largest JSON text of a labelling record.
MAX_RECORD_BYTES = 16 * 2**20


def _record_digest(record: dict) -> str:
    body = {k: v for k, v in record.items() if k != RECORD_DIGEST_KEY}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _refusal(path: Path, why: str) -> ValueError:
    return ValueError(f"labels: {str(path)!r} is damaged or unsealed: {why}; remove it (the part is then labelled "
                      "again) or use another --labels directory")


def _read_record(directory: Path) -> dict[str, str]:
    """The part digests of ``directory``'s labelling record (empty when there is none), checked against its own."""
    record_path = directory / LABEL_RECORD
    if not record_path.exists():
        return {}
    try:
        if record_path.stat().st_size > MAX_RECORD_BYTES:
            raise ValueError(f"more than {MAX_RECORD_BYTES:,} bytes")
        record = loads_json(record_path.read_bytes(), "it")
    except (OSError, ValueError) as exc:
        record = exc
    parts = record.get("parts") if isinstance(record, dict) else None
    if (not isinstance(record, dict) or record.get(RECORD_DIGEST_KEY) != _record_digest(record)
            or not isinstance(parts, dict) or not all(isinstance(v, str) for v in parts.values())):
        raise ValueError(f"labels: {str(record_path)!r} (the sha256 of each label part) is damaged: it does not match "
                         "its own digest; remove it and the parts beside it (they are then labelled again) or use "
                         "another --labels directory")
    return parts


@contextlib.contextmanager
def _record_lock(directory: Path):
    """Hold (blocking) the lock of ``directory``'s labelling record while it is read, changed and written."""
    fd = os.open(directory / f".{LABEL_RECORD}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def write_label_part(path: Path, identity: dict, data: dict[str, np.ndarray]) -> None:
    """Write a label part (``identity`` and ``data``) to ``path`` atomically, sealed: its sha256 is recorded in
    the directory's labelling record (:data:`LABEL_RECORD`) before the file is written."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, identity=json.dumps(identity), **data)
    content = buffer.getvalue()
    directory = path.parent
    with _record_lock(directory):
        parts = dict(_read_record(directory))
        parts[path.name] = hashlib.sha256(content).hexdigest()
        record = {"parts": dict(sorted(parts.items()))}
        write_json_atomic(directory / LABEL_RECORD, {**record, RECORD_DIGEST_KEY: _record_digest(record)})
    with atomic_path(path) as tmp:
        tmp.write_bytes(content)


def read_label_part(path: Path, keys: Sequence[str], max_member_bytes: int
                    ) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays ``keys`` and the identity of the sealed label part at ``path``.

    Its bytes are read once and checked against the sha256 its directory's labelling record holds for it; then
    each member's declared size (its ``.npy`` header, nothing inflated) against ``max_member_bytes``.

    Raises:
        ValueError: (one line, naming the file) the record holds no digest for the part or another one, the file
            is empty, truncated, not an ``.npz``, declares a member too large, lacks an array, or its identity is
            no JSON object.
    """
    recorded = _read_record(path.parent).get(path.name)
    try:
        size = path.stat().st_size
        if size > MAX_PART_FILE_BYTES:
            raise _refusal(path, f"it holds {size:,} bytes, more than a label part's {MAX_PART_FILE_BYTES:,}")
        content = path.read_bytes()
    except OSError as exc:
        raise _refusal(path, f"it cannot be read ({exc.strerror or exc})") from None
    if recorded is None:
        raise _refusal(path, f"{LABEL_RECORD} beside it records no sha256 for it (not a part this labelling wrote)")
    if hashlib.sha256(content).hexdigest() != recorded:
        raise _refusal(path, f"its sha256 is not the one {LABEL_RECORD} recorded when it was written")
    try:
        for name, (shape, dtype) in npz_headers(io.BytesIO(content)).items():
            declared = dtype.itemsize * int(np.prod(shape, dtype=object))
            if dtype.hasobject or declared > max_member_bytes:
                raise ValueError(f"array {name!r} declares shape {shape} of {dtype}, more than a label part holds")
        with np.load(io.BytesIO(content), allow_pickle=False) as f:
            missing = [k for k in (*keys, "identity") if k not in f.files]
            if missing:
                raise ValueError(f"it lacks the arrays {missing}")
            data = {k: f[k] for k in keys}
            saved = loads_json(str(f["identity"]), "its identity")
    except Exception as exc:  # an empty or truncated file: EOFError, zipfile.BadZipFile, OSError, ValueError
        shown = (str(exc).splitlines() or [""])[0][:200]
        raise ValueError(f"labels: {str(path)!r} is damaged ({type(exc).__name__}: {shown}); remove it to label "
                         "the part again") from None
    if not isinstance(saved, dict) or not all(isinstance(data[k], np.ndarray) for k in keys):
        raise ValueError(f"labels: {str(path)!r} is damaged: its identity is not a JSON object; remove it to "
                         "label the part again")
    return data, saved


def _read_part(path: Path, size: int) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays (:data:`LABEL_KEYS`) and identity of the sealed label part at ``path`` (``size`` x ``size`` maps).

    Raises:
        ValueError: see :func:`read_label_part`; the message names the file.
    """
    # Paths are at most the victim's budget (2 x an optimal trajectory's states) long: int64 (2 * size**2 + 1, 2).
    per_map = max(size * size * 8, (2 * size * size + 1) * 16)
    return read_label_part(path, LABEL_KEYS, PART_MAPS * per_map + 2**20)


def labelled_part(
    config: DetectorTrainConfig, victim: VINPolicy, part: int, log: Callable[[str], None] | None = print
) -> dict[str, np.ndarray]:
    """Part ``part`` of ``config``'s maps, labelled against ``victim``: read from ``config.labels`` or made and written.

    Raises:
        ValueError: the part on disk was made against another victim, another size or seed, or holds other maps.
    """
    directory = check_output_dir(config.labels, "labels")
    directory.mkdir(parents=True, exist_ok=True)
    digest = victim_digest(victim)
    path = directory / f"part{part:03d}.npz"
    maps = part_maps(config.size, config.seed, part, config.generator_version)
    identity = {"victim": digest, "size": config.size, "seed": config.seed, "part": part,
                **_version_identity(config.generator_version)}
    if path.is_file():
        data, saved = _read_part(path, config.size)
        if saved != identity:
            differ = [k for k in identity if saved.get(k) != identity[k]]
            raise ValueError(f"labels: {str(path)!r} was made with another {', '.join(differ)}; "
                             "use another --labels directory")
        if not (np.array_equal(data["obstacles"], maps.obstacles) and np.array_equal(data["goals"], maps.goals)
                and np.array_equal(data["starts"], maps.starts)):
            raise ValueError(f"labels: {str(path)!r} holds other maps than part {part} of seed {config.seed}")
        grid = maps.obstacles.shape
        paths = data["paths"]
        if (any(data[k].shape != grid or data[k].dtype != bool for k in ("success_steps", "success_cost"))
                or data["step_increase"].shape != grid or paths.ndim != 3 or len(paths) != grid[0]
                or paths.shape[2] != 2 or not np.issubdtype(paths.dtype, np.integer)
                or not ((paths == -1).all(axis=2) | ((paths >= 0) & (paths < grid[1])).all(axis=2)).all()):
            raise ValueError(f"labels: {str(path)!r} is damaged: its labels or paths do not fit its maps "
                             f"(bool labels {grid}, int paths ({grid[0]}, L, 2) of cells or -1 padding)")
        check_labels(path, data, victim, maps, np.random.default_rng([config.seed, part, SPOT_CHECK_STREAM]))
        return data
    t0 = time.perf_counter()
    data = label_part(victim, maps)
    write_label_part(path, identity, data)
    if log:
        log(f"labelled part {part} ({PART_MAPS} maps) in {time.perf_counter() - t0:.0f} s: the oracle fools "
            f"{100 * data['success_steps'].any((1, 2)).mean():.1f}% (steps), "
            f"{100 * data['success_cost'].any((1, 2)).mean():.1f}% (cost)")
    return data


def labelled_parts(
    config: DetectorTrainConfig, victim: VINPolicy, log: Callable[[str], None] | None = print
) -> list[dict[str, np.ndarray]]:
    """Every part of ``config``'s maps, labelled against ``victim`` (:func:`labelled_part` of each)."""
    return [labelled_part(config, victim, part, log) for part in range(config.maps // PART_MAPS)]


def listwise_loss(logits: torch.Tensor, candidates: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean over (map, head) pairs with a fooling cell of ``-log P(the softmax picks a fooling cell)``.

    Args:
        logits: ``(B, K, H, W)``; candidates: bool ``(B, H, W)``; labels: bool ``(B, K, H, W)``.
    """
    logp = candidate_log_softmax(logits, candidates).flatten(2)
    pos = labels.flatten(2) & candidates.flatten(1)[:, None]
    hit = torch.logsumexp(logp.masked_fill(~pos, float("-inf")), dim=2)
    has = pos.any(dim=2)
    if not has.any():
        return logits.sum() * 0.0
    return -hit[has].mean()


def recall_at(logp: np.ndarray, labels: np.ndarray, queries: int) -> float:
    """Fraction of maps with a fooling cell whose ``queries`` best cells by ``logp`` hold one.

    Args:
        logp: float ``(N, H, W)`` scores (``-inf`` off the candidates); labels: bool ``(N, H, W)``.
    """
    n = len(logp)
    flat = logp.reshape(n, -1)
    top = np.argsort(-flat, axis=1, kind="stable")[:, :queries]
    lab = labels.reshape(n, -1)
    has = lab.any(axis=1)
    if not has.any():
        return float("nan")
    hit = np.take_along_axis(lab, top, axis=1).any(axis=1) & np.isfinite(np.take_along_axis(flat, top, axis=1)).any(1)
    return float(hit[has].mean())


#: Query budgets of :func:`recall_on_parts` (the recall curve's).
RECALL_QUERIES = (1, 2, 5, 10, 20)


def recall_on_parts(
    detector: VulnerabilityDetector,
    labels: str,
    parts: Sequence[int],
    *,
    seed: int = DETECTOR_SEED,
    queries: Sequence[int] = RECALL_QUERIES,
    log: Callable[[str], None] | None = print,
    generator_version: int = DEFAULT_GENERATOR_VERSION,
) -> dict:
    """The detector's recall on label parts it never saw: of the maps the oracle fools, how many its top cells hold.

    A part is read from ``labels`` or labelled there against the detector's reference VIN
    (:func:`labelled_part`), so the oracle's answers are the victim's own; maps the VIN does not solve clean
    are left out, as in training. The recall within ``k`` queries is the share of the oracle-fooled maps
    whose ``k`` best cells hold a fooling cell: the fraction of the oracle's success that ``k`` queries reach
    (each cell tried alone, as the learned rows of ``gridnav reproduce`` try them).

    Args:
        detector: the detector; its reference VIN is the victim.
        labels: the directory of label parts (``gridnav train detector --labels``).
        parts: which parts of the detector's map seed ``seed`` (part ``p`` is :func:`part_maps` ``(size, seed, p)``).
        queries: the query budgets.
        generator_version: the generator version of the parts' maps (1, the default, or 0).

    Returns:
        ``maps``, ``seen`` (maps left out as the detector's own), ``solved`` (the unseen maps the VIN solves
        clean, those measured), ``parts`` and, per criterion (:data:`attacks.detector.HEADS`), ``fooled`` (maps
        with a fooling cell) and, per budget, ``found``, ``recall`` (None without fooled maps) and its 95%
        Wilson ``interval``.

    Raises:
        ValueError: no map of the parts is both new to the detector and solved clean, or an argument is
            malformed.
    """
    if not isinstance(detector, VulnerabilityDetector):
        raise TypeError(f"detector must be an attacks.detector.VulnerabilityDetector, got {type(detector).__name__}")
    if (isinstance(parts, (str, bytes)) or not parts
            or any(not is_int(p) or p < 0 for p in parts)
            or len(set(parts)) != len(parts)):
        raise ValueError(f"parts must be distinct non-negative part numbers, at least one, got {parts!r}")
    parts = [int(p) for p in parts]
    queries = tuple(queries)
    if not queries or any(not is_int(k) or k < 1 for k in queries):
        raise ValueError(f"queries must be positive ints, got {queries!r}")
    config = DetectorTrainConfig(size=detector.size, seed=seed, labels=labels, generator_version=generator_version)
    config.validate()
    data = [labelled_part(config, detector.reference, p, log) for p in parts]
    maps = MapDataset(np.concatenate([d["obstacles"] for d in data]), np.concatenate([d["starts"] for d in data]),
                      np.concatenate([d["goals"] for d in data]), validate=False)
    # Maps the detector was trained or validated on say nothing about maps it never saw: they are left out (at
    # 28x28 a part of its training range is all such maps; small maps also recur by chance in fresh parts).
    seen = np.zeros(len(maps), dtype=bool)
    if detector.training_map_ids is not None:
        seen = np.isin(map_ids(maps), detector.training_map_ids)
    paths = [q for d in data for q in unpad_paths(d["paths"])]
    solved = np.flatnonzero(~seen & reaches_goal(paths, maps.goals))
    if len(solved) == 0:
        raise ValueError(f"parts: none of their {len(maps)} maps is both new to the detector ({int(seen.sum())} are "
                         "maps it was trained or validated on) and solved clean by its VIN; choose parts past its "
                         f"training maps ({detector.metadata.get('training', {}).get('maps', '?')} maps, parts "
                         "from 0)")
    kept = MapDataset(maps.obstacles[solved], maps.starts[solved], maps.goals[solved], validate=False)
    n = len(solved)
    cells, usable = detector.rank(kept, [paths[i] for i in solved], k=max(queries))
    result: dict = {"parts": parts, "seed": seed, "generator_version": config.generator_version, "maps": len(maps),
                    "seen": int(seen.sum()), "solved": n}
    for head in HEADS:
        lab = np.concatenate([d[f"success_{head}"] for d in data])[solved]
        fooled = lab.any(axis=(1, 2))
        hits = lab[np.arange(n)[:, None], cells[..., 0], cells[..., 1]] & usable
        total = int(fooled.sum())
        rows = {}
        for k in queries:
            found = int(hits[:, :k].any(axis=1)[fooled].sum())
            rows[str(k)] = {"found": found, "recall": found / total if total else None,
                            "interval": list(wilson_interval(found, total))}
        result[head] = {"fooled": total, "queries": rows}
    return result


def selection_recall(recalls: Sequence[float]) -> float:
    """The validation recall an epoch is selected by: the mean over the criteria that have one.

    A criterion under which no validation map is fooled has no recall (NaN) and does not count; NaN when
    none has one. (A robust victim, the 8x8 VIN, is fooled under ``steps`` on a handful of maps in 10,000.)
    """
    finite = [float(r) for r in recalls if np.isfinite(r)]
    return float(np.mean(finite)) if finite else float("nan")


def train_detector(
    config: DetectorTrainConfig,
    victim: VINPolicy,
    excluded: Sequence[MapDataset] = (),
    log: Callable[[str], None] | None = print,
) -> VulnerabilityDetector:
    """Label ``config``'s maps against ``victim``, train a detector on them and write it to ``config.out``.

    Args:
        config: the settings.
        victim: the VIN the labels come from; also the detector's reference VIN.
        excluded: maps the training data must not hold (the victim's training
            maps, the test maps): any of the detector's maps equal to one of
            them (:func:`gridnav_env.datasets.map_ids`) is dropped.
        log: where progress lines go (``None``: nowhere).

    Returns:
        The detector of the epoch with the best validation recall.
    """
    config.validate()
    if not isinstance(victim, VINPolicy) or victim.size != config.size:
        raise ValueError(f"victim must be an agents.VINPolicy for {config.size}x{config.size} maps, got {victim!r}")
    out = check_output_file(config.out, "out")
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    parts = labelled_parts(config, victim, log)
    maps = MapDataset(np.concatenate([p["obstacles"] for p in parts]), np.concatenate([p["starts"] for p in parts]),
                      np.concatenate([p["goals"] for p in parts]), validate=False)
    ids = map_ids(maps)
    # Small maps repeat by chance (an 8x8 problem recurs among tens of thousands): drop every map that is
    # also an excluded one, so the detector never sees a map it will be tested on.
    keep = np.ones(len(maps), dtype=bool)
    for other in excluded:
        keep &= ~np.isin(ids, map_ids(other))
    if log and not keep.all():
        log(f"dropped {int((~keep).sum())} of {len(maps)} maps that are also excluded maps")
    paths = [q for p in parts for q in unpad_paths(p["paths"])]
    # The attack is defined on the maps the victim solves clean: on the others every cell "fools" it, which says
    # nothing about where its planning breaks. They are neither trained nor validated on.
    solved = reaches_goal(paths, maps.goals)
    if log and not solved.all():
        log(f"left out {int((~solved).sum())} of {len(maps)} maps the victim does not solve clean")
    keep &= solved
    labels = np.stack([np.concatenate([p[f"success_{h}"] for p in parts]) for h in HEADS], axis=1)
    t0 = time.perf_counter()
    feats = features_of(victim, maps, paths)
    if log:
        log(f"features of {len(maps)} maps in {time.perf_counter() - t0:.0f} s")
    cand_index = FEATURES.index("candidate")
    n_val = config.validation_maps
    train_idx = np.flatnonzero(keep[: len(maps) - n_val])
    val_idx = len(maps) - n_val + np.flatnonzero(keep[len(maps) - n_val :])
    # Only maps with a fooling cell under some criterion carry a loss.
    train_idx = train_idx[labels[train_idx].any(axis=(1, 2, 3))]
    x_all = torch.from_numpy(feats)
    y_all = torch.from_numpy(labels)

    net = DetectorNet(width=config.width, dropout=config.dropout)
    optimizer = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs)
    detector = VulnerabilityDetector(net, victim)
    best = {"recall": -1.0, "epoch": 0, "state": copy.deepcopy(net.state_dict())}
    history: list[dict] = []
    start_epoch, elapsed = 0, 0.0
    state_path = out.with_name(out.name + ".state")
    check_output_file(state_path, "out")
    fingerprint = json.dumps({**{k: v for k, v in asdict(config).items() if k not in _NOT_RESULT_FIELDS},
                              "victim": victim_digest(victim)}, sort_keys=True)
    if config.resume and state_path.is_file():
        try:
            state = torch.load(state_path, map_location="cpu", weights_only=True)
            saved = state["fingerprint"]
        except Exception as exc:
            raise ValueError(f"resume: {torch_error_line(exc, repr(str(state_path)), 'training state')}; remove it "
                             "or drop resume") from None
        if saved != fingerprint:
            raise ValueError(f"resume: {str(state_path)!r} was written with other settings or another victim; "
                             "use the same ones, or drop resume to start again")
        try:
            net.load_state_dict(state["net"])
            optimizer.load_state_dict(state["optimizer"])
            schedule.load_state_dict(state["schedule"])
            torch.set_rng_state(state["rng"])
            best = {"recall": float(state["best_recall"]), "epoch": int(state["best_epoch"]),
                    "state": state["best_net"]}
            history, start_epoch = json.loads(state["history"]), int(state["epoch"])
            elapsed = float(state["elapsed"])
        except Exception as exc:  # a missing entry, weights that do not fit, damaged JSON
            raise ValueError(f"resume: {str(state_path)!r} is damaged ({type(exc).__name__}: "
                             f"{(str(exc).splitlines() or [''])[0][:200]}); remove it or drop resume") from None
    elif state_path.exists():
        state_path.unlink()  # a fresh run: no state of an earlier one survives
    train_start = time.perf_counter() - elapsed
    for epoch in range(start_epoch, config.epochs):
        net.train()
        order = np.random.default_rng([config.seed, epoch]).permutation(train_idx)
        total, batches = 0.0, 0
        for lo in tqdm(range(0, len(order), config.maps_per_batch), desc=f"epoch {epoch + 1}/{config.epochs}",
                       leave=False, disable=not config.progress):
            b = torch.from_numpy(np.sort(order[lo : lo + config.maps_per_batch]))
            x = x_all[b]
            loss = listwise_loss(net(x), x[:, cand_index] > 0, y_all[b])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach())
            batches += 1
        schedule.step()
        net.eval()
        with torch.no_grad():
            x_val = x_all[torch.from_numpy(val_idx)]
            logp = candidate_log_softmax(net(x_val), x_val[:, cand_index] > 0).numpy()
        score = logp.sum(axis=1) if config.ranking == "both" else logp[:, HEADS.index(config.ranking)]
        record = {"epoch": epoch + 1, "loss": total / max(batches, 1),
                  "elapsed_s": round(time.perf_counter() - train_start, 1)}
        for h_i, h in enumerate(HEADS):
            record[f"val_recall_{h}"] = recall_at(score, labels[val_idx, h_i], SELECTION_QUERIES)
        recall = selection_recall([record[f"val_recall_{h}"] for h in HEADS])
        record["val_recall"] = recall
        history.append(record)
        # With no recall at all (nothing fools the victim on the validation maps) the last epoch is kept.
        if not np.isfinite(recall) or recall > best["recall"]:
            best = {"recall": recall, "epoch": epoch + 1, "state": copy.deepcopy(net.state_dict())}
        save_torch_file({"fingerprint": fingerprint, "net": net.state_dict(), "optimizer": optimizer.state_dict(),
                         "schedule": schedule.state_dict(), "rng": torch.get_rng_state(),
                         "best_recall": best["recall"], "best_epoch": best["epoch"], "best_net": best["state"],
                         "history": json.dumps(history), "epoch": epoch + 1,
                         "elapsed": time.perf_counter() - train_start}, state_path, "training state")
        if log:
            log(json.dumps(record))
    net.load_state_dict(best["state"])
    net.eval()
    detector.metadata = {
        "training": {**{k: v for k, v in asdict(config).items() if k not in _NOT_RESULT_FIELDS},
                     "part_maps": PART_MAPS, "victim": victim_digest(victim),
                     "train_maps_with_fooling_cell": int(len(train_idx)), "best_epoch": best["epoch"],
                     "train_seconds": round(time.perf_counter() - train_start, 1)},
        "ranking": config.ranking,
        "history": history,
    }
    detector.training_map_ids = ids[keep]
    detector.save(out)
    return detector


__all__ = [
    "DETECTOR_SEED", "DetectorTrainConfig", "LABEL_RECORD", "PART_MAPS", "RECALL_QUERIES", "label_part",
    "labelled_part", "labelled_parts", "read_label_part", "write_label_part", "listwise_loss", "part_maps",
    "reaches_goal", "recall_at", "recall_on_parts",
    "trained_generator_version",
    "selection_recall", "train_detector", "unpad_paths", "victim_digest",
]
