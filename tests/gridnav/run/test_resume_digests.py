"""``--resume`` checks what it reads against the digests the run recorded (issue 31, item 5: ``reproduce``,
``robustness``, ``quality``, ``defence``), tested as an attacker does it: edit ``progress.json``, truncate or
replace ``outcomes.npz``, flip a byte of a shard, then resume through
``gridnav.cli.main`` and expect one line, exit status 2, naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import run_cli

from agents.registry import model_path
from gridnav.cli import main
from gridnav.run import study
from gridnav.studies import experiment
from gridnav.studies.defence import DefenceConfig, run_defence
from gridnav.studies.experiment import ReproduceConfig, reproduce
from gridnav.studies.quality import QualityConfig, run_quality

#: The smallest reproduce run: 30 test maps of 8x8, one unit, in three shards of ten maps.
ARGV = ["reproduce", "--size", "8", "--test-maps", "30", "--n", "1", "--methods", "paper", "--no-figures", "--quiet",
        "--shard-maps", "10"]

#: The same run as settings of the API.
CONFIG = dict(size=8, test_maps=30, n_values=(1,), methods=("paper",), figures=False, progress=False, shard_maps=10)

#: The attacks of ``--attacks all``: the first three are one task each, then the gradient's three shards.
SHARDED = dict(attacks="all")

REFUSED = "does not match the digest this run recorded when it wrote it"


def _cli(argv: list[str], capsys) -> tuple[int, str]:
    """``main(argv)``'s exit status and its stderr, which must be one line and no traceback."""
    code, err = run_cli(argv, capsys)
    return code, err.strip()


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished run's output (copied by each test that damages it)."""
    out = tmp_path_factory.mktemp("finished")
    assert main([*ARGV, "--out", str(out)]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        if f.is_file():
            (dst / f.name).write_bytes(f.read_bytes())
    return dst


def _refused(out: Path, name: str, capsys) -> None:
    code, err = _cli([*ARGV, "--out", str(out), "--resume"], capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("gridnav: error: --resume:") and REFUSED in err and repr(str(out / name)) in err, err


def test_an_untouched_run_resumes_to_the_same_results(finished, tmp_path, capsys):
    out = _copy(finished, tmp_path / "out")
    code, err = _cli([*ARGV, "--out", str(out), "--resume"], capsys)
    assert code == 0, err
    assert (out / "outcomes.npz").read_bytes() == (finished / "outcomes.npz").read_bytes()
    record = json.loads((out / "progress.json").read_text())
    assert set(record[study.DIGESTS_KEY]) == {"outcomes.npz"}
    assert record[study.RECORD_DIGEST_KEY] == study.record_digest(record)


def test_an_edited_progress_record_is_refused(finished, tmp_path, capsys):
    out = _copy(finished, tmp_path / "out")
    record = json.loads((out / "progress.json").read_text())
    record["units"]["paper/n=1"]["success"] = 0.99
    (out / "progress.json").write_text(json.dumps(record))
    _refused(out, "progress.json", capsys)
    del record[study.RECORD_DIGEST_KEY]  # a record without its own digest is refused as well
    (out / "progress.json").write_text(json.dumps(record))
    _refused(out, "progress.json", capsys)


def test_a_truncated_or_replaced_outcomes_file_is_refused(finished, tmp_path, capsys):
    out = _copy(finished, tmp_path / "out")
    data = (out / "outcomes.npz").read_bytes()
    (out / "outcomes.npz").write_bytes(data[: len(data) // 2])
    _refused(out, "outcomes.npz", capsys)
    # a well-formed outcomes file of another (3-map) run
    other = tmp_path / "other"
    assert main(["reproduce", "--size", "8", "--test-maps", "3", "--n", "1", "--methods", "paper", "--no-figures",
                 "--quiet", "--out", str(other)]) == 0
    (out / "outcomes.npz").write_bytes((other / "outcomes.npz").read_bytes())
    _refused(out, "outcomes.npz", capsys)


def test_a_flipped_byte_in_a_kept_shard_is_refused(tmp_path, capsys, monkeypatch):
    real, calls = experiment.run_shard, []

    def interrupted(*args):
        if len(calls) == 5:  # three one-task units, then two of the gradient's shards
            raise KeyboardInterrupt
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(experiment, "run_shard", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        reproduce(ReproduceConfig(out_dir=str(out), **CONFIG, **SHARDED), log=lambda *_: None)
    monkeypatch.undo()
    kept = sorted((out / study.SHARD_DIR).rglob("*.npz"))
    assert len(kept) == 2
    recorded = json.loads((out / "progress.json").read_text())[study.DIGESTS_KEY]
    assert {str(f.relative_to(out)) for f in kept} <= set(recorded)
    data = bytearray(kept[1].read_bytes())
    data[len(data) // 2] ^= 0x01
    kept[1].write_bytes(bytes(data))
    argv = [*ARGV, "--attacks", "all", "--out", str(out), "--resume"]
    code, err = _cli(argv, capsys)
    assert code == 2 and len(err.splitlines()) == 1 and REFUSED in err and repr(str(kept[1])) in err, err
    kept[1].unlink()  # as the message says: remove it, and --resume recomputes it
    code, err = _cli(argv, capsys)
    assert code == 0, err


def test_quality_refuses_an_edited_record(tmp_path):
    config = QualityConfig(size=8, test_maps=20, out_dir=str(tmp_path / "q"), progress=False)
    run_quality(config, log=lambda *_: None)
    record = tmp_path / "q" / "quality.json"
    saved = json.loads(record.read_text())
    victim = next(iter(saved["victims"].values()))
    victim["units"]["oracle/n=1"]["steps"]["success"] = 0.99  # an attacker's edit
    record.write_text(json.dumps(saved))
    with pytest.raises(ValueError, match=REFUSED):
        run_quality(config, resume=True, log=lambda *_: None)


def test_defence_refuses_a_flipped_outcomes_file(tmp_path):
    robust = tmp_path / "robust.pt"
    robust.write_bytes(model_path("vin", 8).read_bytes())
    config = DefenceConfig(robust=str(robust), size=8, test_maps=20, out_dir=str(tmp_path / "d"))
    run_defence(config, log=lambda *_: None)
    outcomes = tmp_path / "d" / "outcomes.npz"
    data = bytearray(outcomes.read_bytes())
    data[len(data) // 2] ^= 0xFF
    outcomes.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=REFUSED):
        run_defence(config, resume=True, log=lambda *_: None)
    assert run_defence(config, log=lambda *_: None)["attacks"]  # a fresh run in the same place still works
