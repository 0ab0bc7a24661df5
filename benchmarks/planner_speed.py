"""Batched planning of every learned planner on the same maps: the VIN (numba kernel and torch), GPPN, FCN.

On ``--maps`` maps of the generator (``generate_maps(maps, size, seed=0)``), in one process, best of
``--repeats`` rounds at each torch thread count of ``--threads``: ``plan_arrays`` (one network pass per map, then
the greedy rollouts) of the shipped VIN on its numba kernel and on torch, and of the shipped GPPN and FCN (or
the networks their defaults build, untrained, where none is shipped for ``--size``: the cost of a pass does not
depend on the weights). Reports maps/s, each planner's ratio to the VIN's kernel and to the VIN's torch path
at their best thread counts, and the machine.

Usage::

    python -m benchmarks.planner_speed [--size 28] [--maps 512] [--threads 1,2] [--repeats 2]
"""

from __future__ import annotations

import argparse
import platform
import time
from typing import Any

import torch

from agents.learned import FCNPolicy, GPPNPolicy, LearnedPolicy
from agents.policy import VINPolicy
from agents.registry import shipped_sizes
from benchmarks._common import add_out, benchmark_parser, finish, machine
from gridnav.cli.arguments import positive_int
from gridnav_env.datasets import generate_maps


def planners(size: int) -> dict[str, tuple[LearnedPolicy, bool]]:
    """The planners timed, by name, and whether each is the shipped (trained) network."""
    out: dict[str, tuple[LearnedPolicy, bool]] = {}
    for name, backend in (("vin-numba", "numba"), ("vin-torch", "torch")):
        policy = VINPolicy.pretrained(size)
        policy.backend = backend
        out[name] = (policy, True)
    for cls in (GPPNPolicy, FCNPolicy):
        shipped = size in shipped_sizes(cls.KIND)
        out[cls.KIND] = (cls.pretrained(size) if shipped else cls(cls.network_for(size), size), shipped)
    return out


def run(size: int, maps: int, threads: list[int], repeats: int) -> dict[str, Any]:
    """maps/s of every planner at every thread count, best of ``repeats``."""
    data = generate_maps(maps, size, seed=0)
    before = torch.get_num_threads()
    rows = []
    try:
        for name, (policy, shipped) in planners(size).items():
            policy.plan_arrays(data[:2])  # compiles the kernel, warms the allocator
            for count in threads:
                torch.set_num_threads(count)
                best = float("inf")
                for _ in range(repeats):
                    started = time.perf_counter()
                    policy.plan_arrays(data)
                    best = min(best, time.perf_counter() - started)
                rows.append({"planner": name, "shipped": shipped, "threads": count, "maps_per_s": maps / best})
    finally:
        torch.set_num_threads(before)
    best_of = {r["planner"]: max(x["maps_per_s"] for x in rows if x["planner"] == r["planner"]) for r in rows}
    return {
        "size": size, "maps": maps, "repeats": repeats, "rows": rows, "best_maps_per_s": best_of,
        "ratio_to_vin_numba": {k: v / best_of["vin-numba"] for k, v in best_of.items()},
        "ratio_to_vin_torch": {k: v / best_of["vin-torch"] for k, v in best_of.items()},
        "machine": machine(processor=platform.processor(), torch=torch.__version__),
    }


def markdown_table(results: dict[str, Any]) -> str:
    """One row per planner and thread count, then the ratios at each planner's best."""
    lines = [f"Batched planning, {results['size']}x{results['size']}, {results['maps']:,} maps, best of "
             f"{results['repeats']}", "| planner | threads | maps/s |", "| --- | ---: | ---: |"]
    for r in results["rows"]:
        tail = "" if r["shipped"] else " (untrained: none shipped)"
        lines.append(f"| {r['planner']}{tail} | {r['threads']} | {r['maps_per_s']:,.0f} |")
    lines.append("\n| planner | best maps/s | / VIN kernel | / VIN torch |\n| --- | ---: | ---: | ---: |")
    for name, value in results["best_maps_per_s"].items():
        lines.append(f"| {name} | {value:,.0f} | {results['ratio_to_vin_numba'][name]:.3f} | "
                     f"{results['ratio_to_vin_torch'][name]:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print its table, write its JSON; return the results."""
    parser = benchmark_parser("planner_speed", __doc__, size=28)
    parser.add_argument("--maps", type=positive_int, default=512, help="maps planned per round")
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--repeats", type=positive_int, default=2, help="rounds per setting (the best is kept)")
    add_out(parser, "results/bench_planners.json")
    args = parser.parse_args(argv)
    try:
        threads = [positive_int(t) for t in args.threads.split(",")]
    except (TypeError, ValueError, argparse.ArgumentTypeError):
        parser.error(f"--threads must be comma-separated positive ints, got {args.threads!r}")
    return finish(run(args.size, args.maps, threads, args.repeats), markdown_table, args.out)


if __name__ == "__main__":
    main()
