"""Training the pair detector (:mod:`attacks.pair_detector`): exact pool-pair labels, then listwise training.

The maps are label parts of a generator seed of their own (:data:`PAIR_SEED`; neither the experiment's maps,
seed 0, nor the single-cell detector's): part ``p`` is ``generate_maps(PAIR_PART_MAPS, size, PAIR_SEED * 1000 +
p)``. Each part is labelled once (:func:`labelled_pair_part`: the victim's clean paths, the single-cell
detector's pool and every pool pair judged by the victim) and written atomically with the identity it was made
with, so an interrupted run labels only the parts it lacks. Parts are sealed as the detector's are
(:func:`attacks.detector_training.write_label_part`): the labels directory's ``manifest.json`` holds each part's
sha256, checked on every read. The last ``validation_parts`` parts choose the
epoch: the one whose validation recall within :data:`SELECTION_QUERIES` pairs is best (mean of the heads).
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict
from typing import Callable

import numpy as np
import torch

from agents.policy import VINPolicy
from agents.training import weights_digest
from gridnav_env.datasets import MapDataset, generate_maps, map_ids
from gridnav_env.sizes import DEFAULT_GENERATOR_VERSION
from gridnav_env.storage import check_output_dir, check_output_file

from .detector import VulnerabilityDetector
from .detector_training import reaches_goal, read_label_part, unpad_paths, write_label_part
from .evaluation import clean_runs
from .pair_detector import (
    PairDetector,
    PairDetectorNet,
    detector_pools,
    pair_listwise_loss,
    pair_log_softmax,
    pool_labels,
    pool_pairs,
)
from .settings import HEADS, PAIR_PART_MAPS, PAIR_SEED, PairDetectorTrainConfig

#: Pairs tried when choosing the epoch.
SELECTION_QUERIES = 10

LABEL_KEYS = ("obstacles", "starts", "goals", "paths", "cells", "valid", "labels")


def pair_part_maps(size: int, part: int, count: int = PAIR_PART_MAPS,
                   version: int = DEFAULT_GENERATOR_VERSION) -> MapDataset:
    """The maps of label part ``part``: ``generate_maps(count, size, PAIR_SEED * 1000 + part, version=version)``."""
    return generate_maps(count, size, PAIR_SEED * 1000 + part, version=version)


def label_pair_part(victim: VINPolicy, detector: VulnerabilityDetector, maps: MapDataset, pool_size: int
                    ) -> dict[str, np.ndarray]:
    """The victim's clean paths, the detector's pool and every pool pair's exact outcome on ``maps``
    (:data:`LABEL_KEYS`; ``labels`` bool ``(N, M, len(HEADS))`` in :func:`attacks.pair_detector.pool_pairs` order)."""
    clean = clean_runs(victim, maps)
    cells, valid, _ = detector_pools(detector, maps, clean.paths, pool_size)
    labels = pool_labels(victim, clean, cells, valid, pool_pairs(pool_size))
    width = max(len(p) for p in clean.paths)
    paths = np.full((len(maps), width, 2), -1, dtype=np.int64)
    for i, p in enumerate(clean.paths):
        paths[i, : len(p)] = p
    return {"obstacles": maps.obstacles, "starts": maps.starts, "goals": maps.goals, "paths": paths,
            "cells": cells, "valid": valid, "labels": labels}


def labelled_pair_part(config: PairDetectorTrainConfig, victim: VINPolicy, detector: VulnerabilityDetector,
                       part: int, log: Callable[[str], None] | None = print) -> dict[str, np.ndarray]:
    """Part ``part``, labelled: read from the labels directory when it was made with the same victim, detector,
    size and pool, else made and written atomically.

    Raises:
        ValueError: the file on disk was made with other settings, or is damaged.
    """
    directory = check_output_dir(config.labels_dir, "labels")
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"part{part:03d}.npz"
    identity = {"victim": weights_digest(victim.vin), "detector": weights_digest(detector.net),
                "size": config.size, "pool_size": config.pool_size, "part": part, "part_maps": config.part_maps,
                **({} if config.generator_version == 0 else {"generator_version": config.generator_version})}
    if path.is_file():
        s, pool = config.size, config.pool_size
        per_map = max(s * s * 8, (2 * s * s + 1) * 16, len(pool_pairs(pool)) * len(HEADS), pool * 16)
        data, saved = read_label_part(path, LABEL_KEYS, config.part_maps * per_map + 2**20)
        if saved != identity:
            differ = [k for k in identity if saved.get(k) != identity[k]]
            raise ValueError(f"labels: {str(path)!r} was made with another {', '.join(differ)}; use another labels "
                             "directory")
        maps = pair_part_maps(config.size, part, config.part_maps, config.generator_version)
        if not (np.array_equal(data["obstacles"], maps.obstacles) and np.array_equal(data["starts"], maps.starts)
                and np.array_equal(data["goals"], maps.goals)):
            raise ValueError(f"labels: {str(path)!r} holds other maps than pair part {part}")
        m = len(pool_pairs(config.pool_size))
        n, cells = len(maps), data["cells"]
        if (data["labels"].shape != (n, m, len(HEADS)) or data["labels"].dtype != bool
                or cells.shape != (n, config.pool_size, 2) or not np.issubdtype(cells.dtype, np.integer)
                or data["valid"].shape != (n, config.pool_size) or data["valid"].dtype != bool
                or not ((cells >= 0) & (cells < config.size)).all(axis=2)[data["valid"]].all()):
            raise ValueError(f"labels: {str(path)!r} is damaged: its arrays do not fit {n} maps and a pool of "
                             f"{config.pool_size} cells")
        return data
    t0 = time.perf_counter()
    data = label_pair_part(victim, detector, pair_part_maps(config.size, part, config.part_maps,
                                                            config.generator_version), config.pool_size)
    write_label_part(path, identity, data)
    if log:
        fooled = data["labels"].any(axis=1).mean(axis=0)
        log(f"labelled pair part {part} ({len(data['obstacles'])} maps) in {time.perf_counter() - t0:.0f} s: a pool "
            f"pair fools {100 * fooled[0]:.1f}% (steps), {100 * fooled[1]:.1f}% (cost)")
    return data


def pair_recall_at(logp: np.ndarray, valid: np.ndarray, labels: np.ndarray, queries: int) -> float:
    """Fraction of maps with a fooling pool pair whose ``queries`` best pairs by ``logp`` (``(N, M)``) hold one."""
    order = np.argsort(-logp, axis=1, kind="stable")[:, :queries]
    lab = labels & valid
    has = lab.any(axis=1)
    if not has.any():
        return float("nan")
    return float(np.take_along_axis(lab, order, axis=1).any(axis=1)[has].mean())


def train_pair_detector(config: PairDetectorTrainConfig, victim: VINPolicy, detector: VulnerabilityDetector,
                        excluded: tuple[MapDataset, ...] = (), log: Callable[[str], None] | None = print
                        ) -> PairDetector:
    """Label ``config``'s parts against ``victim``, train a pair detector on them, write it to ``config.out``.

    Maps equal to an ``excluded`` one (the test maps) and maps the victim does not solve clean are dropped.
    Returns the pair detector of the epoch with the best validation recall.
    """
    config.validate()
    if not isinstance(victim, VINPolicy) or victim.size != config.size:
        raise ValueError(f"victim must be an agents.VINPolicy for {config.size}x{config.size} maps, got {victim!r}")
    if not isinstance(detector, VulnerabilityDetector) or detector.size != config.size:
        raise ValueError(f"detector must be an attacks.VulnerabilityDetector for {config.size}x{config.size} maps")
    out = check_output_file(config.out, "out")
    check_output_dir(config.labels_dir, "labels")
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    parts = [labelled_pair_part(config, victim, detector, p, log) for p in range(config.parts)]
    cat = {k: np.concatenate([p[k] for p in parts]) for k in LABEL_KEYS if k != "paths"}  # paths differ in length
    maps = MapDataset(cat["obstacles"], cat["starts"], cat["goals"], validate=False)
    paths = [q for p in parts for q in unpad_paths(p["paths"])]
    ids = map_ids(maps)
    keep = reaches_goal(paths, maps.goals)
    for other in excluded:
        keep &= ~np.isin(ids, map_ids(other))
    _, _, inputs = detector_pools(detector, maps, paths, config.pool_size)
    pairs = pool_pairs(config.pool_size)
    valid = cat["valid"][:, pairs[:, 0]] & cat["valid"][:, pairs[:, 1]]
    labels = cat["labels"]
    n_val = config.validation_parts * config.part_maps
    split = len(maps) - n_val
    train_idx = np.flatnonzero(keep[:split] & labels[:split].any(axis=(1, 2)))
    val_idx = split + np.flatnonzero(keep[split:])
    if not len(train_idx):
        raise ValueError(f"no training map has a pool pair that fools the victim ({split} maps, pool of "
                         f"{config.pool_size}); label more parts or use a larger pool_size")
    x_all, c_all = torch.from_numpy(inputs), torch.from_numpy(cat["cells"])
    v_all, y_all = torch.from_numpy(valid), torch.from_numpy(labels)
    pairs_t = torch.from_numpy(pairs)
    net = PairDetectorNet(width=config.width, embed=config.embed)
    optimizer = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs)
    best = {"recall": -1.0, "epoch": 0, "state": copy.deepcopy(net.state_dict())}
    history = []
    started = time.perf_counter()
    for epoch in range(config.epochs):
        net.train()
        order = np.random.default_rng([config.seed, epoch]).permutation(train_idx)
        total = 0.0
        for lo in range(0, len(order), config.maps_per_batch):
            b = torch.from_numpy(np.sort(order[lo : lo + config.maps_per_batch]))
            loss = pair_listwise_loss(net(x_all[b], c_all[b], pairs_t), v_all[b], y_all[b])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(b)
        schedule.step()
        net.eval()
        with torch.no_grad():
            vi = torch.from_numpy(val_idx)
            logp = pair_log_softmax(net(x_all[vi], c_all[vi], pairs_t), v_all[vi]).numpy()
        record = {"epoch": epoch + 1, "loss": total / max(len(order), 1),
                  "elapsed_s": round(time.perf_counter() - started, 1)}
        for k, h in enumerate(HEADS):
            record[f"val_recall_{h}"] = pair_recall_at(logp.sum(axis=2), valid[val_idx], labels[val_idx, :, k],
                                                       SELECTION_QUERIES)
        finite = [record[f"val_recall_{h}"] for h in HEADS if np.isfinite(record[f"val_recall_{h}"])]
        recall = float(np.mean(finite)) if finite else float("nan")
        record["val_recall"] = recall
        history.append(record)
        # With no recall at all (no pool pair fools the victim on the validation maps) the last epoch is kept.
        if not np.isfinite(recall) or recall > best["recall"]:
            best = {"recall": recall, "epoch": epoch + 1, "state": copy.deepcopy(net.state_dict())}
        if log:
            log(json.dumps(record))
    net.load_state_dict(best["state"])
    metadata = {"training": {**{k: v for k, v in asdict(config).items() if k not in ("out", "labels", "threads")},
                             "map_seed": PAIR_SEED,
                             "victim": weights_digest(victim.vin), "detector": weights_digest(detector.net),
                             "train_maps_with_fooling_pair": int(len(train_idx)), "best_epoch": best["epoch"],
                             "train_seconds": round(time.perf_counter() - started, 1)},
                "history": history}
    pair_detector = PairDetector(net, detector, config.pool_size, metadata, ids[keep])
    pair_detector.save(out)
    return pair_detector


__all__ = [
    "PAIR_PART_MAPS", "PAIR_SEED", "PairDetectorTrainConfig", "label_pair_part", "labelled_pair_part",
    "pair_part_maps", "pair_recall_at", "train_pair_detector",
]
