"""Damaged and hostile files and arguments (issue 31, items 2-4 and 6; item 5:
tests/gridnav/run/test_resume_digests.py),
tested as a user or an attacker would make them.

Each test crafts the file or the argument, then runs ``gridnav.cli.main`` (one line ``gridnav: error: ...``, exit
status 2, no traceback) or the Python API (one ``ValueError`` that names the file and what is wrong).
"""

from __future__ import annotations

import importlib.util
import io
import json
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli

from agents.baselines import load_baseline_file, shipped_path, train_ppo
from agents.policy import REFUSED_TORCH_FILE, VINPolicy, save_torch_file
from agents.registry import model_path
from agents.settings import PPOConfig
from attacks.detector import VulnerabilityDetector
from attacks.detector_training import labelled_part
from attacks.settings import DetectorTrainConfig
from gridnav.cli import main
from gridnav.run.parallel import ProcessExecutor, ShardStore, WorkerDiedError
from gridnav.run.study import RECORD_DIGEST_KEY, check_saved, record_digest
from gridnav.studies.defence import _read_saved
from gridnav.studies.experiment import STUDY, ReproduceConfig
from gridnav.studies.protocol import MapProtocol
from gridnav_env.datasets import MapDataset, generate_maps
from gridnav_env.storage import UnsafeOutputError, check_output_dir

#: The name of :func:`gridnav_env.storage.atomic_path`'s temporaries: ``.NAME.<pid>-<random>.tmpSUFFIX``.
TEMPORARY_NAME = re.compile(r"\..+\.\d+-[0-9a-f]{12}\.tmp(\.\w+)?")

DEEP = "[" * 200_000


def _cli(argv: list[str], capsys) -> tuple[int, str]:
    """``main(argv)``'s exit status and its last line on stderr, which must be the error and no traceback."""
    code, err = run_cli(argv, capsys)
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


#: Weights that are well-formed tensors but no trained network's: every float multiplied (NaN, inf) or scaled.
_DAMAGED_WEIGHTS = {"nan": (float("nan"), "non-finite"), "inf": (float("inf"), "non-finite"),
                    "huge": (1e36, "implausible weights")}


def _damaged(state: dict, damage: str) -> dict:
    factor = _DAMAGED_WEIGHTS[damage][0]
    return {k: v * factor if v.is_floating_point() else v for k, v in state.items()}


@pytest.mark.parametrize("damage", sorted(_DAMAGED_WEIGHTS))
@pytest.mark.parametrize("kind", ["ppo", "dqn"])
def test_an_sb3_zip_with_nan_inf_or_huge_weights_is_refused_naming_the_file(kind, damage, tmp_path):
    path = tmp_path / f"{kind}.zip"
    with zipfile.ZipFile(shipped_path(kind, 8)) as zin, zipfile.ZipFile(path, "w") as zout:
        for name in zin.namelist():
            blob = zin.read(name)
            if name == "policy.pth":
                buffer = io.BytesIO()
                torch.save(_damaged(torch.load(io.BytesIO(blob), weights_only=True), damage), buffer)
                blob = buffer.getvalue()
            zout.writestr(name, blob)
    with pytest.raises(ValueError, match=rf"{path.name}.*{_DAMAGED_WEIGHTS[damage][1]}") as info:
        load_baseline_file(kind, path, size=8)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("damage", sorted(_DAMAGED_WEIGHTS))
def test_a_detector_with_nan_inf_or_huge_weights_is_refused_naming_the_file(damage, tmp_path):
    blob = torch.load(model_path("detector", 8), map_location="cpu", weights_only=True)
    blob["state_dict"] = _damaged(blob["state_dict"], damage)
    path = tmp_path / "det.pt"
    torch.save(blob, path)
    with pytest.raises(ValueError, match=rf"{path.name}.*{_DAMAGED_WEIGHTS[damage][1]}") as info:
        VulnerabilityDetector.load(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("key, value, message", [
    ("width", 10**9, r"net width must be an int in \[1, 1024\]"),
    ("dilations", [100_000] * 7, r"net dilations must be 1 to 32 ints in 1\.\.28"),
    ("dilations", 5, r"net object of type 'int' has no len"),
    ("dropout", 0.99, r"net dropout must be a number in \[0, 0\.9\]"),
    ("dropout", -0.1, r"net dropout must be a number in \[0, 0\.9\]"),
    ("in_channels", 10**9, r"net in_channels=1000000000; a detector reads the 11 channels"),
])
def test_a_detector_whose_metadata_asks_for_an_implausible_network_is_refused_before_building_it(
        key, value, message, tmp_path, monkeypatch):
    blob = torch.load(model_path("detector", 8), map_location="cpu", weights_only=True)
    meta = json.loads(blob["metadata"])
    meta["net"][key] = value
    blob["metadata"] = json.dumps(meta)
    path = tmp_path / "det.pt"
    torch.save(blob, path)

    def no_layer(*_args, **_kwargs):
        raise AssertionError("a layer was built")

    monkeypatch.setattr(torch.nn, "Conv2d", no_layer)
    with pytest.raises(ValueError, match=rf"{path.name}.*metadata.*{message}"):
        VulnerabilityDetector.load(path)


def test_a_detector_is_not_trained_with_a_dropout_its_file_would_be_refused_for():
    from attacks.settings import MAX_DETECTOR_DROPOUT
    DetectorTrainConfig(size=8, dropout=MAX_DETECTOR_DROPOUT).validate()
    with pytest.raises(ValueError, match=r"dropout must be a number in \[0, 0\.9\], got 0\.95"):
        DetectorTrainConfig(size=8, dropout=0.95).validate()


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
    record[RECORD_DIGEST_KEY] = record_digest(record)  # resealed: past the digest check, to the entries' check
    progress.write_text(json.dumps(record))
    code, line = _cli([*argv, "--resume"], capsys)
    assert code == 2 and line.startswith("gridnav: error: --resume:") and "is damaged (missing entry" in line


def test_an_out_component_over_255_bytes_is_one_line(tmp_path, capsys):
    for argv in (["quality", "--out", str(tmp_path / ("a" * 300))],
                 ["generate", "--size", "8", "--n", "1", "--out", str(tmp_path / ("b" * 300) / "maps.npz")]):
        code, line = _cli(argv, capsys)
        assert code == 2 and "error:" in line and "File name too long" in line


def _train_to_txt(kind: str, option: str, value: str) -> list[str]:
    """``gridnav train KIND --size 8 OPTION VALUE --out KIND.txt``: were the value let through, training would stop
    at once, on the name, not on the value."""
    return ["train", kind, "--size", "8", option, value, "--out", f"{kind}.txt"]


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "detector", "--size", "8", "--parts", "0-99999999"], "part numbers are 0..999"),
    (["train", "ppo", "--size", "8", "--n-steps", "1", "--batch-size", "1"], "batch_size must be"),
    (["train", "ppo", "--size", "8", "--n-steps", "1", "--n-envs", "1"], "n_steps * n_envs must be at least 2"),
    (["train", "ppo", "--size", "8", "--clip-range", "-0.2"], "clip_range"),
    (["train", "ppo", "--size", "8", "--gae-lambda", "1.5"], "gae_lambda"),
    (["train", "dqn", "--size", "8", "--exploration-final-eps", "2"], "exploration_final_eps"),
    (["train", "dqn", "--size", "8", "--shaping-scale", "1e308"], "shaping_scale"),
    (["train", "ppo", "--size", "8", "--shaping-scale=-1e308"], "shaping_scale must be a number in [0, 1000]"),
    (["train", "ppo", "--size", "8", "--clip-range", "0"], "clip_range must be a finite number > 0"),
    (["train", "ppo", "--size", "8", "--gae-lambda", "-0.1"], "gae_lambda must be a number in [0, 1]"),
    (["train", "ppo", "--size", "8", "--gamma", "0"], "gamma must lie in (0, 1]"),
    (["train", "dqn", "--size", "8", "--gamma", "1.5"], "gamma must lie in (0, 1]"),
    (["train", "dqn", "--size", "8", "--exploration-initial-eps", "-1"], "exploration_initial_eps must be a number"),
    (_train_to_txt("dqn", "--exploration-fraction", "0"), "exploration_fraction must be a number in (0, 1], got 0.0"),
    (_train_to_txt("ppo", "--n-envs", "\u0661\u0662"),
     "argument --n-envs: expected an integer in ASCII digits, got '\u0661\u0662'"),
    (_train_to_txt("ppo", "--net-arch", "\u0666\u0664"),
     "argument --net-arch: expected comma-separated integers in ASCII digits"),
    (_train_to_txt("vin", "--ema-decay", "\u0660.\u0665"), "argument --ema-decay: expected a number in ASCII digits"),
    (_train_to_txt("gppn", "--lr", "\u0661"), "argument --lr: expected a number in ASCII digits"),
    (_train_to_txt("ppo", "--clip-range", "\u0660.\u0662"), "expected a number in ASCII digits"),
    (["train", "detector", "--size", "8", "--width", "1000000"], "width must be an int <= 1024"),
    (["reproduce", "--n", "1", "1"], "n_values must be distinct"),
    (["reproduce", "--methods", ""], "methods must be distinct strategies, at least one"),
    (["reproduce", "--test-maps", "\u0663"], "expected a positive integer in ASCII digits, got '\u0663'"),
    (["reproduce", "--seed", "\uff11"], "expected a non-negative integer in ASCII digits"),  # a full-width 1
    (["reproduce", "--checkpoint", ""], "--checkpoint must not be empty"),
    (["sweep", "--checkpoint", ""], "--checkpoint must not be empty"),
    (["evaluate", "vin", "--size", "8", "--checkpoint", ""], "--checkpoint must not be empty"),
    (["quality", "--out", "/dev"], "a character device, which is not a regular file or directory"),
    (["defence", "robust.pt", "--out", "/proc/gridnav"], "the kernel's own file systems"),
    (["robustness", "--agents", "vin", "--ppo", "damaged.zip"], "is given but no ppo agent is run"),
    (["robustness", "--agents", "vin,dqn", "--dqn", "missing.zip"], "dqn: the model file 'missing.zip' does not exist"),
])
def test_settings_that_would_crash_or_mislead_are_one_line_errors(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, line = _cli(argv, capsys)
    assert code == 2 and "error:" in line and message in line


@pytest.mark.parametrize("name, shipped", [("checkpoint", "VIN"), ("detector", "detector")])
def test_an_empty_file_name_is_not_the_shipped_file_in_the_python_api_either(name, shipped):
    with pytest.raises(ValueError, match=rf"{name} must be a non-empty file path, or None for the shipped {shipped}"):
        ReproduceConfig(**{name: ""}).validate()
    ReproduceConfig(**{name: None}).validate()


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
    # A killed run: its temporaries are made (and listed in the output's journal) but never renamed.
    script = (
        "import os, sys\n"
        "from pathlib import Path\n"
        "from gridnav_env.storage import atomic_path, output_lock\n"
        "out = Path(sys.argv[1])\n"
        "with output_lock(out, is_dir=True):\n"
        "    with atomic_path(out / 'shards' / 'paper-n1' / '000000-000010.npz') as shard:\n"
        "        with atomic_path(out / 'fig1_vin_path.png') as fig:\n"
        "            print(shard, fig, flush=True)\n"
        "            os._exit(9)\n"  # killed: no cleanup runs
    )
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 9, done.stderr
    killed = [Path(p) for p in done.stdout.split()]
    assert len(killed) == 2 and all(tmp.exists() and TEMPORARY_NAME.fullmatch(tmp.name) for tmp in killed)
    # A user's files named like temporaries, which no journal lists, stay.
    lookalike = tmp_path / ".fig3_success.png.abcd1234.tmp.png"
    lookalike.write_bytes(b"\x89PNG\r\n\x1a\n mine")
    foreign = tmp_path / ".notes.txt.abcdefgh.tmp.txt"
    foreign.write_text("not gridnav's")
    with STUDY.open(tmp_path, {"x": 1}, resume=True):
        pass
    assert not any(tmp.exists() for tmp in killed) and lookalike.exists() and foreign.exists()


def test_a_fresh_reproduce_keeps_a_user_file_named_like_a_figure_temporary(tmp_path):
    lookalike = tmp_path / ".fig3_success.png.abcd1234.tmp.png"
    lookalike.write_bytes(b"the user's")
    with STUDY.open(tmp_path, {"x": 1}, resume=False):
        pass
    with STUDY.open(tmp_path, {"x": 1}, resume=False):
        pass
    assert lookalike.read_bytes() == b"the user's"


def test_training_ppo_leaves_no_sb3_directory_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    if importlib.util.find_spec("tensorboard") is not None:
        pytest.skip("with tensorboard installed SB3 logs to NAME_tb/, never to /tmp")
    train_ppo(PPOConfig(size=8, total_timesteps=64, n_envs=2, n_steps=32, batch_size=32, n_epochs=1, eval_freq=64,
                        out=str(tmp_path / "ppo.zip")), MapProtocol(size=8).held_out_maps(2), log=None)
    assert [p.name for p in (tmp_path / "tmp").iterdir() if p.name.startswith("SB3-")] == []


# -- item 6: resource guards with stated limits ------------------------------------------------------
def _declaring(path: Path, members: dict[str, bytes], big: str, size: int) -> None:
    """A zip (deflated, so small on disk) of ``members``, with ``big`` declaring ``size`` bytes of whitespace."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zout:
        for name, blob in members.items():
            if name != big:
                zout.writestr(name, blob)
        with zout.open(big, "w", force_zip64=True) as fh:
            chunk = b" " * 2**20
            for _ in range(size // len(chunk)):
                fh.write(chunk)
            fh.write(b" " * (size % len(chunk)))


def test_an_sb3_zip_whose_data_declares_more_than_its_limit_is_refused_before_reading(tmp_path, capsys):
    from agents.sb3_files import MAX_ZIP_MEMBER_BYTES
    path = tmp_path / "ppo.zip"
    with zipfile.ZipFile(shipped_path("ppo", 8)) as zin:
        members = {name: zin.read(name) for name in zin.namelist()}
    _declaring(path, members, "data", MAX_ZIP_MEMBER_BYTES["data"] + 1)
    assert path.stat().st_size < 4 * 2**20  # a few MB on disk, 64 MiB declared
    code, line = _cli(["evaluate", "ppo", str(path), "--size", "8"], capsys)
    assert code == 2 and str(path) in line and "'data' declares 67,108,865 bytes" in line and "67,108,864" in line


def test_a_dataset_with_an_extra_array_or_an_oversize_one_is_refused_before_reading(tmp_path, capsys):
    from gridnav_env.datasets import MAX_ARRAY_BYTES
    path = tmp_path / "maps.npz"
    generate_maps(2, 8, seed=0).save(path)
    with zipfile.ZipFile(path) as zin:
        members = {name: zin.read(name) for name in zin.namelist()}
    _declaring(path, {**members, "extra.npy": b""}, "extra.npy", 2**20)  # an array no dataset has
    code, line = _cli(["evaluate", "vin", "--size", "8", "--maps", str(path)], capsys)
    assert code == 2 and str(path) in line and "holds an array 'extra.npy'" in line
    _declaring(path, members, "metadata.npy", MAX_ARRAY_BYTES["metadata"] + 1)  # a known one, too large
    code, line = _cli(["evaluate", "vin", "--size", "8", "--maps", str(path)], capsys)
    assert code == 2 and str(path) in line and "'metadata' declares 1,048,577 bytes" in line and "1,048,576" in line


def test_more_workers_than_cores_are_refused_unless_forced(tmp_path, capsys, monkeypatch):
    import os

    import gridnav.cli.settings
    monkeypatch.setattr(os, "sched_getaffinity", lambda _: {0, 1}, raising=False)  # agents.threads.available_cores
    argv = ["reproduce", "--size", "8", "--workers", "3", "--out", str(tmp_path / "out")]
    code, line = _cli(argv, capsys)
    assert code == 2 and "--workers 3 is more than the 2 CPU cores here" in line and "--force-workers" in line
    assert gridnav.cli.settings.workers_over_cores(3, force=True) is None
    assert gridnav.cli.settings.workers_over_cores(2, force=False) is None


def test_a_ray_address_where_nothing_listens_fails_in_seconds_naming_it(monkeypatch):
    import socket
    import time

    from gridnav.run import parallel
    with socket.socket() as s:  # a port of this machine where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    started = time.perf_counter()
    with pytest.raises(ValueError, match=rf"--ray-address 127.0.0.1:{port}: no Ray cluster answered there within 10 s"):
        parallel.probe_ray_address(f"127.0.0.1:{port}")
    assert time.perf_counter() - started < parallel.RAY_CONNECT_SECONDS
    # an address that never answers (a host that drops the packets): the probe's timeout ends the wait
    monkeypatch.setattr(parallel.socket, "create_connection", lambda *a, **k: (_ for _ in ()).throw(TimeoutError()))
    with pytest.raises(ValueError, match=r"ray://10.0.0.1:6379: no Ray cluster answered there within 0.5 s \(no"):
        parallel.probe_ray_address("ray://10.0.0.1:6379", timeout=0.5)


def test_n_envs_above_the_limit_is_refused_before_any_env_is_built(tmp_path, capsys):
    from agents.baselines import MAX_N_ENVS
    for kind in ("ppo", "dqn"):
        code, line = _cli(["train", kind, "--size", "8", "--n-envs", "100000", "--vec-env", "native",
                           "--out", str(tmp_path / f"{kind}.zip")], capsys)
        assert code == 2 and "n_envs" in line and f"[1, {MAX_N_ENVS}]" in line and "100000" in line
