"""Choose the scorer's theta1, theta2 and omega3, which the paper does not give.

Every combination of the grid attacks the same validation maps (held-out maps
the VIN solves that are not among the experiment's test maps) with the
paper's method for n = 1, 2, 3 and the same random draws; the combination with
the highest mean success (``steps`` criterion) wins. Each combination is
saved as it finishes, so ``--resume`` continues an interrupted sweep.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from attacks.evaluation import choose_all, clean_runs, rollout_outcomes
from attacks.strategies import AttackParams
from gridnav_env.storage import write_json_atomic

from .experiment import ReproduceConfig, load_policy, split_maps


@dataclass
class SweepConfig:
    """Settings of ``gridnav sweep``: the grid of scorer settings, the validation maps, the output file."""

    size: int = 28
    validation_maps: int = 2_000
    #: The experiment's maps (defaults: :class:`gridnav.protocol.MapProtocol`'s); the validation maps are the
    #: held-out maps the VIN solves beyond the first ``test_maps``.
    map_set_size: int = ReproduceConfig.map_set_size
    train_maps: int = ReproduceConfig.train_maps
    test_maps: int = ReproduceConfig.test_maps
    theta1: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
    theta2: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
    omega3: tuple[float, ...] = (0.0, 0.05)
    n_values: tuple[int, ...] = (1, 2, 3)
    seed: int = 0
    checkpoint: str | None = None
    out: str = "results/sweep.json"
    progress: bool = True


def sweep(config: SweepConfig, resume: bool = False, log: Callable[[str], None] = print) -> dict:
    """Run the sweep; writes ``config.out`` after every setting and returns the rows and the best one."""
    grid = list(itertools.product(config.theta1, config.theta2, config.omega3))
    for t1, t2, w3 in grid:
        AttackParams(theta1=t1, theta2=t2, omega3=w3)
    base = ReproduceConfig(
        size=config.size, map_set_size=config.map_set_size, train_maps=config.train_maps, test_maps=config.test_maps,
        checkpoint=config.checkpoint, progress=config.progress,
    )
    policy = load_policy(base)
    _, val_maps, _ = split_maps(policy, base)
    if len(val_maps) < config.validation_maps:
        raise ValueError(f"validation_maps={config.validation_maps} but only {len(val_maps)} are available")
    val = clean_runs(policy, val_maps[: config.validation_maps])

    out = Path(config.out)
    rows: dict[str, dict] = {}
    if resume and out.is_file():
        rows = json.loads(out.read_text()).get("rows", {})
    for t1, t2, w3 in tqdm(grid, desc="sweep", unit="setting", disable=not config.progress):
        key = f"theta1={t1:g},theta2={t2:g},omega3={w3:g}"
        if key in rows:
            continue
        params = AttackParams(theta1=t1, theta2=t2, omega3=w3)
        rates, cost_rates = {}, {}
        for n in config.n_values:
            rng = np.random.default_rng([config.seed, n])
            cells = choose_all(val, "paper", n, rng, params)
            outcome = rollout_outcomes(policy, val, cells)
            rates[str(n)] = float(outcome["success_steps"].mean())
            cost_rates[str(n)] = float(outcome["success_cost"].mean())
        rows[key] = {"theta1": t1, "theta2": t2, "omega3": w3, "success": rates, "success_cost": cost_rates,
                     "mean_success": float(np.mean(list(rates.values()))),
                     "mean_success_cost": float(np.mean(list(cost_rates.values())))}
        write_json_atomic(out, {"validation_maps": config.validation_maps, "rows": rows})
    best_key = max(rows, key=lambda k: (rows[k]["mean_success"], rows[k]["mean_success_cost"], k))
    result = {"validation_maps": config.validation_maps, "rows": rows, "best": rows[best_key]}
    write_json_atomic(out, result)
    log(format_sweep(result))
    return result


def format_sweep(result: dict, top: int = 12) -> str:
    rows = sorted(result["rows"].values(), key=lambda r: (-r["mean_success"], -r["mean_success_cost"]))
    ns = sorted(rows[0]["success"], key=int)
    head = ("| theta1 | theta2 | omega3 | " + " | ".join(f"steps n={n}" for n in ns)
            + " | mean (steps) | mean (cost) |")
    lines = [head, "|" + " --- |" * (5 + len(ns))]
    for r in rows[:top]:
        lines.append(f"| {r['theta1']:g} | {r['theta2']:g} | {r['omega3']:g} | "
                     + " | ".join(f"{100 * r['success'][n]:.2f}%" for n in ns)
                     + f" | {100 * r['mean_success']:.2f}% | {100 * r['mean_success_cost']:.2f}% |")
    return "\n".join(lines)
