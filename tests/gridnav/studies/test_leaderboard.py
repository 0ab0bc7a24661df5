"""``gridnav leaderboard``: the same attacks on the same maps for every victim, paired tests, resume, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents import registry
from agents.victims import load_victim_file
from attacks.evaluation import clean_runs
from attacks.search import oracle
from gridnav.cli import main
from gridnav.run import study
from gridnav.studies import leaderboard
from gridnav.studies.leaderboard import LeaderboardConfig, parse_entry, run_leaderboard
from gridnav.studies.protocol import MapProtocol


@pytest.fixture(scope="module")
def gppn_file():
    """The shipped 8x8 GPPN, named as a user names a model file of theirs (NAME=KIND:PATH)."""
    return str(registry.model_path("gppn", 8))


def _tiny(tmp_path, gppn_file, **over) -> LeaderboardConfig:
    settings = dict(agents=("vin", "fcn", f"small=gppn:{gppn_file}"), size=8, maps=30, test_maps=8, shard_maps=4,
                    out_dir=str(tmp_path), figure=False)
    return LeaderboardConfig(**{**settings, **over})


def _numbers(results: dict) -> dict:
    """The results without the seconds, which are the only thing that may differ between runs."""
    out = json.loads(json.dumps(results))
    out.pop("seconds", None)
    for v in out["victims"].values():
        v.pop("seconds")
    return out


def test_every_victim_is_attacked_on_the_same_maps_and_tested_against_the_vin(tmp_path, gppn_file):
    results = run_leaderboard(_tiny(tmp_path, gppn_file, figure=True), log=None)
    common = np.array(results["common_maps"])
    assert len(common) == 8 and results["reference"] == "vin"
    maps = MapProtocol(size=8).held_out_maps(30)[common]
    for name, kind, path in (("vin", "vin", ""), ("small", "gppn", gppn_file)):
        policy = load_victim_file(kind, path, 8)
        clean = clean_runs(policy, maps)
        assert clean.reached.all()  # every common map is solved clean by every victim
        direct = oracle(policy, clean)
        for criterion in ("steps", "cost"):
            unit = results["victims"][name]["units"]["oracle"][criterion]
            assert unit["per_map"] == direct[f"success_{criterion}"].astype(int).tolist()
            assert unit["maps"] == 8 and unit["ci95"][0] <= unit["success"] <= unit["ci95"][1]
    assert "vs_reference" not in results["victims"]["vin"]["units"]["oracle"]["steps"]
    test = results["victims"]["small"]["units"]["oracle"]["cost"]["vs_reference"]
    assert 0.0 <= test["p"] <= 1.0
    table = (tmp_path / "leaderboard.md").read_text()
    assert "| small | gppn |" in table and "McNemar" in table
    assert (tmp_path / "leaderboard.png").stat().st_size > 5_000
    rows = (tmp_path / "leaderboard.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * len(leaderboard.UNITS) * 2
    assert not (tmp_path / study.SHARD_DIR).exists()


def test_an_interrupted_leaderboard_resumes_with_the_same_numbers(tmp_path, gppn_file, monkeypatch):
    whole = run_leaderboard(_tiny(tmp_path / "whole", gppn_file), log=None)
    calls = []
    task = leaderboard._task

    def stop_after_five(*args):
        if len(calls) == 5:
            raise KeyboardInterrupt
        calls.append(args)
        return task(*args)

    monkeypatch.setattr(leaderboard, "_task", stop_after_five)
    with pytest.raises(KeyboardInterrupt):
        run_leaderboard(_tiny(tmp_path / "resumed", gppn_file), log=None)
    assert len(list((tmp_path / "resumed" / study.SHARD_DIR).rglob("*.npz"))) == 5
    monkeypatch.undo()
    lines = []
    resumed = run_leaderboard(_tiny(tmp_path / "resumed", gppn_file), log=lines.append, resume=True)
    assert "--resume: 5 finished shards kept" in " ".join(lines)
    assert _numbers(resumed) == _numbers(whole)
    with pytest.raises(ValueError, match="test_maps"):
        run_leaderboard(_tiny(tmp_path / "resumed", gppn_file, test_maps=6), log=None, resume=True)


def test_shipped_names_and_files_parse():
    assert parse_entry("vin", 28).kind == "vin" and parse_entry("robust", 28).path.endswith("vin_28x28_robust.pt")
    with pytest.raises(ValueError, match="not shipped"):
        parse_entry("bogus", 28)
    with pytest.raises(ValueError, match="robust VIN|variant"):
        parse_entry("robust", 8)
    with pytest.raises(ValueError, match="NAME=KIND:PATH"):
        parse_entry("mine=tree:x.pt", 8)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        parse_entry("mine=gppn:/nonexistent/x.pt", 8)
    with pytest.raises(ValueError, match="agent name"):
        parse_entry("a/b=vin:x.pt", 8)


@pytest.mark.parametrize("argv, message", [
    (["--agents", "vin,vin"], "distinct names"),
    (["--agents", "vin,bogus"], "not shipped"),
    (["--test-maps", "50", "--maps", "40"], "test_maps"),
    (["--detectors", "ppo=x.pt"], "detectors must be NAME=PATH"),
])
def test_bad_leaderboard_options_are_one_line_errors(argv, message, tmp_path, capsys):
    code = main(["leaderboard", "--size", "8", "--agents", "vin,fcn", "--out", str(tmp_path / "out"), "--quiet",
                 *[a for a in argv]] if "--agents" not in argv else
                ["leaderboard", "--size", "8", "--out", str(tmp_path / "out"), "--quiet", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "Traceback" not in err and len(err.splitlines()) == 1
