"""``gridnav controls``: competence or architecture? Each victim against a VIN of matched clean success.

A leaderboard run (:mod:`gridnav.studies.leaderboard`) attacks every victim on the same common maps. Among its
victims, the *candidates* are VINs of several competence levels (the shipped VIN planning with fewer value
iterations, early checkpoints, ...). For every other victim this picks the candidate whose clean success on
the held-out maps is closest, calls the pair *matched* when the two are within ``tolerance`` (2 points by
default), and compares their attack outcomes on the common maps map by map: McNemar's exact test, and a 95%
interval for the paired difference of the fooled rates (:func:`paired_difference`), so a test that finds
nothing says how large a difference it could have missed.

Writes, in ``out_dir``: ``controls.json`` (every number), ``controls.md`` (the matched pairs and their tests)
and ``controls.png`` (the oracle's success against clean success, one line per architecture).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from attacks.statistics import paired_test
from gridnav_env.storage import atomic_path, check_output_dir, write_json_atomic, write_text_atomic

from .leaderboard import CRITERIA, UNITS

#: The most a matched pair's clean success may differ, in points, unless told otherwise.
DEFAULT_TOLERANCE = 2.0


@dataclass(frozen=True)
class ControlsConfig:
    """Settings of ``gridnav controls``.

    Attributes:
        leaderboard: a ``leaderboard.json`` written by ``gridnav leaderboard``.
        candidates: the names of its victims that can serve as the matched VIN (each of kind ``vin``).
        tolerance: the most a matched pair's held-out clean success may differ, in points.
        out_dir: where the outputs go.
    """

    leaderboard: str
    candidates: tuple[str, ...]
    tolerance: float = DEFAULT_TOLERANCE
    out_dir: str = "results/controls"

    def validate(self, results: dict) -> None:
        victims = results.get("victims", {})
        if isinstance(self.candidates, str) or not self.candidates:
            raise ValueError("candidates must name at least one VIN of the leaderboard")
        for name in self.candidates:
            if name not in victims:
                raise ValueError(f"candidates: {name!r} is not a victim of the leaderboard (it has {list(victims)})")
            if victims[name]["kind"] != "vin":
                raise ValueError(f"candidates: {name!r} is a {victims[name]['kind']}, not a VIN")
        if not (isinstance(self.tolerance, (int, float)) and math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"tolerance must be a positive number of points, got {self.tolerance!r}")


def paired_difference(reference: np.ndarray, other: np.ndarray) -> dict:
    """``other``'s rate minus ``reference``'s on the same maps, with a 95% interval.

    The interval is Wald's for paired proportions with a half added to each of the four cells of the 2 x 2 table
    (Agresti and Min, 2005), so that it has a width even where no map is discordant.
    """
    a, b = np.asarray(reference, dtype=bool), np.asarray(other, dtype=bool)
    n = len(a)
    only_a, only_b = int((a & ~b).sum()), int((b & ~a).sum())
    ca, cb, m = only_a + 0.5, only_b + 0.5, n + 2
    centre = (cb - ca) / m
    se = math.sqrt(max(ca + cb - (cb - ca) ** 2 / m, 0.0)) / m
    return {"difference": (only_b - only_a) / n, "ci95": [max(centre - 1.96 * se, -1.0), min(centre + 1.96 * se, 1.0)]}


def _clean(victim: dict) -> float:
    return 100 * victim["held_out_success"]["success"]


def matched_controls(results: dict, config: ControlsConfig) -> dict:
    """Every non-candidate victim's matched VIN and the paired comparisons (see the module docstring)."""
    config.validate(results)
    victims = results["victims"]
    pairs = {}
    for name, v in victims.items():
        if name in config.candidates:
            continue
        match = min(config.candidates, key=lambda c: (abs(_clean(victims[c]) - _clean(v)), c))
        gap = _clean(v) - _clean(victims[match])
        tests = {}
        for unit in UNITS:
            for criterion in CRITERIA:
                ref = np.array(victims[match]["units"][unit][criterion]["per_map"], dtype=bool)
                own = np.array(v["units"][unit][criterion]["per_map"], dtype=bool)
                tests[f"{unit}/{criterion}"] = {
                    "victim": float(own.mean()), "matched_vin": float(ref.mean()),
                    **paired_test(ref, own), **paired_difference(ref, own),
                }
        pairs[name] = {"kind": v["kind"], "matched_vin": match, "clean_victim": _clean(v),
                       "clean_matched_vin": _clean(victims[match]), "clean_gap_points": gap,
                       "matched": abs(gap) <= config.tolerance, "tests": tests}
    return {"settings": asdict(config), "maps": len(results["common_maps"]),
            "attack_maps": results.get("attack_maps", "held_out"), "pairs": pairs}


def format_controls(controls: dict) -> str:
    """The matched pairs as markdown: clean success, then the oracle's and the greedy pair's paired tests."""
    tol = controls["settings"]["tolerance"]
    lines = [f"Each victim against the VIN of closest clean success (held-out maps; matched when within {tol:g} "
             f"points), attacked on the same {controls['maps']} common maps. Per attack and criterion: the "
             "victim's and the matched VIN's fooled rates, the paired difference (victim minus VIN) with its 95% "
             "interval, McNemar's exact p and the discordant maps (VIN only : victim only).", "",
             "| victim | clean | matched VIN | clean | matched | " + " | ".join(
                 f"{UNITS[u]} ({c})" for u in ("oracle", "greedy-2") for c in CRITERIA) + " |",
             "| --- | ---: | --- | ---: | --- | " + " | ".join("---" for _ in range(2 * len(CRITERIA))) + " |"]
    for name, p in controls["pairs"].items():
        cells = []
        for unit in ("oracle", "greedy-2"):
            for criterion in CRITERIA:
                t = p["tests"][f"{unit}/{criterion}"]
                lo, hi = t["ci95"]
                cells.append(f"{100 * t['victim']:.1f}% vs {100 * t['matched_vin']:.1f}%: "
                             f"{100 * t['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}], "
                             f"p={t['p']:.2g} ({t['reference_only']}:{t['attack_only']})")
        lines.append(f"| {name} | {p['clean_victim']:.1f}% | {p['matched_vin']} | {p['clean_matched_vin']:.1f}% | "
                     f"{'yes' if p['matched'] else 'no (' + format(p['clean_gap_points'], '+.1f') + ' pt)'} | "
                     + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def draw_competence(results: dict, path: Path, families: dict[str, str] | None = None) -> None:
    """The oracle's success (steps and cost) against held-out clean success, one line per family of victims.

    ``families`` maps a victim to its line's label (default: its kind; the robust VIN apart).
    """
    victims = results["victims"]
    groups: dict[str, list[str]] = {}
    for name, v in victims.items():
        label = (families or {}).get(name) or ("robust VIN" if name == "robust" else v["kind"].upper())
        groups.setdefault(label, []).append(name)
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, len(CRITERIA))
    for ax, criterion in zip(axes, CRITERIA):
        for label, names in groups.items():
            names = sorted(names, key=lambda n: _clean(victims[n]))
            x = [_clean(victims[n]) for n in names]
            rates = [victims[n]["units"]["oracle"][criterion] for n in names]
            y = [100 * r["success"] for r in rates]
            err = [[100 * (r["success"] - r["ci95"][0]) for r in rates], [100 * (r["ci95"][1] - r["success"])
                                                                         for r in rates]]
            ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=label, lw=1.2)
        ax.set_xlabel("clean success on the held-out maps (%)")
        ax.set_ylabel(f"exhaustive oracle, n = 1, success ({criterion}, %)")
        ax.set_title(f"one obstacle, {criterion} criterion")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Competence or architecture? The oracle on the same {len(results['common_maps'])} common maps, "
                 "Wilson 95% intervals", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


def run_controls(config: ControlsConfig, families: dict[str, str] | None = None, figures: bool = True) -> dict:
    """Read the leaderboard, match, test, and write ``controls.{json,md,png}`` to ``config.out_dir`` (``figures``
    False: no ``controls.png``)."""
    try:
        results = json.loads(Path(config.leaderboard).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"leaderboard: {config.leaderboard!r} is not a readable leaderboard.json "
                         f"({type(exc).__name__})") from None
    if not isinstance(results, dict) or "victims" not in results or "common_maps" not in results:
        raise ValueError(f"leaderboard: {config.leaderboard!r} is not a leaderboard.json (no victims)")
    out = check_output_dir(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    controls = matched_controls(results, config)
    write_json_atomic(out / "controls.json", controls)
    write_text_atomic(out / "controls.md", format_controls(controls))
    if figures:
        draw_competence(results, out / "controls.png", families)
    return controls


__all__ = ["DEFAULT_TOLERANCE", "ControlsConfig", "draw_competence", "format_controls", "matched_controls",
           "paired_difference", "run_controls"]
