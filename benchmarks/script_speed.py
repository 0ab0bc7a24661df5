"""An ordinary RL script's costs: torch beside the VI kernel, forked vector envs, first contact.

Every figure comes from a fresh Python process, so that one measurement's threads, caches and
imports do not leak into the next:

* ``learn``: SB3 PPO ``learn`` of ``--steps`` steps on ``GridNav-8x8-v1`` (``MlpPolicy``, 2 envs),
  in a process that first plans ``--plan-maps`` 28x28 maps with the shipped VIN (the numba kernel)
  and in one that does not, with torch's default threads and with one; the ratio of the two (at
  least 0.8 is the target: the package's threads must not slow the user's torch code).
* ``fork``: the time to the first ``reset`` of ``gym.vector.AsyncVectorEnv`` of two attacked envs
  (victim ``"vin"``), under each start method, in a process that trained PPO and planned with the
  VIN first (the order of an RL script); ``ok`` False where the workers died or hung (``--timeout``).
* ``help``: ``gridnav --help`` and ``gridnav reproduce --help``, best of three.
* ``first_run``: ``gridnav reproduce --test-maps N`` with an empty numba cache (a fresh
  ``NUMBA_CACHE_DIR``: every kernel compiles) and then again with that cache warm.

Opt-in (it takes minutes): ``python -m benchmarks --only script_speed``.

Usage::

    python -m benchmarks.script_speed [--steps 2048] [--plan-maps 2048] [--test-maps 100] [--timeout 120]
        [--skip first_run,...] [--out results/bench_script.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

from gridnav_env.storage import write_json_atomic

PARTS = ("learn", "fork", "help", "first_run")

_LEARN = """
import time, torch
{threads}
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
import gridnav_env
if {plan}:
    from agents import VINPolicy
    from gridnav_env.datasets import generate_maps
    VINPolicy.pretrained(28).plan(generate_maps({plan_maps}, 28, seed=0))
model = PPO("MlpPolicy", make_vec_env("GridNav-8x8-v1", n_envs=2, seed=0), n_steps=512, batch_size=64, seed=0)
t = time.perf_counter(); model.learn({steps}); print(time.perf_counter() - t)
"""

_FORK = """
import time, gymnasium as gym
import gridnav_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from agents import VINPolicy
from attacks import ObstacleAttackWrapper
from gridnav_env.datasets import generate_maps

def make():
    return ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim="vin", n_obstacles=2)

if __name__ == "__main__":
    PPO("MlpPolicy", make_vec_env("GridNav-8x8-v1", n_envs=2), n_steps=256, batch_size=64).learn(512)
    VINPolicy.pretrained(8).plan(generate_maps(64, size=8, seed=1))
    t = time.perf_counter()
    venv = gym.vector.AsyncVectorEnv([make, make], context="{method}")
    venv.reset(seed=0)
    venv.step(venv.action_space.sample())
    print(time.perf_counter() - t)
    venv.close()
"""


def _python(code: str, timeout: float, env: dict[str, str] | None = None) -> tuple[bool, float | None, str]:
    """Run ``code`` in a fresh interpreter; its last stdout line is a number of seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "script.py"
        script.write_text(textwrap.dedent(code))
        try:
            done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=timeout,
                                  env=env, cwd=os.getcwd())
        except subprocess.TimeoutExpired:
            return False, None, f"killed after {timeout:.0f} s"
    if done.returncode != 0:
        return False, None, (done.stderr.strip().splitlines() or ["exit status %d" % done.returncode])[-1]
    return True, float(done.stdout.strip().splitlines()[-1]), ""


def _command(argv: list[str], timeout: float, env: dict[str, str] | None = None) -> float:
    started = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, timeout=timeout, env=env)
    return time.perf_counter() - started


def measure_learn(steps: int, plan_maps: int, timeout: float) -> dict[str, Any]:
    rows = {}
    for threads in ("default", "1"):
        setting = "" if threads == "default" else "torch.set_num_threads(1)"
        for plan in (False, True):
            ok, seconds, why = _python(_LEARN.format(threads=setting, plan=plan, plan_maps=plan_maps, steps=steps),
                                       timeout)
            rows[f"threads_{threads}_{'after_plan' if plan else 'plain'}_s"] = seconds if ok else why
    for threads in ("default", "1"):
        plain, after = rows[f"threads_{threads}_plain_s"], rows[f"threads_{threads}_after_plan_s"]
        if isinstance(plain, float) and isinstance(after, float):
            rows[f"threads_{threads}_speed_ratio"] = plain / after  # at least 0.8: planning costs torch little
    return rows


def measure_fork(timeout: float) -> dict[str, Any]:
    rows = {}
    for method in ("fork", "forkserver", "spawn"):
        ok, seconds, why = _python(_FORK.format(method=method), timeout)
        rows[method] = {"ok": ok, "first_reset_and_step_s": seconds, **({"error": why} if why else {})}
    return rows


def measure_help() -> dict[str, float]:
    gridnav = [sys.executable, "-m", "gridnav"]
    return {"help_s": min(_command([*gridnav, "--help"], 60) for _ in range(3)),
            "reproduce_help_s": min(_command([*gridnav, "reproduce", "--help"], 60) for _ in range(3))}


def measure_first_run(test_maps: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}
        argv = [sys.executable, "-m", "gridnav", "reproduce", "--test-maps", str(test_maps), "--quiet",
                "--no-figures"]
        cold = _command([*argv, "--out", str(Path(tmp) / "cold")], 1800, env)
        warm = _command([*argv, "--out", str(Path(tmp) / "warm")], 1800, env)
    return {"test_maps": test_maps, "cold_s": cold, "warm_s": warm, "compile_s": cold - warm}


def run(steps: int, plan_maps: int, test_maps: int, timeout: float, skip: set[str]) -> dict[str, Any]:
    results: dict[str, Any] = {
        "benchmark": "script_speed",
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                    "load_average_before": os.getloadavg()[0]},
    }
    if "learn" not in skip:
        results["learn"] = {"steps": steps, "plan_maps": plan_maps, **measure_learn(steps, plan_maps, timeout)}
    if "fork" not in skip:
        results["fork"] = measure_fork(timeout)
    if "help" not in skip:
        results["help"] = measure_help()
    if "first_run" not in skip:
        results["first_run"] = measure_first_run(test_maps)
    results["machine"]["load_average_after"] = os.getloadavg()[0]
    return results


def markdown_table(results: dict[str, Any]) -> str:
    lines = ["| measurement | value |", "| --- | --- |"]
    for part in PARTS:
        for key, value in (results.get(part) or {}).items():
            shown = json.dumps(value) if isinstance(value, dict) else (f"{value:.3g}" if isinstance(value, float)
                                                                        else str(value))
            lines.append(f"| {part}.{key} | {shown} |")
    return "\n".join(lines)


def _parts(text: str) -> set[str]:
    names = {p for p in text.split(",") if p}
    unknown = names - set(PARTS)
    if unknown:
        raise argparse.ArgumentTypeError(f"--skip takes names among {', '.join(PARTS)}, got {sorted(unknown)}")
    return names


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from gridnav.cli.arguments import positive_int

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=positive_int, default=2048, help="PPO steps of each learn run")
    parser.add_argument("--plan-maps", type=positive_int, default=2048, help="28x28 maps planned before learn")
    parser.add_argument("--test-maps", type=positive_int, default=100, help="test maps of the first-run reproduce")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds before a measurement is killed")
    parser.add_argument("--skip", type=_parts, default=set(), help=f"comma-separated among {', '.join(PARTS)}")
    parser.add_argument("--out", default="results/bench_script.json")
    args = parser.parse_args(argv)
    results = run(args.steps, args.plan_maps, args.test_maps, args.timeout, args.skip)
    write_json_atomic(args.out, results)
    print(markdown_table(results))
    return results


if __name__ == "__main__":
    main()
