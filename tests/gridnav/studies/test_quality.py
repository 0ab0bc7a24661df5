"""``gridnav quality``: the attacks against VINs of several clean success levels."""

from __future__ import annotations

import json

import pytest
import torch
from matplotlib.axes import Axes

from agents.baselines import PPOConfig, build_model, make_training_env, save_model
from agents.policy import VINPolicy
from agents.threads import torch_threads
from gridnav.cli import main
from gridnav.studies.quality import (
    QUALITY_UNITS,
    QualityConfig,
    _run_and_epoch,
    _short_name,
    draw_tradeoff,
    parse_victim,
    run_quality,
)
from gridnav.studies.robustness import RobustnessConfig


@pytest.fixture(scope="module")
def weak8(tmp_path_factory):
    """A weaker 8x8 VIN: the shipped one with its reward weights damaged."""
    policy = VINPolicy.pretrained(8)
    with torch.no_grad():
        policy.vin.h.weight.mul_(0.3)
    path = tmp_path_factory.mktemp("weak") / "weak.pt"
    policy.save(path)
    return path


def test_quality_run_writes_every_victim_and_resumes(tmp_path, weak8):
    out = tmp_path / "q"
    config = QualityConfig(checkpoints=(str(weak8),), size=8, test_maps=40, out_dir=str(out), progress=False)
    results = run_quality(config, log=lambda *_: None)
    assert len(results["victims"]) == 2
    for victim in results["victims"].values():
        assert set(victim["units"]) == set(QUALITY_UNITS) and victim["test_maps"] == 40
        oracle = victim["units"]["oracle/n=1"]
        for key in ("paper/n=1", "random-turning/n=1", "learned-x5/n=1"):
            for crit in ("steps", "cost"):
                assert victim["units"][key][crit]["successes"] <= oracle[crit]["successes"]
    names = {v["name"] for v in results["victims"].values()}
    assert names == {"shipped", "weak.pt"}
    for name in ("quality.json", "quality.md", "quality.png"):
        assert (out / name).is_file()
    assert "| victim |" in (out / "quality.md").read_text()
    # --resume keeps what is done; other settings are refused.
    again = run_quality(config, resume=True, log=lambda *_: None)
    assert json.dumps(again["victims"], sort_keys=True) == json.dumps(results["victims"], sort_keys=True)
    with pytest.raises(ValueError, match="other settings"):
        run_quality(QualityConfig(checkpoints=(str(weak8),), size=8, test_maps=30, out_dir=str(out),
                                  progress=False), resume=True, log=lambda *_: None)


@pytest.fixture(scope="module")
def untrained_ppo8(tmp_path_factory):
    """An untrained 8x8 PPO saved as a checkpoint: a weak victim of another architecture."""
    config = PPOConfig(size=8, n_envs=1, n_steps=64, batch_size=64)
    with torch_threads(1):
        env = make_training_env(config)
        model = build_model(config, env)
        path = tmp_path_factory.mktemp("ppo") / "ppo_8x8_0_steps.zip"
        save_model(model, path)
        env.close()
    return path


def test_quality_attacks_sb3_checkpoints_beside_vins(tmp_path, weak8, untrained_ppo8):
    out = tmp_path / "c"
    config = QualityConfig(checkpoints=(f"vin:{weak8}", f"ppo:{untrained_ppo8}"), shipped=False, size=8,
                           test_maps=10, out_dir=str(out), progress=False)
    with torch_threads(1):
        results = run_quality(config, log=lambda *_: None)
    by_agent = {v["agent"]: v for v in results["victims"].values()}
    assert set(by_agent) == {"vin", "ppo"}
    assert by_agent["ppo"]["timesteps"] == 0 and by_agent["ppo"]["name"] == "ppo_8x8_0_steps.zip"
    for victim in by_agent.values():
        assert set(victim["units"]) == set(QUALITY_UNITS) and victim["test_maps"] == 10
        oracle = victim["units"]["oracle/n=1"]
        for crit in ("steps", "cost"):
            assert victim["units"]["learned-x5/n=1"][crit]["successes"] <= oracle[crit]["successes"]
            low, high = oracle[crit]["ci95"]
            assert low <= oracle[crit]["success"] <= high
    # An untrained policy is a far weaker navigator than a damaged VIN.
    assert by_agent["ppo"]["held_out_success"] < by_agent["vin"]["held_out_success"]
    table = (out / "quality.md").read_text()
    assert "| PPO | ppo_8x8_0_steps.zip |" in table and "| VIN | weak.pt |" in table
    for name in ("quality.png", "competence.png", "tradeoff.png"):
        assert (out / name).stat().st_size > 10_000


def test_victim_specs():
    assert parse_victim("runs/a.pt") == ("vin", "runs/a.pt")
    assert parse_victim("dqn:runs/d.zip") == ("dqn", "runs/d.zip")
    assert parse_victim("C:/x.pt") == ("vin", "C:/x.pt")
    with pytest.raises(ValueError, match="victim"):
        parse_victim("")
    with pytest.raises(FileNotFoundError, match=r"'nope.zip' \(PPO\)"):
        QualityConfig(checkpoints=("ppo:nope.zip",)).validate()


def test_quality_errors_name_the_argument(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        QualityConfig(checkpoints=(str(tmp_path / "none.pt"),)).validate()
    with pytest.raises(ValueError, match="no victim"):
        QualityConfig(shipped=False).validate()
    with pytest.raises(SystemExit) as exc:
        main(["quality", "--size", "8", "--test-maps", "0"])
    assert exc.value.code == 2 and "--test-maps" in capsys.readouterr().err


def test_robustness_draws_the_competence_view_from_one_command(tmp_path, weak8, untrained_ppo8):
    """`gridnav robustness --checkpoints ...` attacks the checkpoints and the compared models, resumably."""
    out = tmp_path / "rob"
    argv = ["robustness", "--size", "8", "--agents", "vin,ppo", "--n", "1", "--strategies", "paper", "--maps", "20",
            "--no-figure", "--quiet", "--out", str(out), "--competence-maps", "8",
            "--checkpoints", str(weak8), f"ppo:{untrained_ppo8}"]
    with torch_threads(1):
        assert main(argv) == 0
    results = json.loads((out / "robustness.json").read_text())
    view = results["competence"]
    assert view["test_maps"] == 8 and results["config"]["checkpoints"] == [str(weak8), f"ppo:{untrained_ppo8}"]
    # The compared agents' own (shipped) models are victims beside the checkpoints, named "shipped".
    assert sorted((v["agent"], v["name"]) for v in view["victims"]) == [
        ("ppo", "ppo_8x8_0_steps.zip"), ("ppo", "shipped"), ("vin", "shipped"), ("vin", "weak.pt")]
    quality = json.loads((out / "competence" / "quality.json").read_text())
    for v in view["victims"]:
        (full,) = [q for q in quality["victims"].values() if (q["agent"], q["name"]) == (v["agent"], v["name"])]
        assert v["held_out_success"] == full["held_out_success"]
        assert v["units"]["oracle/n=1"] == {c: full["units"]["oracle/n=1"][c] for c in ("steps", "cost")}
    shipped_ppo, untrained = (next(v for v in view["victims"] if v["agent"] == "ppo" and v["name"] == name)
                              for name in ("shipped", "ppo_8x8_0_steps.zip"))
    assert untrained["held_out_success"] < shipped_ppo["held_out_success"]
    # --no-figure skips every figure of the command, the competence view's too; its table is written.
    assert (out / "competence" / "quality.md").exists() and not (out / "competence" / "competence.png").exists()
    table = (out / "robustness.md").read_text()
    assert "across training checkpoints" in table and "| PPO | ppo_8x8_0_steps.zip |" in table
    # Resumed, the competence view keeps its victims (by their files' digests) and gives the same numbers.
    before = quality["victims"]
    with torch_threads(1):
        assert main(argv + ["--resume"]) == 0
    assert json.loads((out / "competence" / "quality.json").read_text())["victims"] == before


def test_robustness_checkpoints_are_checked_before_any_work(tmp_path, capsys):
    assert main(["robustness", "--size", "8", "--out", str(tmp_path / "r"), "--checkpoints", "ppo:nope.zip"]) != 0
    err = capsys.readouterr().err
    assert "nope.zip" in err and "PPO" in err
    assert not (tmp_path / "r").exists()
    with pytest.raises(ValueError, match="competence_maps"):
        RobustnessConfig(size=8, checkpoints=("x.pt",), competence_maps=0).validate()


def test_tradeoff_figure_names_its_points_and_marks_half_the_shipped_vin(tmp_path, monkeypatch):
    assert _short_name("vin_28x28_robust3.epoch004.pt") == "robust3.epoch004"
    assert _short_name("shipped") == "shipped" and _short_name("weak.pt") == "weak"
    assert _run_and_epoch("vin_28x28_robust3.epoch004.pt") == ("robust3", 4)
    assert _run_and_epoch("vin_28x28_robust.pt") == ("robust", None)
    unit = {c: {"success": s, "ci95": [s / 2, s * 2]} for c, s in (("steps", 0.02), ("cost", 0.08))}
    results = {"settings": {"test_maps": 500}, "victims": {
        "a": {"name": "shipped", "agent": "vin", "authors_success": 0.98, "units": {"oracle/n=1": unit}},
        "b": {"name": "vin_28x28_robust.pt", "agent": "vin", "authors_success": 0.979, "units": {"oracle/n=1": unit}},
        "c": {"name": "ppo.zip", "agent": "ppo", "authors_success": 0.5, "units": {"oracle/n=1": unit}}}}
    lines = []
    monkeypatch.setattr(Axes, "axhline", lambda self, y, **kw: lines.append(y))
    draw_tradeoff(results, tmp_path / "t.png")
    # One dashed line per criterion at half the shipped VIN's oracle success; PPO is not drawn.
    assert lines == [pytest.approx(1.0), pytest.approx(4.0)]
    assert (tmp_path / "t.png").stat().st_size > 10_000
    draw_tradeoff({"settings": {"test_maps": 5}, "victims": {"c": results["victims"]["c"]}}, tmp_path / "none.png")
    assert (tmp_path / "none.png").stat().st_size > 1_000
