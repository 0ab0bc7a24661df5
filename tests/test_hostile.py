"""Damaged and hostile files and arguments (issue 31, items 2-4), tested as a user or an attacker would make them.

Each test crafts the file or the argument, then runs ``gridnav.cli.main`` (one line ``gridnav: error: ...``, exit
status 2, no traceback) or the Python API (one ``ValueError`` that names the file and what is wrong).
"""

from __future__ import annotations

import importlib.util
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.baselines import load_baseline_file, shipped_path, train_ppo
from agents.policy import REFUSED_TORCH_FILE, VINPolicy, save_torch_file
from agents.registry import model_path
from agents.settings import PPOConfig
from attacks.detector import VulnerabilityDetector
from attacks.detector_training import labelled_part
from attacks.settings import DetectorTrainConfig
from gridnav.cli import main
from gridnav.defence import _read_saved
from gridnav.experiment import STUDY
from gridnav.parallel import ProcessExecutor, ShardStore, WorkerDiedError
from gridnav.protocol import MapProtocol
from gridnav.study import check_saved
from gridnav_env.datasets import MapDataset, generate_maps
from gridnav_env.storage import UnsafeOutputError, check_output_dir

DEEP = "[" * 200_000


def _cli(argv: list[str], capsys) -> tuple[int, str]:
    """``main(argv)``'s exit status and its last line on stderr, which must be the error and no traceback."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, (err.strip().splitlines() or [""])[-1]


class _Stranger:
    """An object only unpickling could read back (what a hostile ``.pt`` file holds)."""


# -- item 2: crash paths on damaged files --------------------------------------------------------
def test_a_detector_whose_map_ids_are_a_string_is_refused_naming_the_file(tmp_path):
    blob = torch.load(model_path("detector", 28), map_location="cpu", weights_only=True)
    blob["map_ids"] = "hello"
    path = tmp_path / "det.pt"
    torch.save(blob, path)
    with pytest.raises(ValueError, match=rf"{path.name}.*map_ids are a str"):
        VulnerabilityDetector.load(path)


def test_refused_pt_files_say_so_in_one_line_without_torchs_advice(tmp_path):
    path = tmp_path / "vin.pt"
    torch.save({"metadata": "{}", "state_dict": {}, "payload": _Stranger()}, path)
    for load in (VINPolicy.load, VulnerabilityDetector.load):
        with pytest.raises(ValueError) as info:
            load(path)
        message = str(info.value)
        assert str(path) in message and REFUSED_TORCH_FILE in message
        assert "\n" not in message and "weights_only" not in message


def test_an_sb3_zip_with_deeply_nested_data_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "ppo.zip"
    with zipfile.ZipFile(shipped_path("ppo", 8)) as zin, zipfile.ZipFile(path, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, DEEP if name == "data" else zin.read(name))
    with pytest.raises(ValueError, match=rf"{path.name}.*nested too deeply"):
        load_baseline_file("ppo", path, size=8)


def _rewrite_npz(path: Path, **changes) -> None:
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays.update(changes)
    np.savez(path, **arrays)


def test_a_dataset_with_deeply_nested_metadata_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "maps.npz"
    generate_maps(2, 8, seed=0).save(path)
    _rewrite_npz(path, metadata=np.array(DEEP))
    with pytest.raises(ValueError, match=rf"{path.name}.*nested too deeply"):
        MapDataset.load(path)


def test_a_trajectory_that_stays_on_one_cell_is_refused_naming_the_file(tmp_path, capsys):
    maps = generate_maps(1, 8, seed=0)
    start, goal = maps.starts[0], maps.goals[0]
    step = np.sign(goal - start)
    stuck = np.array([start, start, start + step])  # stays on the start once, then moves
    path = tmp_path / "stuck.npz"
    MapDataset(maps.obstacles, maps.starts, (start + step)[None], trajectories=[stuck], validate=False).save(path)
    with pytest.raises(ValueError, match=rf"{path.name}.*stays on one cell"):
        MapDataset.load(path)
    code, line = _cli(["evaluate", "vin", "--size", "8", "--maps", str(path), "--quiet"], capsys)
    assert code == 2 and line.startswith("gridnav: error:") and "stays on one cell" in line


@pytest.mark.parametrize("damage", ["missing", "truncated", "empty", "identity"])
def test_damaged_label_parts_are_refused_naming_the_file(damage, tmp_path):
    config = DetectorTrainConfig(size=8, labels=str(tmp_path))
    path = tmp_path / "part000.npz"
    arrays = {k: np.zeros(1) for k in ("obstacles", "starts", "goals", "paths", "success_steps", "success_cost",
                                       "step_increase")}
    if damage == "missing":
        del arrays["paths"]
        np.savez_compressed(path, identity=json.dumps({}), **arrays)
    elif damage == "identity":
        np.savez_compressed(path, identity=json.dumps([1, 2]), **arrays)
    elif damage == "truncated":
        np.savez_compressed(path, identity=json.dumps({}), **arrays)
        path.write_bytes(path.read_bytes()[:40])
    else:
        path.write_bytes(b"")
    with pytest.raises(ValueError, match=rf"labels: .*{path.name}.* is damaged"):
        labelled_part(config, VINPolicy.pretrained(8), 0, log=None)


def test_a_resumed_defence_record_without_its_entries_is_refused_naming_it(tmp_path):
    path = tmp_path / "defence.json"
    for damaged in ({"settings": {}, "attacks": {}}, {"settings": {}, "clean": {}, "attacks": {"paper/n=1": {}}},
                    {"settings": {}, "clean": [], "attacks": {}}):
        with pytest.raises(ValueError, match=rf"--resume: .*{path.name}.* is damaged"):
            check_saved(path, lambda damaged=damaged: _read_saved(damaged))


def test_a_reproduce_resume_with_a_unit_summary_missing_its_entries_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["reproduce", "--size", "8", "--test-maps", "30", "--n", "1", "--methods", "paper", "--no-figures",
            "--quiet", "--out", str(out)]
    assert main(argv) == 0
    progress = out / "progress.json"
    record = json.loads(progress.read_text())
    record["units"]["paper/n=1"] = {"steps": {}}
    progress.write_text(json.dumps(record))
    code, line = _cli([*argv, "--resume"], capsys)
    assert code == 2 and line.startswith("gridnav: error: --resume:") and "is damaged (missing entry" in line


def test_an_out_component_over_255_bytes_is_one_line(tmp_path, capsys):
    for argv in (["quality", "--out", str(tmp_path / ("a" * 300))],
                 ["generate", "--size", "8", "--n", "1", "--out", str(tmp_path / ("b" * 300) / "maps.npz")]):
        code, line = _cli(argv, capsys)
        assert code == 2 and "error:" in line and "File name too long" in line


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "detector", "--size", "8", "--parts", "0-99999999"], "part numbers are 0..999"),
    (["train", "ppo", "--size", "8", "--n-steps", "1", "--batch-size", "1"], "batch_size must be"),
    (["train", "ppo", "--size", "8", "--n-steps", "1", "--n-envs", "1"], "n_steps * n_envs must be at least 2"),
    (["train", "ppo", "--size", "8", "--clip-range", "-0.2"], "clip_range"),
    (["train", "ppo", "--size", "8", "--gae-lambda", "1.5"], "gae_lambda"),
    (["train", "dqn", "--size", "8", "--exploration-final-eps", "2"], "exploration_final_eps"),
    (["train", "dqn", "--size", "8", "--shaping-scale", "1e308"], "shaping_scale"),
    (["train", "detector", "--size", "8", "--width", "1000000"], "width must be an int <= 1024"),
    (["reproduce", "--n", "1", "1"], "n_values must be distinct"),
    (["reproduce", "--methods", ""], "methods must be distinct strategies, at least one"),
    (["reproduce", "--test-maps", "\u0663"], "expected a positive integer"),
    (["sweep", "--checkpoint", ""], "--checkpoint must not be empty"),
    (["evaluate", "vin", "--size", "8", "--checkpoint", ""], "--checkpoint must not be empty"),
    (["quality", "--out", "/dev"], "a character device, which is not a regular file or directory"),
    (["defence", "robust.pt", "--out", "/proc/gridnav"], "the kernel's own file systems"),
])
def test_settings_that_would_crash_or_mislead_are_one_line_errors(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, line = _cli(argv, capsys)
    assert code == 2 and "error:" in line and message in line


def test_a_full_disk_keeps_the_previous_state_and_is_one_line(tmp_path, monkeypatch):
    path = tmp_path / "vin.pt.state"
    save_torch_file({"epoch": 1}, path, "training state")
    before = path.read_bytes()

    def full(*_args, **_kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 64 vs 0\nmore torch lines")

    monkeypatch.setattr(torch, "save", full)
    with pytest.raises(OSError, match=rf"could not write the training state .*{path.name}.*disk full") as info:
        save_torch_file({"epoch": 2}, path, "training state")
    assert "\n" not in str(info.value)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_a_killed_worker_is_one_line_that_says_resume_continues():
    with ProcessExecutor(2) as executor, pytest.raises(WorkerDiedError, match="a worker died.*--resume"):
        list(executor.imap_unordered(os._exit, [(9,), (9,)]))


# -- item 4: outputs ---------------------------------------------------------------------------------
def test_an_output_directory_holding_device_files_or_fifos_is_refused(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    with pytest.raises(UnsafeOutputError, match="'pipe', a FIFO"):
        check_output_dir(tmp_path, "--out")
    with pytest.raises(UnsafeOutputError, match="character device"):
        check_output_dir("/dev", "--out")


def test_a_fresh_run_removes_only_the_packages_own_shard_files(tmp_path):
    store = ShardStore(tmp_path / "shards")
    store.save("paper-n1", 0, 10, {"x": np.arange(10)})
    (tmp_path / "shards" / "notes.txt").write_text("mine")
    (tmp_path / "shards" / "paper-n1" / "keep.npz").write_text("mine too")
    (tmp_path / "shards" / "empty-stage").mkdir()
    store.clear()
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert left == ["shards", "shards/notes.txt", "shards/paper-n1", "shards/paper-n1/keep.npz"]


def test_a_later_run_removes_the_stale_temporaries_of_a_killed_one(tmp_path):
    stale = tmp_path / ".fig1_vin_path.png.k3j_x9aq.tmp.png"
    shard = tmp_path / "shards" / "paper-n1" / ".000000-000010.npz.abcdefgh.tmp.npz"
    shard.parent.mkdir(parents=True)
    for f in (stale, shard):
        f.write_bytes(b"half a figure")
    foreign = tmp_path / ".notes.txt.abcdefgh.tmp.txt"
    foreign.write_text("not gridnav's")
    with STUDY.open(tmp_path, {"x": 1}, resume=True):
        pass
    assert not stale.exists() and not shard.exists() and foreign.exists()


def test_training_ppo_leaves_no_sb3_directory_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    if importlib.util.find_spec("tensorboard") is not None:
        pytest.skip("with tensorboard installed SB3 logs to NAME_tb/, never to /tmp")
    train_ppo(PPOConfig(size=8, total_timesteps=64, n_envs=2, n_steps=32, batch_size=32, n_epochs=1, eval_freq=64,
                        out=str(tmp_path / "ppo.zip")), MapProtocol(size=8).held_out_maps(2), log=None)
    assert [p.name for p in (tmp_path / "tmp").iterdir() if p.name.startswith("SB3-")] == []
