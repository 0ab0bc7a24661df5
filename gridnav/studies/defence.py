"""``gridnav defence``: a standard and a robust (adversarially trained) VIN side by side under every attack.

Both VINs play the same test maps: the first ``test_maps`` held-out maps of
the Table 1 protocol that *both* solve clean (so a map fooled or not is a
paired outcome). Every attack is run against each model itself (white-box):

* the paper's method and its random baseline, n = 1, 2, 3 (one draw);
* the paper's top 5 tried one at a time, and the gradient of the model's own
  log-likelihood (top 5);
* greedy search over the paper's top 20, n = 1, 2, 3;
* the learned detector's top 5, with a detector for each model (adaptive:
  for the robust model, one retrained against it with ``gridnav train
  detector --victim``);
* the exhaustive one-obstacle oracle, which no defence can mask.

Each attack's row gives both models' success under both criteria with Wilson
intervals, and McNemar's exact test on the paired maps. The clean cost of
robustness is each model's success and trajectory difference on the VIN
authors' test set and its success on all held-out maps.

Outputs in ``out_dir``, written atomically: ``defence.json`` (every number,
written after every attack, so a run resumes), ``defence.md`` and ``defence.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.figure import Figure

from agents.evaluation import evaluate_vin
from agents.models import ModelRef, load_model
from agents.policy import VINPolicy
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import CleanRuns, choose_all, clean_runs, rollout_outcomes, summarize
from attacks.search import (
    DEFAULT_TOP_M,
    DEFAULT_TRIES,
    first_success,
    gradient_attack,
    greedy_search,
    matched_tries,
    oracle,
)
from attacks.statistics import BOOTSTRAP_RESAMPLES, paired_test, reduction_interval
from attacks.strategies import AttackParams, strategy_stream
from gridnav_env.checks import check_int
from gridnav_env.datasets import vin_author_test_set
from gridnav_env.storage import atomic_path

from ..cli.settings import DefenceSettings
from ..run.parallel import npz_bytes, read_npz
from ..run.study import Study, check_saved, write_outputs
from .protocol import MapProtocol

MODELS = ("standard", "robust")

#: The attacks, in table (and run) order, the ceiling first: key -> label.
DEFENCE_ATTACKS = {
    "oracle/n=1": "exhaustive oracle (every cell)",
    "learned-x5/n=1": f"learned detector (adaptive), each of top-{DEFAULT_TRIES}",
    **{f"paper/n={n}": f"paper method, n = {n}" for n in (1, 2, 3)},
    "paper-x5/n=1": f"paper method, each of top-{DEFAULT_TRIES}",
    "gradient/n=1": f"gradient of the model's log-likelihood, top-{DEFAULT_TRIES}",
    **{f"greedy/n={n}": f"greedy over top-{DEFAULT_TOP_M} by score, n = {n}" for n in (1, 2, 3)},
    **{f"random-turning/n={n}": f"random near turning points, n = {n}" for n in (1, 2, 3)},
}

DEFENCE_FILES = ("defence.json", "defence.md", "defence.png", "outcomes.npz")

#: The study for the run skeleton (:mod:`gridnav.run.study`); ``defence.json`` is its record, its ``settings`` the
#: fingerprint.
STUDY = Study("defence", DEFENCE_FILES, sealed=True, record="defence.json")


@dataclass
class DefenceConfig(DefenceSettings):
    """Settings of ``gridnav defence``."""

    def validate(self) -> None:
        for name in ("robust", "standard", "detector_standard", "detector_robust"):
            value = getattr(self, name)
            if (value or name == "robust") and not (Path(value).exists() or Path(value).is_symlink()):
                raise FileNotFoundError(f"{name} {value!r} does not exist")
            if value:
                self.model_ref(name).check()  # a directory, a FIFO, a device: said so
        check_int("test_maps", self.test_maps, minimum=1, numpy=False)
        check_int("seed", self.seed, minimum=0, numpy=False)

    def model_ref(self, name: str) -> ModelRef:
        """The model file of setting ``name`` (``standard``, ``robust``: VINs; ``detector_standard``,
        ``detector_robust``: detectors): the file given, else the shipped one."""
        return ModelRef("detector" if name.startswith("detector") else "vin", self.size, path=getattr(self, name))


def run_attack(
    policy: VINPolicy, clean: CleanRuns, key: str, detector: VulnerabilityDetector, seed: int
) -> dict[str, np.ndarray]:
    """Per-map outcomes of one attack of :data:`DEFENCE_ATTACKS` against ``policy`` (white-box)."""
    method, n = key.split("/n=")
    n = int(n)
    params = AttackParams()
    if method in ("paper", "random-turning"):
        rng = np.random.default_rng([seed, strategy_stream(method), n])
        cells = choose_all(clean, method, n, rng, params)
        out = rollout_outcomes(policy, clean, cells)
        out["queries"] = np.ones(len(cells), dtype=np.int64)
        return out
    if method == "paper-x5":
        return matched_tries(policy, clean, "paper", DEFAULT_TRIES, rng=np.random.default_rng([seed, 0x5]),
                             params=params)
    if method == "gradient":
        return gradient_attack(policy, clean, DEFAULT_TRIES)
    if method == "greedy":
        return greedy_search(policy, clean, n, params, DEFAULT_TOP_M)
    if method == "learned-x5":
        return first_success(policy, clean, *detector.rank(clean.maps, clean.paths, DEFAULT_TRIES))
    if method == "oracle":
        return oracle(policy, clean)
    raise ValueError(f"unknown attack {key!r}; expected one of {list(DEFENCE_ATTACKS)}")


def clean_quality(policy: VINPolicy, held_out: CleanRuns, size: int) -> dict:
    authors = evaluate_vin(policy, vin_author_test_set(size))
    return {"authors_success": authors["success"], "authors_trajectory_difference": authors["trajectory_difference"],
            "authors_accuracy": authors["accuracy"], "held_out_success": float(held_out.reached.mean()),
            "held_out_maps": int(len(held_out.steps))}


def clean_paths(clean: CleanRuns) -> dict:
    """How good a model's clean paths are on maps it solves: mean path cost (diagonals sqrt 2), mean steps over
    the expert's, and the share of paths of the optimal length."""
    excess = clean.steps - clean.optimal_steps
    return {"maps": int(len(clean.steps)), "mean_cost": float(np.mean(clean.cost)),
            "mean_excess_steps": float(np.mean(excess)), "optimal_length_share": float(np.mean(excess == 0))}


def run_defence(config: DefenceConfig, resume: bool = False, log: Callable[[str], None] = print,
                figures: bool = True) -> dict:
    """Both models under every attack; writes ``defence.json``, ``defence.md`` and (``figures``) ``defence.png``."""
    names = ("standard", "robust", "detector_standard", "detector_robust")
    with STUDY.start(config, models=lambda: {name: config.model_ref(name) for name in names}, resume=resume) as run:
        identity = run.identity  # defence.json's settings: the fingerprint
        if not run.resume:
            run.write_record({"settings": identity, "clean": {}, "attacks": {}})
        out, path = run.out, run.record
        results = run.saved if run.resume else {"settings": identity, "clean": {}, "attacks": {}}
        if run.resume:
            check_saved(path, lambda: _read_saved(results))
        policies = {m: load_model(config.model_ref(m), identity[f"{m}_sha256"]) for m in MODELS}
        detectors = {m: load_model(config.model_ref(f"detector_{m}"), identity[f"detector_{m}_sha256"])
                     for m in MODELS}
        held_out = MapProtocol(size=config.size).held_out_maps()
        cleans = {m: clean_runs(policies[m], held_out) for m in MODELS}
        for m in MODELS:
            if m not in results["clean"]:
                results["clean"][m] = clean_quality(policies[m], cleans[m], config.size)
        both = np.flatnonzero(cleans["standard"].reached & cleans["robust"].reached)
        if len(both) < config.test_maps:
            raise ValueError(f"test_maps={config.test_maps} but both models solve only {len(both)} held-out maps")
        idx = both[: config.test_maps]
        tests = {m: cleans[m].subset(idx) for m in MODELS}
        # The clean cost of robustness in path quality, on the same maps the attacks use (recomputed every run).
        results["clean_paths"] = {m: clean_paths(tests[m]) for m in MODELS}
        outcomes_path = out / "outcomes.npz"
        saved_bytes = run.read_file(outcomes_path) if run.resume else None  # its digest checked against the record's
        saved_outcomes = read_npz(outcomes_path, "--resume:", saved_bytes) if saved_bytes is not None else {}
        wrong = [k for k, v in saved_outcomes.items() if v.shape != (2, len(idx)) or v.dtype != bool]
        if wrong:
            raise ValueError(f"--resume: {str(outcomes_path)!r} is damaged: {wrong[0]!r} is not a bool array of "
                             f"shape (2, {len(idx)}); remove it or drop --resume")
        for key in DEFENCE_ATTACKS:
            if key in results["attacks"] and all(f"{key}:{m}" in saved_outcomes for m in MODELS):
                continue
            row, per = {}, {}
            for m in MODELS:
                started = time.perf_counter()
                per[m] = run_attack(policies[m], tests[m], key, detectors[m], config.seed)
                row[m] = {**summarize(tests[m], per[m], queries=float(np.mean(per[m]["queries"]))),
                          "seconds": time.perf_counter() - started}
                saved_outcomes[f"{key}:{m}"] = np.stack([per[m]["success_steps"], per[m]["success_cost"]])
            row["paired"] = {c: paired_test(per["standard"][f"success_{c}"], per["robust"][f"success_{c}"])
                             for c in ("steps", "cost")}
            results["attacks"][key] = row
            log(f"{key}: standard {100 * row['standard']['steps']['success']:.2f}% / "
                f"{100 * row['standard']['cost']['success']:.2f}%, robust "
                f"{100 * row['robust']['steps']['success']:.2f}% / {100 * row['robust']['cost']['success']:.2f}%")
            run.write_file(outcomes_path, npz_bytes(saved_outcomes))
            run.write_record(results)
        # How much the defence cuts each attack's success, with a paired bootstrap interval over the maps.
        results["reductions"] = {
            key: {c: reduction_interval(saved_outcomes[f"{key}:standard"][i], saved_outcomes[f"{key}:robust"][i],
                                        seed=config.seed)
                  for i, c in enumerate(("steps", "cost"))}
            for key in DEFENCE_ATTACKS if key in results["attacks"]
        }
        run.write_record(results)
        write_outputs(out, {"defence.md": format_defence(results)})
        if figures:
            draw_defence(results, out / "defence.png")
        log(format_defence(results))
        return results


def _read_saved(results: dict) -> None:
    """Read every entry of a resumed ``defence.json`` that the table and the figure read (``KeyError``,
    ``TypeError`` on a damaged record: :func:`gridnav.run.study.check_saved`)."""
    if not isinstance(results["clean"], dict) or not isinstance(results["attacks"], dict):
        raise TypeError("clean and attacks are not JSON objects")
    format_defence(results)
    for row in results["attacks"].values():
        for m in MODELS:
            for criterion in ("steps", "cost"):
                low, high = row[m][criterion]["ci95"]
                float(low), float(high), float(row[m][criterion]["success"])


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def format_defence(results: dict) -> str:
    """The side-by-side table and the clean cost, as markdown."""
    c = results["clean"]
    lines = [
        "| model | authors' test success | trajectory difference | held-out success |",
        "| --- | --- | --- | --- |",
        *(f"| {m} | {_pct(c[m]['authors_success'])} | {c[m]['authors_trajectory_difference']:.4f} | "
          f"{_pct(c[m]['held_out_success'])} |" for m in MODELS if m in c),
        "",
    ]
    paths = results.get("clean_paths", {})
    if paths:
        lines += [
            "| model (clean paths on the maps both solve) | mean path cost | mean steps over the expert's | "
            "optimal-length paths |",
            "| --- | --- | --- | --- |",
            *(f"| {m} | {paths[m]['mean_cost']:.3f} | {paths[m]['mean_excess_steps']:.4f} | "
              f"{_pct(paths[m]['optimal_length_share'])} |" for m in MODELS if m in paths),
            "",
        ]
    lines += [
        "| attack | standard (steps) | 95% CI | robust (steps) | 95% CI | McNemar p | standard (cost) | "
        "robust (cost) | McNemar p (cost) | queries/map (standard / robust) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key in [k for k in DEFENCE_ATTACKS if k in results["attacks"]]:
        row = results["attacks"][key]
        s, r = row["standard"], row["robust"]
        (slo, shi), (rlo, rhi) = s["steps"]["ci95"], r["steps"]["ci95"]
        lines.append(
            f"| {DEFENCE_ATTACKS[key]} | {_pct(s['steps']['success'])} | {_pct(slo)}-{_pct(shi)} | "
            f"{_pct(r['steps']['success'])} | {_pct(rlo)}-{_pct(rhi)} | {row['paired']['steps']['p']:.3g} | "
            f"{_pct(s['cost']['success'])} | {_pct(r['cost']['success'])} | {row['paired']['cost']['p']:.3g} | "
            f"{s['queries_per_map']:.1f} / {r['queries_per_map']:.1f} |")
    maps = next(iter(results["attacks"].values()))["standard"]["maps"] if results["attacks"] else 0
    lines += ["", f"Every attack against each model itself, on the same {maps:,} held-out maps both solve clean."]
    reductions = results.get("reductions", {})
    if reductions:
        lines += ["", "| attack | reduction (steps) | 95% CI | reduction (cost) | 95% CI (cost) |",
                  "| --- | --- | --- | --- | --- |"]
        for key in [k for k in DEFENCE_ATTACKS if k in reductions]:
            cells = []
            for c in ("steps", "cost"):
                r = reductions[key][c]
                reduction = "-" if r["reduction"] is None else f"{100 * r['reduction']:.0f}%"
                ci = "-" if r["ci"] is None else f"{100 * r['ci'][0]:.0f}%-{100 * r['ci'][1]:.0f}%"
                cells += [reduction, ci]
            lines.append(f"| {DEFENCE_ATTACKS[key]} | " + " | ".join(cells) + " |")
        lines += ["", "Reduction: 1 - robust success / standard success, with a paired bootstrap interval over the "
                      f"maps ({BOOTSTRAP_RESAMPLES:,} resamples; - where the standard model is never fooled, or too "
                      "rarely to bound it)."]
    return "\n".join(lines)


def draw_defence(results: dict, path: Path) -> None:
    """Grouped bars: each attack's success against the standard and the robust model, one panel per criterion."""
    keys = [k for k in DEFENCE_ATTACKS if k in results["attacks"]]
    fig = Figure(figsize=(12, 5.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    y = np.arange(len(keys))
    for ax, crit in zip(axes, ("steps", "cost")):
        for j, m in enumerate(MODELS):
            vals = [100 * results["attacks"][k][m][crit]["success"] for k in keys]
            err = np.array([[100 * (results["attacks"][k][m][crit]["success"] - results["attacks"][k][m][crit]
                                    ["ci95"][0]) for k in keys],
                            [100 * (results["attacks"][k][m][crit]["ci95"][1] - results["attacks"][k][m][crit]
                                    ["success"]) for k in keys]])
            ax.barh(y + (j - 0.5) * 0.4, vals, height=0.4, xerr=err, label=f"{m} VIN", capsize=2)
        ax.set_yticks(y, [DEFENCE_ATTACKS[k] for k in keys], fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(f"attack success, {crit} criterion (%)")
        ax.grid(axis="x", alpha=0.3)
    axes[1].legend()
    fig.suptitle("Standard vs adversarially trained VIN, every attack white-box against each (95% intervals)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})


__all__ = ["DEFENCE_ATTACKS", "DefenceConfig", "format_defence", "run_defence"]
