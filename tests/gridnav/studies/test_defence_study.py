"""The defence study (``gridnav defence``): its options reach the config, and a standard and a robust VIN side by
side, resumable."""

from __future__ import annotations

import copy

import pytest
import torch

from agents.training import VINTrainConfig
from gridnav.cli import build_parser
from gridnav.studies.defence import DEFENCE_ATTACKS, DefenceConfig, run_defence


def test_cli_options_reach_the_config():
    args = build_parser().parse_args(["train", "vin", "--size", "8", "--adversarial", "--adversarial-maps", "50",
                                      "--adversarial-attack", "learned", "--keep-last", "--lr", "0.001,0.0005"])
    assert args.adversarial and args.adversarial_maps == 50 and args.adversarial_attack == "learned"
    assert args.keep_last and args.lr == [0.001, 0.0005]
    args = build_parser().parse_args(["train", "vin", "--adversarial", "--adversarial-attack", "greedy",
                                      "--adversarial-obstacles", "3"])
    assert args.adversarial_attack == "greedy" and args.adversarial_obstacles == 3
    with pytest.raises(ValueError, match="adversarial_attack"):
        VINTrainConfig(adversarial_attack="beam").validate()
    with pytest.raises(FileNotFoundError, match="init"):
        VINTrainConfig(init="/no/such/file.pt").validate()


def test_defence_run_side_by_side_and_resume(tmp_path, vin8, defence_maps8):
    robust = tmp_path / "robust.pt"
    policy = copy.deepcopy(vin8)
    with torch.no_grad():
        policy.vin.w.mul_(0.9)  # a different network, still a competent planner
    policy.save(robust)
    config = DefenceConfig(robust=str(robust), size=8, test_maps=40, out_dir=str(tmp_path / "d"))
    results = run_defence(config, log=lambda *_: None)
    assert list(results["attacks"]) == list(DEFENCE_ATTACKS)
    for key, row in results["attacks"].items():
        for model in ("standard", "robust"):
            assert row[model]["maps"] == 40
            if key.endswith("n=1"):
                for crit in ("steps", "cost"):
                    assert row[model][crit]["successes"] <= results["attacks"]["oracle/n=1"][model][crit]["successes"]
        assert 0 <= row["paired"]["steps"]["p"] <= 1
    assert results["clean"]["standard"]["authors_success"] > 0.99
    for model in ("standard", "robust"):
        paths = results["clean_paths"][model]
        assert paths["maps"] == 40 and paths["mean_excess_steps"] >= 0 and 0 <= paths["optimal_length_share"] <= 1
    assert "mean path cost" in (tmp_path / "d" / "defence.md").read_text()
    for key, row in results["reductions"].items():
        for crit in ("steps", "cost"):
            r, s = row[crit], results["attacks"][key]
            if s["standard"][crit]["successes"] == 0:
                assert r == {"reduction": None, "ci": None}
            else:
                expected = 1 - s["robust"][crit]["successes"] / s["standard"][crit]["successes"]
                assert r["reduction"] == pytest.approx(expected)
                assert r["ci"] is None or r["ci"][0] <= r["reduction"] <= r["ci"][1]
    for name in ("defence.json", "defence.md", "defence.png"):
        assert (tmp_path / "d" / name).is_file()
    again = run_defence(config, resume=True, log=lambda *_: None)
    assert again["attacks"] == results["attacks"]
    with pytest.raises(ValueError, match="other settings"):
        run_defence(DefenceConfig(robust=str(robust), size=8, test_maps=30, out_dir=str(tmp_path / "d")),
                    resume=True, log=lambda *_: None)
    with pytest.raises(FileNotFoundError, match="robust"):
        DefenceConfig(robust=str(tmp_path / "none.pt")).validate()
