"""The Table 1 experiment: outputs, determinism, resume after a kill, and the CLI's errors."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gridnav.cli import main
from gridnav.experiment import ReproduceConfig, reproduce

SMALL = dict(size=8, map_set_size=1_600, train_maps=1_000, test_maps=300, progress=False)


def _strip_volatile(results: dict) -> dict:
    return {k: v for k, v in results.items() if k not in ("elapsed_s",)}


def test_reproduce_small_writes_table_and_figures(tmp_path):
    results = reproduce(ReproduceConfig(out_dir=str(tmp_path), **SMALL), log=lambda *_: None)
    assert (tmp_path / "results.json").is_file()
    assert (tmp_path / "fig2_candidates.png").stat().st_size > 1000
    assert (tmp_path / "fig3_success.png").stat().st_size > 1000
    rows = list(csv.DictReader((tmp_path / "table1.csv").open()))
    assert [(r["method"], r["n"]) for r in rows] == [
        ("paper", "1"), ("paper", "2"), ("paper", "3"),
        ("random-turning", "1"), ("random-turning", "2"), ("random-turning", "3"),
    ]
    for unit in results["units"].values():
        s = unit["steps"]
        assert 0 <= s["success"] <= 1 and s["ci95"][0] <= s["success"] <= s["ci95"][1]
        assert unit["maps"] == 300
        # steps successes split exactly into longer path and goal not reached
        assert s["success"] == pytest.approx(unit["longer_path"] + unit["not_reached"])
        # any path 3 steps longer is also costlier
        assert unit["cost"]["success"] >= s["success"] - 1e-12
    assert results["maps"]["test_maps"] == 300


def test_same_command_gives_identical_results(tmp_path):
    a = reproduce(ReproduceConfig(out_dir=str(tmp_path / "a"), figures=False, **SMALL), log=lambda *_: None)
    b = reproduce(ReproduceConfig(out_dir=str(tmp_path / "b"), figures=False, **SMALL), log=lambda *_: None)
    assert (tmp_path / "a" / "results.json").read_bytes() == (tmp_path / "b" / "results.json").read_bytes()
    assert a == b


def test_resume_refuses_other_settings(tmp_path):
    reproduce(ReproduceConfig(out_dir=str(tmp_path), figures=False, **SMALL), log=lambda *_: None)
    with pytest.raises(ValueError, match="other settings"):
        reproduce(ReproduceConfig(out_dir=str(tmp_path), figures=False, seed=1, **SMALL), resume=True,
                  log=lambda *_: None)


def test_killed_run_resumes_to_the_same_result(tmp_path):
    args = ["reproduce", "--size", "8", "--test-maps", "1500", "--n", "1", "2", "3", "4", "5", "6",
            "--no-figures", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    killed_dir, clean_dir = tmp_path / "killed", tmp_path / "clean"
    proc = subprocess.Popen([sys.executable, "-m", "gridnav", *args, "--out", str(killed_dir)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    progress = killed_dir / "progress.json"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if progress.is_file() and json.loads(progress.read_text())["units"]:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.02)
    proc.wait()
    was_killed = proc.returncode == -signal.SIGKILL
    if was_killed:
        assert not (killed_dir / "results.json").exists()
    assert main([*args, "--out", str(killed_dir), "--resume"]) == 0
    assert main([*args, "--out", str(clean_dir)]) == 0
    assert (killed_dir / "results.json").read_bytes() == (clean_dir / "results.json").read_bytes()
    assert (killed_dir / "table1.csv").read_bytes() == (clean_dir / "table1.csv").read_bytes()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["reproduce", "--size", "10"], "size must be one of 8, 16, 28"),
        (["reproduce", "--methods", "paper,best"], "methods must be among"),
        (["reproduce", "--size", "8", "--theta1", "-1", "--no-figures"], "theta1 must be a finite number > 0"),
        (["evaluate", "vin", "--checkpoint", "/nonexistent/vin.pt"], "does not exist"),
        (["generate", "--n", "0", "--out", "x.npz"], "expected a positive integer"),
    ],
)
def test_cli_errors_are_one_line_and_nonzero(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err


def test_cli_generate(tmp_path, capsys):
    out = tmp_path / "maps.npz"
    assert main(["generate", "--size", "8", "--n", "20", "--seed", "1", "--out", str(out), "--quiet"]) == 0
    from gridnav_env.datasets import MapDataset

    maps = MapDataset.load(out)
    assert len(maps) == 20 and maps.metadata["seed"] == 1
