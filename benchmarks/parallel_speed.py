"""Scale-out: ``gridnav reproduce --attacks all`` with ``--workers 1`` against ``--workers N``, outputs compared.

The same run (the shipped VIN, the first ``--test-maps`` solved held-out
maps, no figures) twice, into two fresh directories: all tasks in one process,
then in ``N`` worker processes (:mod:`gridnav.run.parallel`). The wall-clock
seconds of each, their ratio, the load average of the machine before and
after each run, and whether the outputs are identical: ``outcomes.npz`` and
``table1.csv`` byte for byte, ``results.json`` once its ``seconds`` are set
aside. A speed-up below ``N`` has two causes worth telling apart: the units
drawn from one random stream in map order (the Table 1 rows, the
query-matched baselines) run as one task each, and on a shared machine the
other jobs take cores (the load average says how many).

Opt-in (it takes minutes): ``python -m benchmarks --only parallel_speed``.

Usage::

    python -m benchmarks.parallel_speed [--size 28] [--test-maps 200] [--workers 2] [--attacks all]
        [--out results/bench_parallel.json]
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from benchmarks._common import add_out, benchmark_parser, finish, machine
from gridnav.cli.arguments import attack_set, positive_int, worker_count
from gridnav.studies.experiment import ReproduceConfig, reproduce

#: Held-out maps drawn beyond the training half: enough for the default test maps once the unsolved are dropped.
HELD_OUT_MARGIN = 1.25


def _timings_aside(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _timings_aside(v) for k, v in obj.items() if k != "seconds"}
    if isinstance(obj, list):
        return [_timings_aside(v) for v in obj]
    return obj


def _timed_run(config: ReproduceConfig) -> dict[str, Any]:
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    reproduce(config, log=lambda *_: None)
    return {"workers": config.workers, "seconds": time.perf_counter() - started,
            "load_average_before": load_before, "load_average_after": os.getloadavg()[0]}


def run(size: int, test_maps: int, workers: int, attacks: str) -> dict[str, Any]:
    held_out = max(int(test_maps * HELD_OUT_MARGIN) + 20, test_maps)
    common = dict(size=size, test_maps=test_maps, map_set_size=10_000 + held_out, train_maps=10_000,
                  attacks=attacks, figures=False, progress=False)
    rows = []
    with tempfile.TemporaryDirectory(prefix="gridnav-parallel-") as tmp:
        dirs = {n: Path(tmp) / f"workers{n}" for n in (1, workers)}
        for n, out in dirs.items():
            rows.append(_timed_run(ReproduceConfig(out_dir=str(out), workers=n, **common)))
        one, many = dirs[1], dirs[workers]
        identical = {name: (one / name).read_bytes() == (many / name).read_bytes()
                     for name in ("outcomes.npz", "table1.csv")}
        identical["results.json (timings aside)"] = (
            _timings_aside(json.loads((one / "results.json").read_text()))
            == _timings_aside(json.loads((many / "results.json").read_text())))
    return {
        "size": size, "test_maps": test_maps, "attacks": attacks, "rows": rows,
        "speed_up": rows[0]["seconds"] / rows[1]["seconds"], "identical": identical,
        "machine": machine(cpus=os.cpu_count(), torch_threads=torch.get_num_threads()),
    }


def markdown_table(results: dict[str, Any]) -> str:
    lines = [
        f"`gridnav reproduce --attacks {results['attacks']}`, {results['size']}x{results['size']}, "
        f"{results['test_maps']} test maps, {results['machine']['cpus']} CPUs",
        "| workers | seconds | load average before | load average after |", "| ---: | ---: | ---: | ---: |",
    ]
    for row in results["rows"]:
        lines.append(f"| {row['workers']} | {row['seconds']:.1f} | {row['load_average_before']:.2f} | "
                     f"{row['load_average_after']:.2f} |")
    same = ", ".join(f"{name} {'identical' if ok else 'DIFFERENT'}" for name, ok in results["identical"].items())
    lines.append(f"\n- speed-up: {results['speed_up']:.2f}x; {same}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print its table, write its JSON; return the results."""
    parser = benchmark_parser("parallel_speed", __doc__, size=28)
    parser.add_argument("--test-maps", type=positive_int, default=200, help="solved held-out maps attacked")
    parser.add_argument("--workers", type=worker_count, default=2, help="worker processes of the second run")
    parser.add_argument("--attacks", type=attack_set, default="all", help="reproduce's --attacks")
    add_out(parser, "results/bench_parallel.json")
    args = parser.parse_args(argv)
    if args.workers == 1:
        parser.error("--workers must be at least 2: the run with 1 is the reference")
    return finish(run(args.size, args.test_maps, args.workers, args.attacks), markdown_table, args.out)


if __name__ == "__main__":
    main()
