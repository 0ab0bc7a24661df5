"""Choose the scorer's theta1, theta2 and omega3, which the paper does not give.

Every combination of the grid attacks the same validation maps (held-out maps
the VIN solves that are not among the experiment's test maps) with the
paper's method for n = 1, 2, 3 and the same random draws; the combination with
the highest mean success (``steps`` criterion) wins. Each combination is
saved as it finishes, so ``--resume`` continues an interrupted sweep.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from agents.models import load_model
from attacks.evaluation import choose_all, clean_runs, rollout_outcomes
from attacks.strategies import AttackParams
from gridnav_env.checks import check_int, is_int

from ..cli.settings import SweepSettings
from ..run.study import Study, StudyRun
from .experiment import ReproduceConfig, model_ref, split_maps

#: The study for the run skeleton (:mod:`gridnav.run.study`): one output file, the rows and the best of them.
STUDY = Study("sweep", is_dir=False, sealed=True, record=None)


@dataclass
class SweepConfig(SweepSettings):
    """Settings of ``gridnav sweep``: the grid of scorer settings, the validation maps, the output file."""

    def validate(self) -> None:
        """Check every value; ``ValueError`` names the field, the value and what is allowed."""
        for name in ("validation_maps", "map_set_size", "train_maps", "test_maps"):
            value = getattr(self, name)
            check_int(name, value, minimum=1, numpy=False)
        check_int("seed", self.seed, minimum=0, numpy=False)
        for name in ("theta1", "theta2", "omega3"):
            if not getattr(self, name):
                raise ValueError(f"{name} must hold at least one value, got {getattr(self, name)!r}")
        if not self.n_values or any(not is_int(n, numpy=False) or n < 1 for n in self.n_values):
            raise ValueError(f"n_values must be positive ints, got {self.n_values!r}")
        for t1, t2, w3 in itertools.product(self.theta1, self.theta2, self.omega3):
            AttackParams(theta1=t1, theta2=t2, omega3=w3)
        held_out = self.map_set_size - self.train_maps
        if held_out < 1 or self.test_maps + self.validation_maps > held_out:
            raise ValueError(
                f"test_maps + validation_maps must be at most {max(held_out, 0)} (the held-out maps), "
                f"got {self.test_maps} + {self.validation_maps}"
            )

    def base(self) -> ReproduceConfig:
        """The experiment's settings of the sweep's maps and VIN."""
        return ReproduceConfig(size=self.size, map_set_size=self.map_set_size, train_maps=self.train_maps,
                               test_maps=self.test_maps, checkpoint=self.checkpoint, progress=self.progress)


def sweep(config: SweepConfig, resume: bool = False, log: Callable[[str], None] = print) -> dict:
    """Run the sweep; writes ``config.out`` after every setting and returns the rows and the best one.

    Settings and ``config.out`` are checked first, and ``config.out`` is locked
    for the run. ``resume=True`` keeps the finished rows of the current grid
    only if the file was written with the same settings (:meth:`SweepConfig.identity`) and
    VIN file, and names what differs otherwise; without it the file is rewritten.
    """
    base = config.base()
    with STUDY.start(config, models=lambda: {"checkpoint": model_ref(base, "vin")}, resume=resume) as run:
        return _sweep(config, base, run, log)


def _sweep(config: SweepConfig, base: ReproduceConfig, run: StudyRun, log: Callable[[str], None]) -> dict:
    grid = list(itertools.product(config.theta1, config.theta2, config.omega3))
    keys = [f"theta1={t1:g},theta2={t2:g},omega3={w3:g}" for t1, t2, w3 in grid]
    out, identity = run.out, run.identity
    rows: dict[str, dict] = {}
    if run.resume:
        saved_rows = run.saved.get("rows")
        if not isinstance(saved_rows, dict):
            raise ValueError(f"--resume: sweep file {str(out)!r} is damaged (no rows); remove it or drop --resume")
        rows = {k: saved_rows[k] for k in keys if k in saved_rows}  # the file describes this grid only
    policy = load_model(model_ref(base, "vin"), identity["checkpoint_sha256"])
    _, val_maps, _ = split_maps(policy, base)
    if len(val_maps) < config.validation_maps:
        raise ValueError(f"validation_maps={config.validation_maps} but only {len(val_maps)} are available")
    val = clean_runs(policy, val_maps[: config.validation_maps])

    record = {"config": config.identity(), "checkpoint_sha256": identity["checkpoint_sha256"],
              "validation_maps": config.validation_maps}
    for (t1, t2, w3), key in tqdm(list(zip(grid, keys)), desc="sweep", unit="setting", disable=not config.progress):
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
        run.write_record({**record, "rows": rows})  # with its own digest: an edited file is refused on --resume
    best_key = max(rows, key=lambda k: (rows[k]["mean_success"], rows[k]["mean_success_cost"], k))
    result = {**record, "rows": rows, "best": rows[best_key]}
    run.write_record(result)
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
