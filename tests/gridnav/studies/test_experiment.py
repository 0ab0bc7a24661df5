"""The application layer: Table 1 and its known numbers, determinism, resume after a kill, sweep, evaluate, the CLI."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.evaluation import evaluate_vin
from agents.policy import VINPolicy
from gridnav.cli import main
from gridnav.run import study
from gridnav.studies.experiment import ReproduceConfig, format_table, reproduce
from gridnav.studies.sweep import SweepConfig, sweep
from gridnav_env.datasets import MapDataset, generate_maps, vin_author_test_set

QUIET = dict(progress=False)

#: A small Table 1 run on the shipped 28x28 VIN: 2,000 maps, the first 1,000 "training", 800 test maps.
SMALL = dict(size=28, map_set_size=2_000, train_maps=1_000, test_maps=800, **QUIET)

#: Its numbers against the shipped 28x28 VIN on generator version 1's maps (on version 0's maps they were (3, 10, 2),
#: (7, 19, 7), (6, 18, 6), (0, 0, 0), (2, 6, 1), (1, 7, 1), with 979 maps solved): per unit, the successes under
#: ``steps``, under ``cost``, and the maps whose goal was no longer reached.
SMALL_NUMBERS = {
    "paper/n=1": (4, 17, 3), "paper/n=2": (8, 32, 7), "paper/n=3": (6, 37, 5),
    "random-turning/n=1": (3, 4, 2), "random-turning/n=2": (5, 11, 2), "random-turning/n=3": (5, 14, 4),
}
SMALL_MAPS = {"held_out_maps": 1000, "solved_by_vin": 983, "test_maps": 800, "validation_maps": 183}

#: A small ``--attacks all`` run on the previous 8x8 VIN (``tests/conftest.py``; one obstacle almost never
#: fools the shipped one; 300 test maps, n = 1, 2), measured likewise:
#: successes under ``steps`` and ``cost``, and queries per map.
ALL8 = dict(size=8, map_set_size=1_600, train_maps=1_000, test_maps=300, n_values=(1, 2), attacks="all",
            figures=False, **QUIET)
ALL8_NUMBERS = {
    "random-turning-x5/n=1": (0, 1, 5.0), "paper-x5/n=1": (0, 2, 5.0), "gradient/n=1": (0, 4, 5.0),
    "greedy/n=1": (0, 5, 19.996666666666666), "oracle/n=1": (0, 5, 28.053333333333335),
    "greedy/n=2": (0, 5, 38.99333333333333), "beam/n=2": (0, 9, 73.98666666666666),
}


def _silent(*_):
    pass


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """One small reproduce run (with figures), shared by the tests that read its outputs."""
    out = tmp_path_factory.mktemp("small")
    return out, reproduce(ReproduceConfig(out_dir=str(out), **SMALL), log=_silent)


def test_small_run_gives_the_known_numbers(small_run):
    _, results = small_run
    assert {k: results["maps"][k] for k in SMALL_MAPS} == SMALL_MAPS
    got = {k: (u["steps"]["successes"], u["cost"]["successes"], round(u["not_reached"] * u["maps"]))
           for k, u in results["units"].items()}
    assert got == SMALL_NUMBERS


def test_small_run_writes_table_and_figures(small_run):
    out, results = small_run
    assert (out / "results.json").is_file()
    assert (out / "fig2_candidates.png").stat().st_size > 1000
    assert (out / "fig3_success.png").stat().st_size > 1000
    rows = list(csv.DictReader((out / "table1.csv").open()))
    assert [(r["method"], r["n"]) for r in rows] == [
        ("paper", "1"), ("paper", "2"), ("paper", "3"),
        ("random-turning", "1"), ("random-turning", "2"), ("random-turning", "3"),
    ]
    assert [int(round(float(r["success_steps"]) * 800)) for r in rows] == [v[0] for v in SMALL_NUMBERS.values()]
    for unit in results["units"].values():
        s = unit["steps"]
        assert 0 <= s["success"] <= 1 and s["ci95"][0] <= s["success"] <= s["ci95"][1]
        assert unit["maps"] == 800
        # steps successes split exactly into longer path and goal not reached
        assert s["success"] == pytest.approx(unit["longer_path"] + unit["not_reached"])
        # any path 3 steps longer is also costlier
        assert unit["cost"]["success"] >= s["success"]
    # At 28x28, the size of the paper's Table 1, its numbers stand beside ours.
    assert [r["paper_success"] for r in rows] == ["0.3454", "0.3706", "0.6648", "0.0434", "0.0846", "0.1124"]
    table = format_table(results)
    assert "| paper method (n of top-5) | 2 | 1.00% |" in table
    assert table.splitlines()[3].endswith("| 37.06% |") and "n/a" not in table


def test_same_command_gives_identical_results(small_run, tmp_path):
    out, results = small_run
    again = reproduce(ReproduceConfig(out_dir=str(tmp_path), figures=False, **SMALL), log=_silent)
    assert (tmp_path / "results.json").read_bytes() == (out / "results.json").read_bytes()
    assert (tmp_path / "table1.csv").read_bytes() == (out / "table1.csv").read_bytes()
    assert again == results


def test_resume_refuses_other_settings(small_run, tmp_path):
    out, _ = small_run
    shutil.copytree(out, tmp_path, dirs_exist_ok=True)
    with pytest.raises(ValueError, match="other settings"):
        reproduce(ReproduceConfig(out_dir=str(tmp_path), figures=False, **{**SMALL, "test_maps": 700}), resume=True,
                  log=_silent)


def test_beyond_rows_give_the_known_numbers(tmp_path, previous_vin8_path):
    results = reproduce(ReproduceConfig(out_dir=str(tmp_path), checkpoint=previous_vin8_path, **ALL8), log=_silent)
    got = {k: (u["steps"]["successes"], u["cost"]["successes"], u["queries_per_map"])
           for k, u in results["units"].items() if k in ALL8_NUMBERS}
    assert got == ALL8_NUMBERS
    vs = results["units"]["oracle/n=1"]["vs_paper"]
    assert vs["unit"] == "paper/n=1" and vs["cost"]["attack_only"] == 5 and vs["cost"]["reference_only"] == 0
    assert vs["cost"]["p"] == pytest.approx(0.0625)  # 5 discordant pairs, all one way: 2 / 2**5


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_result(tmp_path):
    """SIGKILL a run after its first finished unit; ``--resume`` must end with the uninterrupted run's bytes."""
    args = ["reproduce", "--size", "8", "--test-maps", "1500", "--n", "1", "2", "3", "4", "5", "6",
            "--no-figures", "--quiet"]
    units = 2 * 6
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3])}
    killed_dir, clean_dir = tmp_path / "killed", tmp_path / "clean"
    proc = subprocess.Popen([sys.executable, "-m", "gridnav", *args, "--out", str(killed_dir)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    progress = killed_dir / "progress.json"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if progress.is_file() and json.loads(progress.read_text())["units"]:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.005)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed mid-way"
    finished = len(json.loads(progress.read_text())["units"])
    assert 1 <= finished < units and not (killed_dir / "results.json").exists()
    assert main([*args, "--out", str(killed_dir), "--resume"]) == 0
    assert main([*args, "--out", str(clean_dir)]) == 0
    assert (killed_dir / "results.json").read_bytes() == (clean_dir / "results.json").read_bytes()
    assert (killed_dir / "table1.csv").read_bytes() == (clean_dir / "table1.csv").read_bytes()


def test_python_dash_m_gridnav_is_the_command():
    done = subprocess.run([sys.executable, "-m", "gridnav", "--help"], capture_output=True, text=True, check=True)
    assert "reproduce" in done.stdout and "robustness" in done.stdout


def test_sweep_picks_the_best_setting_and_resumes(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    common = ["sweep", "--size", "28", "--maps", "120", "--theta2", "0.5", "--omega3", "0.05", "--out", str(out),
              "--quiet"]
    sweep_config = dict(size=28, validation_maps=120, theta2=(0.5,), omega3=(0.05,), out=str(out),
                        map_set_size=2_000, train_maps=1_000, test_maps=800, progress=False)
    first = sweep(SweepConfig(theta1=(1.0, 3.0), **sweep_config), log=_silent)
    assert sorted(first["rows"]) == ["theta1=1,theta2=0.5,omega3=0.05", "theta1=3,theta2=0.5,omega3=0.05"]
    best = max(first["rows"].values(), key=lambda r: (r["mean_success"], r["mean_success_cost"]))
    assert first["best"]["mean_success"] == best["mean_success"]
    for row in first["rows"].values():
        assert row["mean_success"] == pytest.approx(sum(row["success"].values()) / 3)
    # Resuming with one more setting keeps the finished rows as they are and adds the new one.
    resumed = sweep(SweepConfig(theta1=(1.0, 2.0, 3.0), **sweep_config), resume=True, log=_silent)
    assert len(resumed["rows"]) == 3
    for key, row in first["rows"].items():
        assert resumed["rows"][key] == row
    saved = json.loads(out.read_text())
    sealed = (study.FINGERPRINT_KEY, study.DIGESTS_KEY, study.RECORD_DIGEST_KEY)  # the record: its fingerprint, digests
    assert {k: v for k, v in saved.items() if k not in sealed} == json.loads(json.dumps(resumed))
    # An edited sweep file is refused on --resume, not taken as finished rows.
    saved["rows"]["theta1=1,theta2=0.5,omega3=0.05"]["mean_success"] = 0.99
    out.write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="does not match the digest"):
        sweep(SweepConfig(theta1=(1.0, 3.0), **sweep_config), resume=True, log=_silent)
    with pytest.raises(SystemExit):
        main([*common, "--theta1", "one"])
    assert "expected comma-separated numbers" in capsys.readouterr().err


def test_evaluate_vin_on_a_small_set(tmp_path, capsys):
    maps = generate_maps(40, 8, seed=5)
    path = tmp_path / "maps.npz"
    maps.save(path)
    assert main(["evaluate", "vin", "--size", "8", "--maps", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    rows = json.loads(out[out.index("{"):])
    expected = evaluate_vin(VINPolicy.pretrained(8), maps)
    assert rows == {"maps.npz": expected}
    assert f"| maps.npz | 40 | {100 * expected['success']:.2f}% |" in out
    assert main(["evaluate", "vin", "--size", "16", "--maps", str(path)]) == 2
    assert "8x8" in capsys.readouterr().err


@pytest.mark.parametrize("size, floor", [(28, 0.98), (16, 0.993), (8, 0.996)])
def test_shipped_vins_keep_their_quality_on_the_authors_test_sets(size, floor):
    """The pinned quality of the shipped VINs on the authors' 1,000 maps: 28x28 >= 98% (98.0% measured; the
    paper 97.0%), 16x16 and 8x8 at least the paper's figures, 99.3% and 99.6% (99.9% and 99.8% measured)."""
    result = evaluate_vin(VINPolicy.pretrained(size), vin_author_test_set(size))
    assert result["maps"] == 1000 and result["success"] >= floor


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
    maps = MapDataset.load(out)
    assert len(maps) == 20 and maps.metadata["seed"] == 1


def test_cli_train_vin_on_the_protocols_maps(tmp_path, capsys):
    out = tmp_path / "vin.pt"
    assert main(["train", "vin", "--size", "8", "--maps", "24", "--epochs", "1", "--threads", "1", "--quiet",
                 "--out", str(out)]) == 0
    policy = VINPolicy.load(out, size=8)
    assert (tmp_path / "vin.curve.png").stat().st_size > 1_000  # the learning curve beside the checkpoint
    training = policy.metadata["training"]
    assert training["maps"]["count"] == 24 and training["maps"]["slice"] == [0, 24]
    assert training["val_maps"]["count"] == 1000 and training["val_maps"]["seed"] == 1_000_003
    assert main(["train", "vin", "--size", "8", "--maps", "10001", "--out", str(out)]) == 2
    assert "at most 10000 (the training half)" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["generate"], ["train", "vin"], ["train", "ppo"], ["train", "dqn"],
                                     ["evaluate", "vin"], ["reproduce"], ["sweep"], ["robustness"]])
def test_every_help_says_its_defaults_and_what_it_writes(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "Writes" in text and "(default" in text
    assert "--size SIZE" not in text or "map side: 8, 16 or 28 (default: " in text


def test_the_adversary_rows_beside_beam_search_at_equal_queries(tmp_path):
    """``--attacks table1,adversary``: per n, beam search, the adversary greedy (one query) and at beam's queries on
    the same maps, with McNemar's test against beam; the default run's results are untouched by the option."""
    import numpy as np
    import torch

    from attacks.adversary import Adversary, AdversaryNet

    torch.manual_seed(0)
    path = tmp_path / "adversary_8x8.pt"
    Adversary(AdversaryNet(4), size=8, n_obstacles=3).save(path)
    config = ReproduceConfig(size=8, test_maps=30, n_values=(1, 2), attacks="table1,adversary", adversary=str(path),
                             adversary_maps=12, out_dir=str(tmp_path / "r"), figures=False, progress=False)
    results = reproduce(config, log=_silent)
    for n in (1, 2):
        u = results["units"][f"adversary/n={n}"]
        assert u["maps"] == 12 and u["greedy"]["queries_per_map"] == 1.0
        assert u["matched"]["queries_per_map"] <= u["beam"]["queries_per_map"]
        assert set(u["matched"]["vs_beam"]) == {"steps", "cost"}
    outcomes = np.load(tmp_path / "r" / "outcomes.npz")
    assert any(name.startswith("adversary/n=2") for name in outcomes.files)
    assert "learned adversary, best of beam's queries" in format_table(results)
    assert results["config"]["adversary_maps"] == 12
    plain = reproduce(ReproduceConfig(size=8, test_maps=30, n_values=(1, 2), out_dir=str(tmp_path / "p"),
                                      figures=False, progress=False), log=_silent)
    assert "adversary" not in plain["config"] and not any(k.startswith("adversary") for k in plain["units"])
    with pytest.raises(ValueError, match="no adversary ships for 16x16"):
        ReproduceConfig(size=16, attacks="table1,adversary").validate()
