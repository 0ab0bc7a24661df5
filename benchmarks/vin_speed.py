"""VIN speed: batched planning and one-VI-per-map training against the usual per-step way.

Measured side by side in one run, on the same maps and weights:

* ``plan``: :meth:`agents.VINPolicy.plan_arrays` (h and r folded, one VI pass
  per map, the rollout as array indexing), with the step budgets given;
* per-step: what public VIN code does to evaluate, one forward pass of the
  unfolded network per step with batch 1;
* unfolded batched forward: the network as trained (h and r apart), batched,
  without the rollout;
* training: maps/s of an imitation step with one VI pass per map shared by
  all its labelled states, against labelled states/s when each state has its
  own VI pass (batches of states, as public code trains).

Run: ``python -m benchmarks.vin_speed [--size 28] [--maps 2000] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch
import torch.nn.functional as F

from agents.policy import VINPolicy
from agents.vin import DEFAULT_K, VIN, vin_input
from gridnav.arguments import map_size, positive_int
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


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.vin_speed")
    parser.add_argument("--size", type=map_size, default=28)
    parser.add_argument("--maps", type=positive_int, default=2000)
    parser.add_argument("--per-step-maps", type=positive_int, default=20)
    parser.add_argument("--threads", type=positive_int, default=2)
    parser.add_argument("--out", default="results/bench_vin.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    size = args.size
    policy = VINPolicy.pretrained(size)
    vin = policy.vin
    maps = generate_maps(args.maps, size, seed=12345)
    budgets = default_budgets(optimal_steps(maps.obstacles, maps.starts, maps.goals))

    policy.plan_arrays(maps[:64], budgets[:64])  # warm-up
    t_plan = _best_of(lambda: policy.plan_arrays(maps, budgets))
    plan_rate = args.maps / t_plan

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
                logits = vin(x, torch.zeros(1, dtype=torch.long), torch.from_numpy(pos[:, 0]), torch.from_numpy(pos[:, 1]))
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

    results = {
        "machine": {"cpus": os.cpu_count(), "torch_threads": args.threads, "platform": platform.platform(),
                    "torch": torch.__version__},
        "size": size,
        "k": vin.k,
        "plan_maps_per_s": plan_rate,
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
    return "\n".join([
        f"VIN {r['size']}x{r['size']}, K = {r['k']}, {r['machine']['torch_threads']} threads",
        "| measurement | rate | reference | ratio |",
        "| --- | --- | --- | --- |",
        f"| plan (folded, one VI pass per map, array rollout) | {r['plan_maps_per_s']:,.0f} maps/s | "
        f"per-step forward, batch 1: {r['per_step_maps_per_s']:,.1f} maps/s | {r['plan_speedup_vs_per_step']:,.0f}x |",
        f"| unfolded batched forward (no rollout) | {r['unfolded_forward_maps_per_s']:,.0f} maps/s | | |",
        f"| training, one VI pass per map | {r['train_maps_per_s']:,.0f} maps/s = {r['train_states_per_s']:,.0f} states/s | "
        f"one VI pass per state: {r['per_state_train_states_per_s']:,.0f} states/s | {r['train_speedup_states']:,.1f}x |",
    ])


if __name__ == "__main__":
    main()
