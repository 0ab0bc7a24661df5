"""Env-steps per second of the native ``GridNavVectorEnv`` against Gymnasium's ``SyncVectorEnv``.

Both vector envs run ``num_envs`` copies of ``GridNav-28x28-v1`` (by default
at 1, 64 and 1,024 envs) on uniformly random actions drawn up front, with
their own autoreset (next-step), and the rate is env-steps/s (steps x
``num_envs`` / seconds), the best of ``--repeats`` timed runs after a short
warm-up.

* native: ``gym.make_vec(id, N, vectorization_mode="vector_entry_point")``,
  drawing from its default pool of 4,096 maps, generated and planned once at
  construction (the pool's build time is reported apart and not in the
  rates); also timed with ``copy=False`` (the env's own observation buffer
  returned, no 2.4 MB copy per step at 1,024 envs).
* sync: ``gym.make_vec(id, N, vectorization_mode="sync", maps=pool)``, i.e.
  ``SyncVectorEnv`` of ``GridNavEnv`` on the same pool, so both draw the same
  maps; each ``GridNavEnv`` reset runs Dijkstra on its map. Sync runs take
  fewer steps at many envs (``--sync-env-steps`` in all).

Targets: >= 1,000,000 env-steps/s at 1,024 envs and >= 10x ``SyncVectorEnv``.

Usage::

    python -m benchmarks.vector_speed [--counts 1,64,1024] [--out results/bench_vector.json]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks._common import benchmark_main, described
from gridnav.cli.arguments import positive_int

ENV_ID = "GridNav-28x28-v1"
TARGET_ENV_STEPS_PER_S = 1_000_000
TARGET_RATIO = 10.0
TARGET_NUM_ENVS = 1024
WARMUP_STEPS = 5


def _counts(text: str) -> list[int]:
    return [positive_int(part) for part in text.split(",") if part.strip()]


def _steps_for(total_env_steps: int, num_envs: int, low: int, high: int) -> int:
    return int(min(max(total_env_steps // num_envs, low), high))


def time_vector_env(envs: gym.vector.VectorEnv, steps: int, repeats: int, seed: int) -> dict[str, Any]:
    """Best-of-``repeats`` env-steps/s of ``envs`` over ``steps`` random steps each."""
    rng = np.random.default_rng(seed)
    n = envs.num_envs
    envs.reset(seed=seed)
    for actions in rng.integers(0, 8, size=(WARMUP_STEPS, n)):
        envs.step(actions)
    best = float("inf")
    for _ in range(repeats):
        actions = rng.integers(0, 8, size=(steps, n))
        start = time.perf_counter()
        for a in actions:
            envs.step(a)
        best = min(best, time.perf_counter() - start)
    return {"steps": steps, "seconds": best, "env_steps_per_s": steps * n / best}


def measure(num_envs: int, args: argparse.Namespace, pool) -> dict[str, Any]:
    native = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    native_steps = _steps_for(args.native_env_steps, num_envs, 50, 20_000)
    row: dict[str, Any] = {"num_envs": num_envs}
    row["native"] = time_vector_env(native, native_steps, args.repeats, args.seed)
    native.close()
    shared = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", copy=False)
    row["native_no_copy"] = time_vector_env(shared, native_steps, args.repeats, args.seed)
    shared.close()
    sync = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="sync", maps=pool)
    sync_steps = _steps_for(args.sync_env_steps, num_envs, 10, 20_000)
    row["sync"] = time_vector_env(sync, sync_steps, args.repeats, args.seed)
    sync.close()
    row["ratio"] = row["native"]["env_steps_per_s"] / row["sync"]["env_steps_per_s"]
    return row


def markdown_table(results: dict[str, Any]) -> str:
    lines = [
        f"{results['env_id']}, random actions, env-steps/s (best of {results['repeats']}); "
        f"native draws from its pool of {results['pool']['size']} maps (seed {results['pool']['seed']}, "
        f"built once in {results['pool']['build_seconds']:.1f} s), sync from the same pool",
        "",
        "| envs | native | native, copy=False | SyncVectorEnv | native / sync | native steps | sync steps |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in results["rows"]:
        lines.append(
            f"| {row['num_envs']} | {row['native']['env_steps_per_s']:,.0f} | "
            f"{row['native_no_copy']['env_steps_per_s']:,.0f} | {row['sync']['env_steps_per_s']:,.0f} | "
            f"{row['ratio']:.1f}x | {row['native']['steps']} | {row['sync']['steps']} |"
        )
    t = results["targets"]
    if t["measured_at_num_envs"] is not None:
        lines.append("")
        lines.append(
            f"- at {t['num_envs']} envs: {t['env_steps_per_s']:,.0f} env-steps/s "
            f"(target >= {t['target_env_steps_per_s']:,}: {'met' if t['env_steps_per_s_met'] else 'NOT met'}), "
            f"{t['ratio']:.1f}x SyncVectorEnv (target >= {t['target_ratio']:.0f}x: "
            f"{'met' if t['ratio_met'] else 'NOT met'})"
        )
    return "\n".join(lines)




def run(args: argparse.Namespace) -> dict[str, Any]:
    start = time.perf_counter()
    probe = gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="vector_entry_point")  # builds the cached pool
    build_seconds = time.perf_counter() - start
    pool = probe.unwrapped.maps
    probe.close()
    rows = [measure(n, args, pool) for n in args.counts]
    at = next((r for r in rows if r["num_envs"] == TARGET_NUM_ENVS), None)
    targets = {
        "num_envs": TARGET_NUM_ENVS,
        "measured_at_num_envs": None if at is None else TARGET_NUM_ENVS,
        "target_env_steps_per_s": TARGET_ENV_STEPS_PER_S,
        "target_ratio": TARGET_RATIO,
        "env_steps_per_s": None if at is None else at["native"]["env_steps_per_s"],
        "ratio": None if at is None else at["ratio"],
        "env_steps_per_s_met": None if at is None else at["native"]["env_steps_per_s"] >= TARGET_ENV_STEPS_PER_S,
        "ratio_met": None if at is None else at["ratio"] >= TARGET_RATIO,
    }
    return described("vector_speed", {
        "env_id": ENV_ID,
        "seed": args.seed,
        "repeats": args.repeats,
        "pool": {"size": probe.unwrapped.pool_size, "seed": probe.unwrapped.pool_seed, "build_seconds": build_seconds},
        "rows": rows,
        "targets": targets,
    })


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print its markdown table, write its JSON; return the results."""
    options = {
        "--counts": {"type": _counts, "default": [1, 64, 1024], "help": "numbers of envs (default 1,64,1024)"},
        "--native-env-steps": {"type": positive_int, "default": 500_000,
                               "help": "env-steps per native timed run (default 500000; 50..20000 steps)"},
        "--sync-env-steps": {"type": positive_int, "default": 10_000,
                             "help": "env-steps per SyncVectorEnv timed run (default 10000; 10..20000 steps)"},
        "--repeats": {"type": positive_int, "default": 3, "help": "timed runs, best kept (default 3)"},
        "--seed": {"type": int, "default": 0, "help": "seed of the envs and actions (default 0)"},
    }
    return benchmark_main("vector_speed", __doc__, argv, run, markdown_table, "results/bench_vector.json", options,
                          size=None, defaults=False, out_help="JSON output (default results/bench_vector.json)",
                          announce=True)


if __name__ == "__main__":
    main()
