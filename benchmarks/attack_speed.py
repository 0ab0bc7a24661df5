"""Attacked evaluation: env-steps per second under the paper's attack, single-env wrapper against the vector attack.

Random actions (drawn up front) play maps attacked with the paper's method
(``n_obstacles`` of its top 5 against the shipped VIN's path), so the rate
measures the environment and the attack: every episode start costs a victim
rollout (one VI pass of the VIN), a scoring of the map and the attacked map's
Dijkstra:

* wrapper: ``SyncVectorEnv`` (``gym.make_vec(id, N, vectorization_mode="sync",
  wrappers=[ObstacleAttackWrapper])``): one attack per episode start, one
  VI pass per map for the victim path;
* vector: ``VectorObstacleAttack(gym.make_vec(id, N))`` on the native env:
  the attacks of all sub-envs that start an episode in a step in one batched
  call (one batched victim rollout).

The rate is env-steps/s (steps x ``num_envs`` / seconds) after a warm-up; the
number of attacked episodes is reported beside it.

Usage::

    python -m benchmarks.attack_speed [--size 28] [--num-envs 64] [--steps 200] [--out results/bench_attack.json]
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import gridnav_env  # noqa: F401  (registers the ids)
from agents.policy import VINPolicy
from attacks import ObstacleAttackWrapper, VectorObstacleAttack
from benchmarks._common import benchmark_main, machine, table_head
from gridnav.cli.arguments import positive_int

WARMUP_STEPS = 3


def _drive(envs: gym.vector.VectorEnv, steps: int, seed: int) -> dict[str, float]:
    actions = np.random.default_rng(seed).integers(0, 8, (WARMUP_STEPS + steps, envs.num_envs))
    envs.reset(seed=seed)
    for t in range(WARMUP_STEPS):
        envs.step(actions[t])
    episodes = 0
    start = time.perf_counter()
    for t in range(WARMUP_STEPS, WARMUP_STEPS + steps):
        _, _, terminated, truncated, _ = envs.step(actions[t])
        episodes += int((terminated | truncated).sum())
    seconds = time.perf_counter() - start
    return {"env_steps": steps * envs.num_envs, "seconds": seconds, "episodes": episodes,
            "env_steps_per_s": steps * envs.num_envs / seconds}


def run(size: int, num_envs: int, steps: int, n_obstacles: int, seed: int) -> dict[str, Any]:
    env_id = f"GridNav-{size}x{size}-v0"
    vin = VINPolicy.pretrained(size)
    attack = {"victim": vin, "n_obstacles": n_obstacles, "strategy": "paper"}
    wrapper = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                           wrappers=[lambda env: ObstacleAttackWrapper(env, **attack)])
    vector = VectorObstacleAttack(gym.make_vec(env_id, num_envs=num_envs), **attack)
    rows = {"wrapper": _drive(wrapper, steps, seed), "vector": _drive(vector, steps, seed)}
    return {
        "env_id": env_id, "num_envs": num_envs, "n_obstacles": n_obstacles, "strategy": "paper",
        "rows": rows, "vector_over_wrapper": rows["vector"]["env_steps_per_s"] / rows["wrapper"]["env_steps_per_s"],
        "machine": machine(torch_threads=torch.get_num_threads()),
    }


def markdown_table(results: dict[str, Any]) -> str:
    lines = table_head(f"{results['env_id']}, {results['num_envs']} envs, random actions, paper attack against the "
                       f"VIN, n = {results['n_obstacles']}",
                       ["attack", "env-steps", "seconds", "episodes", "env-steps/s"], "lrrrr")
    for name, row in results["rows"].items():
        lines.append(f"| {name} | {row['env_steps']:,} | {row['seconds']:.2f} | {row['episodes']:,} | "
                     f"{row['env_steps_per_s']:,.0f} |")
    lines.append(f"\n- vector attack / single-env wrapper: {results['vector_over_wrapper']:.1f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print its table, write its JSON; return the results."""
    options = {"--num-envs": {"type": positive_int, "default": 64, "help": "sub-environments"},
               "--steps": {"type": positive_int, "default": 200, "help": "timed vector steps"},
               "--n-obstacles": {"type": positive_int, "default": 2, "help": "obstacles per attacked map"},
               "--seed": {"type": int, "default": 0}}
    return benchmark_main("attack_speed", __doc__, argv, lambda a: run(a.size, a.num_envs, a.steps, a.n_obstacles,
                                                                     a.seed), markdown_table,
                          "results/bench_attack.json", options)


if __name__ == "__main__":
    main()
