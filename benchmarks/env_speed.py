"""Steps per second of the GridNav environments beside MiniGrid, and render speed.

Every environment is built with ``gym.make`` (so with Gymnasium's default
wrappers) and driven by uniformly random actions, drawn up front so that the
sampling costs nothing; when an episode ends the environment is reset and the
reset is timed with the steps. GridNav's episodes are short (the budget is
2 x the optimal trajectory's states) and each reset draws a new map and runs
Dijkstra on it, so its numbers include many resets; MiniGrid's Empty room is
reset rarely (its budget is 1,024 steps at 16x16). Each row also splits the
time into its resets and its steps (``reset_us``, ``step_us``), and the
versions say whether GridNav's reset ran on the compiled kernels of
:mod:`gridnav_env.kernels` (numba installed) or on numpy and scipy.

Usage::

    python -m benchmarks.env_speed [--steps 20000] [--out results/bench_env.json]
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid environments; a dev dependency)
import numpy as np
import scipy

from benchmarks._common import benchmark_main, described
from gridnav.cli.arguments import positive_int
from gridnav_env import kernels

GRIDNAV_IDS = ("GridNav-16x16-v1", "GridNav-28x28-v1")
MINIGRID_ID = "MiniGrid-Empty-16x16-v0"
WARMUP_STEPS = 200


def _drive(env: gym.Env, actions: np.ndarray, render: bool = False) -> dict[str, float]:
    """Step ``env`` through ``actions`` (resetting when episodes end); return the timings.

    ``reset_seconds`` is the part of ``seconds`` spent in the resets (two clock
    reads per episode, against thousands of steps).
    """
    episodes = 0
    render_seconds = 0.0
    reset_seconds = 0.0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if render:
            t = time.perf_counter()
            env.render()
            render_seconds += time.perf_counter() - t
        if terminated or truncated:
            t = time.perf_counter()
            env.reset()
            reset_seconds += time.perf_counter() - t
            episodes += 1
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "episodes": episodes, "render_seconds": render_seconds,
            "reset_seconds": reset_seconds}


def measure_steps(env_id: str, steps: int, seed: int = 0) -> dict[str, Any]:
    """Random-action steps per second of ``env_id`` made with ``gym.make``."""
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    n_actions = int(env.action_space.n)
    env.reset(seed=seed)
    _drive(env, rng.integers(0, n_actions, size=WARMUP_STEPS))
    env.reset(seed=seed + 1)
    timing = _drive(env, rng.integers(0, n_actions, size=steps))
    env.close()
    episodes = timing["episodes"]
    return {
        "env_id": env_id,
        "steps": steps,
        "seconds": timing["seconds"],
        "steps_per_s": steps / timing["seconds"],
        "episodes": episodes,
        "reset_us": timing["reset_seconds"] / episodes * 1e6 if episodes else float("nan"),
        "step_us": (timing["seconds"] - timing["reset_seconds"]) / steps * 1e6,
    }


def measure_render(env_id: str, steps: int, seed: int = 0) -> dict[str, Any]:
    """``rgb_array`` frames per second: ``render()`` alone, and step + render together."""
    env = gym.make(env_id, render_mode="rgb_array")
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    frame = env.render()
    _drive(env, rng.integers(0, 8, size=WARMUP_STEPS), render=True)
    env.reset(seed=seed + 1)
    timing = _drive(env, rng.integers(0, 8, size=steps), render=True)
    env.close()
    return {
        "env_id": env_id,
        "frames": steps,
        "frame_shape": list(frame.shape),
        "render_seconds": timing["render_seconds"],
        "render_frames_per_s": steps / timing["render_seconds"],
        "step_and_render_per_s": steps / timing["seconds"],
    }


def _versions() -> dict[str, str]:
    """The versions of the libraries the rates depend on beyond :func:`benchmarks._common.versions`."""
    return {"scipy": scipy.__version__, "minigrid": getattr(minigrid, "__version__", "unknown"),
            "numba": getattr(kernels.numba, "__version__", "not installed"),  # kernels.numba is None without numba
            "gridnav_reset_kernels": "numba" if kernels.USE_NUMBA else "numpy and scipy"}


def markdown_table(results: dict[str, Any]) -> str:
    lines = [
        "| environment | steps | seconds | steps/s | episodes | us/reset | us/step, resets excluded |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in results["steps"]:
        lines.append(
            f"| {row['env_id']} | {row['steps']} | {row['seconds']:.2f} | "
            f"{row['steps_per_s']:,.0f} | {row['episodes']} | {row['reset_us']:.1f} | {row['step_us']:.2f} |"
        )
    lines.append("")
    for name, value in results["ratios"].items():
        lines.append(f"- {name}: {value:.2f}x")
    r = results["render"]
    lines.append(
        f"- rgb_array at {r['env_id']} ({r['frame_shape'][0]}x{r['frame_shape'][1]} px): "
        f"{r['render_frames_per_s']:,.0f} frames/s for render() alone, "
        f"{r['step_and_render_per_s']:,.0f} steps/s with a render every step"
    )
    lines.append(f"- GridNav resets on: {results['versions']['gridnav_reset_kernels']}")
    return "\n".join(lines)


def run(steps: int, seed: int = 0) -> dict[str, Any]:
    rows = [measure_steps(env_id, steps, seed) for env_id in (*GRIDNAV_IDS, MINIGRID_ID)]
    by_id = {row["env_id"]: row for row in rows}
    mini = by_id[MINIGRID_ID]["steps_per_s"]
    ratios = {f"{env_id} / {MINIGRID_ID}": by_id[env_id]["steps_per_s"] / mini for env_id in GRIDNAV_IDS}
    render = measure_render("GridNav-28x28-v1", steps, seed)
    return described("env_speed", {"seed": seed, "steps": rows, "ratios": ratios, "render": render}, **_versions())


def main(argv: list[str] | None = None) -> dict[str, Any]:
    options = {
        "--steps": {"type": positive_int, "default": 20000, "help": "timed steps per environment (default 20000)"},
        "--seed": {"type": int, "default": 0, "help": "seed of the environments and actions (default 0)"},
    }
    return benchmark_main("env_speed", __doc__, argv, lambda args: run(args.steps, args.seed), markdown_table,
                          "results/bench_env.json", options, size=None, defaults=False,
                          out_help="JSON output path (default results/bench_env.json)", announce=True)


if __name__ == "__main__":
    main()
