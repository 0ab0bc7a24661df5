"""Oracle labelling: seconds per 1,000 maps of the detector's training labels, and a digest of what they are.

:func:`attacks.detector_training.label_part` (the victim's clean paths and the one-obstacle oracle's answer for
every candidate cell) on ``--maps`` generated maps against the shipped VIN, after a first call on a few maps
that compiles the kernels. The digest of every label array lets two runs (two versions of the kernel, two
machines) show that they labelled alike.

Usage::

    python -m benchmarks.label_speed [--size 28] [--maps 200] [--out results/bench_labels.json]
"""

from __future__ import annotations

import hashlib
import os
import platform
import time
from typing import Any

import numpy as np
import torch

from agents.policy import VINPolicy
from attacks.detector_training import label_part
from benchmarks._common import benchmark_main, machine
from gridnav.cli.arguments import positive_int
from gridnav_env.datasets import generate_maps

#: The generator seed of the timed maps (not a seed of the experiment or of the detector's parts).
SEED = 2026


def run(size: int, maps: int) -> dict[str, Any]:
    """Label ``maps`` generated maps; their seconds, seconds per 1,000 maps and the labels' digest."""
    policy = VINPolicy.pretrained(size)
    label_part(policy, generate_maps(4, size, seed=SEED + 1))
    data = generate_maps(maps, size, seed=SEED)
    started = time.perf_counter()
    labels = label_part(policy, data)
    seconds = time.perf_counter() - started
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(labels[k]).tobytes() for k in sorted(labels))).hexdigest()
    return {"size": size, "maps": maps, "seconds": seconds, "seconds_per_1000_maps": 1000 * seconds / maps,
            "labels_sha256": digest, "uses_numba": policy.uses_numba,
            "machine": machine(processor=platform.processor(), torch_threads=torch.get_num_threads(),
                               load_average=list(os.getloadavg()))}


def markdown_table(results: dict[str, Any]) -> str:
    """One row: the rate and the digest."""
    return "\n".join([
        f"Oracle labelling, {results['size']}x{results['size']}, {results['maps']} generated maps, shipped VIN"
        f" ({'numba kernel' if results['uses_numba'] else 'torch'})",
        "| seconds | seconds per 1,000 maps | labels (SHA-256) |", "| ---: | ---: | --- |",
        f"| {results['seconds']:.1f} | {results['seconds_per_1000_maps']:.1f} | {results['labels_sha256'][:16]} |",
    ])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print its table, write its JSON; return the results."""
    maps = {"type": positive_int, "default": 200, "help": "maps labelled"}
    return benchmark_main("label_speed", __doc__, argv, lambda args: run(args.size, args.maps), markdown_table,
                          "results/bench_labels.json", {"--maps": maps})


if __name__ == "__main__":
    main()
