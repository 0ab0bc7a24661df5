"""The two-obstacle oracle: seconds a map of the fast exact path against the plain exhaustive one, same maps.

On the first ``--maps`` maps of the authors' test set that the shipped VIN solves, in one process:
:func:`attacks.search.oracle_pairs` as ``gridnav reproduce --attacks ...,oracle2`` runs it (pair action maps
from :func:`attacks.pairs.pair_action_maps`, each candidate's single-cell value maps reused outside the box a
second obstacle can reach), then with ``exhaustive=True`` (every pair map planned from scratch by the VIN's
numba kernel). Both are judged by the same rollouts; the benchmark checks that every per-map array is equal
and reports the queries (pairs) a map, the seconds a map of each and their ratio. A first call on a small map
compiles the kernels outside the timing.

Usage::

    python -m benchmarks.pair_speed [--size 28] [--maps 3] [--out results/bench_pairs.json]
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from agents.policy import VINPolicy
from attacks.evaluation import clean_runs
from attacks.search import oracle_pairs
from benchmarks._common import benchmark_main, machine, table_head
from gridnav.cli.arguments import positive_int
from gridnav_env.datasets import vin_author_test_set


def run(size: int, maps: int) -> dict[str, Any]:
    """Time both paths on the same ``maps`` solved test maps; raise if any per-map array differs."""
    policy = VINPolicy.pretrained(size)
    runs = clean_runs(policy, vin_author_test_set(size)[np.arange(min(4 * maps + 10, 1000))])
    solved = np.flatnonzero(runs.reached)[:maps]
    clean = runs.subset(solved)
    oracle_pairs(VINPolicy.pretrained(8), clean_runs(VINPolicy.pretrained(8), vin_author_test_set(8)[np.arange(1)]))
    seconds, outs = {}, {}
    for name, exhaustive in (("fast", False), ("exhaustive", True)):
        started = time.perf_counter()
        outs[name] = oracle_pairs(policy, clean, exhaustive=exhaustive)
        seconds[name] = time.perf_counter() - started
    differ = [k for k in outs["exhaustive"] if not np.array_equal(outs["fast"][k], outs["exhaustive"][k])]
    if differ:
        raise AssertionError(f"the fast pair oracle differs from the exhaustive one in {differ}")
    per_map = {k: v / len(solved) for k, v in seconds.items()}
    return {
        "size": size, "maps": int(len(solved)), "map_indices": solved.tolist(),
        "queries_per_map": float(outs["fast"]["queries"].mean()),
        **{f"maps_fooled_{c}": int(outs["fast"][f"success_{c}"].sum()) for c in ("steps", "cost")},
        "seconds_per_map": per_map, "speedup": per_map["exhaustive"] / per_map["fast"], "identical": True,
        "machine": machine(torch_threads=torch.get_num_threads()),
    }


def markdown_table(results: dict[str, Any]) -> str:
    """The two paths side by side."""
    lines = table_head(f"Two-obstacle oracle, {results['size']}x{results['size']}, {results['maps']} test maps solved "
                       f"by the shipped VIN, {results['queries_per_map']:,.0f} pairs a map, "
                       f"{results['machine']['torch_threads']} threads", ["path", "seconds/map"], "lr")
    for name, value in results["seconds_per_map"].items():
        lines.append(f"| {name} | {value:.2f} |")
    lines.append(f"\n- exhaustive / fast: {results['speedup']:.2f}x; per-map arrays identical: {results['identical']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the two paths, print their table, write the JSON; return the results."""
    options = {"--maps": {"type": positive_int, "default": 3, "help": "solved test maps timed"}}
    return benchmark_main("pair_speed", __doc__, argv, lambda args: run(args.size, args.maps), markdown_table,
                          "results/bench_pairs.json", options)


if __name__ == "__main__":
    main()
