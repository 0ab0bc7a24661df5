"""gridnav controls: matching each victim to the VIN of closest clean success, and the paired comparisons."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gridnav.cli import main
from gridnav.studies.controls import ControlsConfig, matched_controls, paired_difference, run_controls
from gridnav.studies.leaderboard import CRITERIA, UNITS


def _victim(kind: str, clean: float, fooled: list[int]) -> dict:
    units = {u: {c: {"per_map": list(fooled), "success": float(np.mean(fooled)), "ci95": [0.0, 1.0]}
                 for c in CRITERIA} for u in UNITS}
    return {"kind": kind, "held_out_success": {"success": clean}, "units": units}


def _results() -> dict:
    n = 40
    base = [0] * n
    weak = [1] * 12 + [0] * (n - 12)
    return {"common_maps": list(range(n)), "victims": {
        "vin": _victim("vin", 0.98, base),
        "vin_k20": _victim("vin", 0.78, [1] * 4 + [0] * (n - 4)),
        "gppn": _victim("gppn", 0.79, weak),       # matched to vin_k20 (1 point apart), fooled far more often
        "fcn": _victim("fcn", 0.90, base),         # 8 points from both: reported, not matched
    }}


def test_each_victim_gets_the_vin_of_closest_competence_and_its_paired_tests():
    out = matched_controls(_results(), ControlsConfig(leaderboard="-", candidates=("vin", "vin_k20")))
    gppn, fcn = out["pairs"]["gppn"], out["pairs"]["fcn"]
    assert gppn["matched_vin"] == "vin_k20" and gppn["matched"] and gppn["clean_gap_points"] == pytest.approx(1.0)
    t = gppn["tests"]["oracle/steps"]
    assert (t["reference_only"], t["attack_only"]) == (0, 8)
    assert t["p"] == pytest.approx(2 / 2 ** 8)            # eight discordant maps, all one way
    assert t["difference"] == pytest.approx(8 / 40) and t["ci95"][0] > 0
    assert not fcn["matched"] and set(out["pairs"]) == {"gppn", "fcn"}


def test_paired_difference_has_a_width_when_nothing_is_discordant():
    none = np.zeros(100, dtype=bool)
    d = paired_difference(none, none)
    assert d["difference"] == 0 and d["ci95"][0] < 0 < d["ci95"][1]
    assert d["ci95"][1] - d["ci95"][0] < 0.05              # 100 concordant maps bound it to a few points


def test_bad_candidates_are_refused():
    for candidates, match in ((("nope",), "not a victim"), (("gppn",), "not a VIN"), ((), "at least one")):
        with pytest.raises(ValueError, match=match):
            matched_controls(_results(), ControlsConfig(leaderboard="-", candidates=candidates))


def test_the_command_writes_its_outputs(tmp_path, capsys):
    path = tmp_path / "leaderboard.json"
    path.write_text(json.dumps(_results()))
    assert main(["controls", str(path), "--candidates", "vin,vin_k20", "--out", str(tmp_path / "c")]) == 0
    assert "| gppn | 79.0% | vin_k20 | 78.0% | yes |" in capsys.readouterr().out
    assert {p.name for p in (tmp_path / "c").iterdir()} >= {"controls.json", "controls.md", "controls.png"}
    (tmp_path / "bad.json").write_text("[1]")
    with pytest.raises(ValueError, match="not a leaderboard.json"):
        run_controls(ControlsConfig(leaderboard=str(tmp_path / "bad.json"), candidates=("vin",),
                                    out_dir=str(tmp_path / "d")))


def test_truncated_vins_example_writes_vins_that_plan_with_fewer_iterations(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from agents.policy import VINPolicy

    root = Path(__file__).resolve().parents[3]
    run = subprocess.run([sys.executable, str(root / "examples" / "truncated_vins.py"), "--size", "8", "--k", "3,5",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert [VINPolicy.load(tmp_path / f"vin_k{k}.pt").vin.k for k in (3, 5)] == [3, 5]
    bad = subprocess.run([sys.executable, str(root / "examples" / "truncated_vins.py"), "--k", "0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--k must name iteration counts" in bad.stderr
