"""``gridnav quality``: the attacks against VINs of several clean success levels."""

from __future__ import annotations

import json

import pytest
import torch

from agents.policy import VINPolicy
from gridnav.cli import main
from gridnav.quality import QUALITY_UNITS, QualityConfig, run_quality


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


def test_quality_errors_name_the_argument(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        QualityConfig(checkpoints=(str(tmp_path / "none.pt"),)).validate()
    with pytest.raises(ValueError, match="no victim"):
        QualityConfig(shipped=False).validate()
    with pytest.raises(SystemExit) as exc:
        main(["quality", "--size", "8", "--test-maps", "0"])
    assert exc.value.code == 2 and "--test-maps" in capsys.readouterr().err
