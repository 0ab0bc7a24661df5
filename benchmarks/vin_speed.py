"""VIN speed: batched planning and one-VI-per-map training against the usual per-step way.

Measured side by side in one run, on the same maps and weights:

* ``plan``: :meth:`agents.VINPolicy.plan_arrays` (h and r folded, one VI pass
  per map, the rollout as array indexing), with the step budgets given, on
  both backends: the fused numba kernel (:mod:`agents.vi_kernel`, when numba
  is installed) and torch; also their value iteration alone
  (:meth:`~agents.VINPolicy.action_maps`), and the kernel's share of the
  compute bound (multiply-adds per map x maps/s over cores x clock x 2 FMA
  units x SIMD lanes, float32);
* per-step: what public VIN code does to evaluate, one forward pass of the
  unfolded network per step with batch 1;
* unfolded batched forward: the network as trained (h and r apart), batched,
  without the rollout;
* training: maps/s of an imitation step with one VI pass per map shared by
  all its labelled states, against labelled states/s when each state has its
  own VI pass (batches of states, as public code trains).

* by machine: the CPU's model and SIMD features, the target numba compiles
  for, and value iteration alone at every thread count of ``--thread-counts``
  on both backends (torch's own thread setting for the torch path), with the
  kernel's best against torch's best: the figure to quote per machine.

Run: ``python -m benchmarks.vin_speed [--size 28] [--maps 2000] [--thread-counts 1,2] [--out FILE]``.
The load average before and after is recorded: on a shared machine, compare
the ratios measured in one run rather than absolute rates.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from agents.policy import VINPolicy
from agents.vi_kernel import ACTIONS, CHANNELS, NUMBA_AVAILABLE
from agents.vin import DEFAULT_K, VIN, vin_input
from benchmarks._common import benchmark_parser
from gridnav.cli.arguments import positive_int
from gridnav_env.datasets import generate_maps
from gridnav_env.grid import move
from gridnav_env.planning import default_budgets
from gridnav_env.rollouts import optimal_steps
from gridnav_env.storage import write_json_atomic


def _best_of(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def multiply_adds_per_map(size: int, k: int) -> int:
    """Multiply-adds of one folded VI pass and its logits on a ``size`` x ``size`` map.

    The folded reward conv (2 x 9 taps), ``q_r`` (10 x 9), K convolutions of
    ``v`` with ``w`` (10 x 9 each; K - 1 iterations and the final q) and the
    logits (8 x 10) at every cell: 2.69 M at 28x28 with K = 36.
    """
    per_cell = 2 * 9 + CHANNELS * 9 + k * CHANNELS * 9 + ACTIONS * CHANNELS
    return per_cell * size * size


def peak_multiply_adds_per_s(cores: int) -> tuple[float, dict]:
    """The float32 multiply-add bound of ``cores`` cores: cores x clock x 2 FMA units x SIMD lanes.

    Clock and vector width are read from ``/proc/cpuinfo`` (Linux x86; 16
    lanes with AVX-512, 8 with AVX2); 0.0 where they cannot be read.
    """
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return 0.0, {}
    mhz = [float(line.split(":")[1]) for line in info.splitlines() if line.startswith("cpu MHz")]
    flags = next((line.split(":")[1].split() for line in info.splitlines() if line.startswith("flags")), [])
    lanes = 16 if "avx512f" in flags else 8 if "avx2" in flags else 4
    if not mhz:
        return 0.0, {}
    ghz = max(mhz) / 1000
    return cores * ghz * 1e9 * 2 * lanes, {"cores": cores, "ghz": ghz, "float32_lanes": lanes, "fma_units": 2}


#: The SIMD features worth naming, as /proc/cpuinfo spells them.
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "amx_tile",
              "neon", "asimd")


def cpu_description() -> dict:
    """The CPU's model name, its SIMD features among :data:`SIMD_FLAGS`, and the CPU numba compiles for."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model in ("", platform.machine(), platform.processor()):
                model = value.strip()
            elif key.strip() in ("flags", "Features") and not flags:
                flags = set(value.split())
    except OSError:
        pass
    try:
        import llvmlite.binding as llvm  # numba's compiler: the CPU its kernels target
        from numba.core import config

        target = config.CPU_NAME or llvm.get_host_cpu_name()  # NUMBA_CPU_NAME, where set, overrides the host
    except ImportError:
        target = None
    return {"model": model, "simd": [f for f in SIMD_FLAGS if f in flags], "numba_target_cpu": target}


def thread_sweep(vin: VIN, size: int, maps, counts: list[int]) -> dict:
    """Value iteration alone (``action_maps``) at each thread count, on both backends, best of three each."""
    rows, previous = [], torch.get_num_threads()
    torch_policy = VINPolicy(vin, size, backend="torch")
    kernel = VINPolicy(vin, size, backend="numba") if NUMBA_AVAILABLE else None
    try:
        for n in counts:
            torch.set_num_threads(n)  # the torch path's threads, and the kernel's (action_maps passes it on)
            row = {"threads": n,
                   "torch_maps_per_s": len(maps) / _best_of(lambda: torch_policy.action_maps(maps.obstacles,
                                                                                            maps.goals))}
            if kernel is not None:
                row["numba_maps_per_s"] = len(maps) / _best_of(lambda: kernel.action_maps(maps.obstacles, maps.goals))
            rows.append(row)
    finally:
        torch.set_num_threads(previous)
    best_torch = max(rows, key=lambda r: r["torch_maps_per_s"])
    out = {"rows": rows, "torch_best_threads": best_torch["threads"]}
    if kernel is not None:
        best_kernel = max(rows, key=lambda r: r["numba_maps_per_s"])
        out.update(numba_best_threads=best_kernel["threads"],
                   numba_best_over_torch_best=best_kernel["numba_maps_per_s"] / best_torch["torch_maps_per_s"])
    return out


def _counts(text: str) -> list[int]:
    counts = [positive_int(part) for part in text.split(",") if part]
    if not counts:
        raise argparse.ArgumentTypeError(f"--thread-counts must list positive ints, got {text!r}")
    return sorted(set(counts))


def main(argv: list[str] | None = None) -> dict:
    parser = benchmark_parser("vin_speed", None, defaults=False, size=28)
    parser.add_argument("--maps", type=positive_int, default=2000)
    parser.add_argument("--per-step-maps", type=positive_int, default=20)
    parser.add_argument("--threads", type=positive_int, default=2)
    parser.add_argument("--thread-counts", type=_counts, default=None,
                        help="thread counts of the by-machine sweep (default: 1 up to the cores)")
    parser.add_argument("--out", default="results/bench_vin.json")
    args = parser.parse_args(argv)
    counts = args.thread_counts or list(range(1, (os.cpu_count() or 1) + 1))
    torch.set_num_threads(args.threads)

    load_before = os.getloadavg()
    size = args.size
    policy = VINPolicy.pretrained(size)
    policy.backend = "torch"
    vin = policy.vin
    maps = generate_maps(args.maps, size, seed=12345)
    budgets = default_budgets(optimal_steps(maps.obstacles, maps.starts, maps.goals))

    policy.plan_arrays(maps[:64], budgets[:64])  # warm-up
    t_plan = _best_of(lambda: policy.plan_arrays(maps, budgets))
    torch_plan_rate = args.maps / t_plan
    torch_vi_rate = args.maps / _best_of(lambda: policy.action_maps(maps.obstacles, maps.goals))
    numba_plan_rate = numba_vi_rate = None
    if NUMBA_AVAILABLE:
        fast = VINPolicy(vin, size, backend="numba")
        fast.plan_arrays(maps[:64], budgets[:64])  # warm-up (and the first call's compilation, unless cached)
        numba_plan_rate = args.maps / _best_of(lambda: fast.plan_arrays(maps, budgets), repeats=5)
        numba_vi_rate = args.maps / _best_of(lambda: fast.action_maps(maps.obstacles, maps.goals), repeats=5)
    plan_rate = max(torch_plan_rate, numba_plan_rate or 0.0)
    macs = multiply_adds_per_map(size, vin.k)
    peak, peak_basis = peak_multiply_adds_per_s(min(args.threads, os.cpu_count() or 1))

    # Per-step evaluation, batch 1, unfolded network: one forward pass per step.
    m = args.per_step_maps

    @torch.no_grad()
    def per_step():
        for i in range(m):
            x = vin_input(torch.from_numpy(maps.obstacles[i : i + 1]), torch.from_numpy(maps.goals[i : i + 1]))
            pos = maps.starts[i : i + 1].copy()
            for _ in range(budgets[i]):
                if (pos[0] == maps.goals[i]).all():
                    break
                logits = vin(
                    x, torch.zeros(1, dtype=torch.long), torch.from_numpy(pos[:, 0]), torch.from_numpy(pos[:, 1])
                )
                pos = move(maps.obstacles[i], pos, logits.argmax(1).numpy())

    t_step = _best_of(per_step, repeats=1)
    per_step_rate = m / t_step

    @torch.no_grad()
    def unfolded():
        for lo in range(0, args.maps, 128):
            x = vin_input(torch.from_numpy(maps.obstacles[lo : lo + 128]), torch.from_numpy(maps.goals[lo : lo + 128]))
            vin.logits_map(x, fold=False)

    t_unfolded = _best_of(unfolded, repeats=1)
    unfolded_rate = args.maps / t_unfolded

    # Training: one VI pass per map, 7 trajectories x ~L states share it ...
    train_vin = VIN(DEFAULT_K[size])
    opt = torch.optim.RMSprop(train_vin.parameters(), lr=1e-3)
    b = 32
    states_per_map = 7 * int(np.mean(budgets) / 2)
    x = vin_input(torch.from_numpy(maps.obstacles[:b]), torch.from_numpy(maps.goals[:b]))
    idx = torch.arange(b).repeat_interleave(states_per_map)
    rows = torch.randint(1, size - 1, (len(idx),))
    cols = torch.randint(1, size - 1, (len(idx),))
    target = torch.randint(0, 8, (len(idx),))

    def train_step(x, idx, rows, cols, target):
        loss = F.cross_entropy(train_vin(x, idx, rows, cols), target)
        opt.zero_grad()
        loss.backward()
        opt.step()

    t_train = _best_of(lambda: train_step(x, idx, rows, cols, target))
    train_maps_rate = b / t_train
    train_states_rate = len(idx) / t_train
    # ... against each labelled state with its own VI pass (a batch of 128 states).
    xs = x[idx[:128]]
    t_state = _best_of(lambda: train_step(xs, torch.arange(128), rows[:128], cols[:128], target[:128]))
    per_state_rate = 128 / t_state

    sweep = thread_sweep(vin, size, maps, counts)
    torch.set_num_threads(args.threads)

    results = {
        "cpu": cpu_description(),
        "thread_sweep": sweep,
        "machine": {"cpus": os.cpu_count(), "torch_threads": args.threads, "platform": platform.platform(),
                    "torch": torch.__version__, "load_average_before": load_before,
                    "load_average_after": os.getloadavg(), "peak_basis": peak_basis},
        "size": size,
        "k": vin.k,
        "plan_maps_per_s": plan_rate,
        "plan_torch_maps_per_s": torch_plan_rate,
        "plan_numba_maps_per_s": numba_plan_rate,
        "plan_numba_speedup_vs_torch": None if numba_plan_rate is None else numba_plan_rate / torch_plan_rate,
        "vi_torch_maps_per_s": torch_vi_rate,
        "vi_numba_maps_per_s": numba_vi_rate,
        "vi_numba_speedup_vs_torch": None if numba_vi_rate is None else numba_vi_rate / torch_vi_rate,
        "multiply_adds_per_map": macs,
        "peak_multiply_adds_per_s": peak,
        "vi_numba_compute_bound_fraction": None if numba_vi_rate is None or not peak else numba_vi_rate * macs / peak,
        "vi_torch_compute_bound_fraction": torch_vi_rate * macs / peak if peak else None,
        "per_step_maps_per_s": per_step_rate,
        "plan_speedup_vs_per_step": plan_rate / per_step_rate,
        "unfolded_forward_maps_per_s": unfolded_rate,
        "train_maps_per_s": train_maps_rate,
        "train_states_per_s": train_states_rate,
        "per_state_train_states_per_s": per_state_rate,
        "train_speedup_states": train_states_rate / per_state_rate,
    }
    print(format_table(results))
    write_json_atomic(args.out, results)
    return results


def format_table(r: dict) -> str:
    load = r["machine"].get("load_average_before")
    header = [
        f"VIN {r['size']}x{r['size']}, K = {r['k']}, {r['machine']['torch_threads']} threads"
        + (f", load average {load[0]:.2f} before the run" if load else ""),
        "| measurement | rate | reference | ratio |",
        "| --- | --- | --- | --- |",
    ]
    if r.get("plan_numba_maps_per_s") is not None:
        bound = r.get("vi_numba_compute_bound_fraction")
        header += [
            f"| plan, numba kernel | {r['plan_numba_maps_per_s']:,.0f} maps/s | "
            f"plan, torch: {r['plan_torch_maps_per_s']:,.0f} maps/s | {r['plan_numba_speedup_vs_torch']:.1f}x |",
            f"| value iteration alone, numba kernel | {r['vi_numba_maps_per_s']:,.0f} maps/s"
            + (f" ({100 * bound:.0f}% of the compute bound)" if bound else "")
            + f" | torch: {r['vi_torch_maps_per_s']:,.0f} maps/s | {r['vi_numba_speedup_vs_torch']:.1f}x |",
        ]
    cpu, sweep = r.get("cpu"), r.get("thread_sweep")
    if cpu and sweep:
        lines = [f"CPU: {cpu['model']}; SIMD: {', '.join(cpu['simd']) or 'none named'}; "
                 f"numba targets {cpu['numba_target_cpu']}", "| threads | VI, numba kernel | VI, torch |",
                 "| --- | --- | --- |"]
        for row in sweep["rows"]:
            kernel = f"{row['numba_maps_per_s']:,.0f} maps/s" if "numba_maps_per_s" in row else "no numba"
            lines.append(f"| {row['threads']} | {kernel} | {row['torch_maps_per_s']:,.0f} maps/s |")
        if "numba_best_over_torch_best" in sweep:
            lines.append(f"the kernel at its best ({sweep['numba_best_threads']} threads) against torch at its best "
                         f"({sweep['torch_best_threads']} threads): {sweep['numba_best_over_torch_best']:.1f}x")
        lines += ["", *header]
    else:
        lines = header
    return "\n".join(lines + [
        f"| plan, faster backend (folded, one VI pass per map, array rollout) | {r['plan_maps_per_s']:,.0f} maps/s | "
        f"per-step forward, batch 1: {r['per_step_maps_per_s']:,.1f} maps/s | {r['plan_speedup_vs_per_step']:,.0f}x |",
        f"| unfolded batched forward (no rollout) | {r['unfolded_forward_maps_per_s']:,.0f} maps/s | | |",
        f"| training, one VI pass per map | {r['train_maps_per_s']:,.0f} maps/s = "
        f"{r['train_states_per_s']:,.0f} states/s | "
        f"one VI pass per state: {r['per_state_train_states_per_s']:,.0f} states/s | "
        f"{r['train_speedup_states']:,.1f}x |",
    ])


if __name__ == "__main__":
    main()
