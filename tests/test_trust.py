"""Trust boundaries (issue 13), tested as the attacks on them were made.

Model files are data: a crafted SB3 zip must not run its payload. Outputs only
ever replace regular files. Resume refuses other settings and names them. The
CLI answers user mistakes with ``gridnav: error`` and exit 2 before long work.
Silent misreadings (float cells, start == goal, bad datasets, bad observations)
are refused at the door. A fuzz test drives the parser and the loaders.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import stat
import time
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import cloudpickle
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.io import savemat
from stable_baselines3 import DQN, PPO

from agents.baselines import UnsafeModelError, load_baseline_file, shipped_path
from agents.policy import VINPolicy
from agents.threads import available_threads
from agents.training import VINTrainConfig, train_vin
from attacks.scoring import top_candidates, vulnerability_scores
from gridnav.cli import build_parser, main
from gridnav.run.study import DIGESTS_KEY, FINGERPRINT_KEY, RECORD_DIGEST_KEY, record_digest
from gridnav.studies.experiment import ReproduceConfig, reproduce, run_identity
from gridnav.studies.sweep import SweepConfig, sweep
from gridnav_env import GridNavEnv
from gridnav_env.datasets import MapDataset, generate_maps, load_vin_mat
from gridnav_env.grid import GridMap
from gridnav_env.planners import PredictPlanner
from gridnav_env.storage import (
    OutputLockedError,
    UnsafeOutputError,
    atomic_path,
    output_lock,
    write_json_atomic,
    write_text_atomic,
)


def _silent(*_):
    pass


class _Payload:
    """Unpickling this creates ``marker``: the code a hostile file would run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def _observations(size: int, n: int = 24) -> np.ndarray:
    env = GridNavEnv(size=size)
    return np.stack([env.reset(options={"map": m})[0] for m in generate_maps(n, size, seed=11)])


def _rewrite_zip(src: Path, dst: Path, edit_data=None, replace: dict[str, bytes] | None = None) -> None:
    """Copy an SB3 zip, editing its JSON ``data`` and replacing or adding members."""
    replace = dict(replace or {})
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            blob = zin.read(name)
            if name == "data" and edit_data is not None:
                data = json.loads(blob)
                edit_data(data)
                blob = json.dumps(data).encode()
            zout.writestr(name, replace.pop(name, blob))
        for name, blob in replace.items():
            zout.writestr(name, blob)


# -- 1. model files are data -----------------------------------------------------------
@pytest.mark.parametrize("kind, cls", [("ppo", PPO), ("dqn", DQN)])
def test_shipped_baselines_load_without_unpickling_and_act_as_before(kind, cls):
    obs = _observations(28)
    safe = load_baseline_file(kind, shipped_path(kind), size=28)
    reference = cls.load(shipped_path(kind), device="cpu")  # SB3's own (unpickling) load of our trusted file
    assert np.array_equal(safe.predict(obs, deterministic=True)[0], reference.predict(obs, deterministic=True)[0])
    ours, theirs = safe.policy.state_dict(), reference.policy.state_dict()
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in theirs)


def test_a_pickled_payload_in_an_sb3_zip_is_never_run(tmp_path):
    marker = tmp_path / "pwned"
    payload = base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()
    # The payload is live: unpickling it (as SB3's load would) creates the marker.
    control = tmp_path / "control"
    cloudpickle.loads(cloudpickle.dumps(_Payload(control)))
    assert control.exists()

    extra = tmp_path / "extra.zip"  # an unexpected pickled field: refused
    _rewrite_zip(shipped_path("ppo"), extra,
                 lambda d: d.update(evil={":type:": "<class 'object'>", ":serialized:": payload}))
    with pytest.raises(UnsafeModelError, match="evil"):
        load_baseline_file("ppo", extra)
    assert not marker.exists()

    swapped = tmp_path / "swapped.zip"  # a known field's pickle swapped for the payload: rebuilt, never read
    _rewrite_zip(shipped_path("ppo"), swapped, lambda d: d["policy_class"].update({":serialized:": payload}))
    model = load_baseline_file("ppo", swapped)
    assert not marker.exists()
    assert model.policy.__class__.__name__ == "ActorCriticPolicy"

    weights = tmp_path / "weights.zip"  # a payload in place of the weights: torch's weights_only refuses it
    buf = io.BytesIO()
    torch.save({"x": _Payload(marker)}, buf)
    _rewrite_zip(shipped_path("ppo"), weights, replace={"policy.pth": buf.getvalue()})
    with pytest.raises(ValueError, match="not a readable PPO model"):
        load_baseline_file("ppo", weights)
    assert not marker.exists()

    member = tmp_path / "member.zip"
    _rewrite_zip(shipped_path("dqn"), member, replace={"payload.pkl": b"x"})
    with pytest.raises(UnsafeModelError, match="payload.pkl"):
        load_baseline_file("dqn", member)


def test_robustness_refuses_a_crafted_ppo_zip_without_running_it(tmp_path, capsys):
    marker = tmp_path / "pwned"
    payload = base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()
    evil = tmp_path / "evil.zip"
    _rewrite_zip(shipped_path("ppo"), evil,
                 lambda d: d.update(_evil={":type:": "<class 'object'>", ":serialized:": payload}))
    code = main(["robustness", "--agents", "ppo,vin", "--ppo", str(evil), "--maps", "2", "--quiet",
                 "--out", str(tmp_path / "out"), "--no-figure"])
    err = capsys.readouterr().err
    assert code == 2 and "gridnav: error:" in err and "pickled fields" in err
    assert not marker.exists()


# -- 2. outputs only replace regular files ------------------------------------------------
def _generate(out: Path | str, capsys) -> tuple[int, str]:
    try:
        code = main(["generate", "--size", "8", "--n", "3", "--out", str(out), "--quiet"])
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def test_a_fifo_is_refused_and_stays_a_fifo(tmp_path, capsys):
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    code, err = _generate(fifo, capsys)
    assert code == 2 and "FIFO" in err and "Traceback" not in err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    with pytest.raises(UnsafeOutputError, match="FIFO"):
        write_text_atomic(fifo, "x")


def test_a_device_node_stays_a_device(tmp_path, capsys):
    node = tmp_path / "full"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 7))  # the "full" device's numbers
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here: {exc}")
    code, err = _generate(node, capsys)
    assert code == 2 and "character device" in err
    assert stat.S_ISCHR(os.lstat(node).st_mode)


def test_directories_and_files_under_files_are_refused(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("")
    for out, message in ((tmp_path / "d", "is a directory"), (tmp_path / "f" / "x.npz", "is a file, not a directory"),
                         ("", "must not be empty")):
        code, err = _generate(out, capsys)
        assert code == 2 and message in err and "Traceback" not in err
    with pytest.raises(UnsafeOutputError, match="is a directory"):
        with atomic_path(tmp_path / "d"):
            pass


def test_symlinks_are_refused_never_written_through(tmp_path, capsys):
    target = tmp_path / "real.npz"
    generate_maps(2, 8, seed=0).save(target)  # even a gridnav dataset is not replaced through a link
    before = target.read_bytes()
    link = tmp_path / "link.npz"
    link.symlink_to(target)
    code, err = _generate(link, capsys)
    assert code == 2 and "symbolic link" in err and "link.npz" in err and "Traceback" not in err
    assert link.is_symlink() and os.readlink(link) == str(target) and target.read_bytes() == before
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "to_pipe.npz").symlink_to(tmp_path / "pipe")
    code, err = _generate(tmp_path / "to_pipe.npz", capsys)
    assert code == 2 and "symbolic link" in err
    assert stat.S_ISFIFO(os.lstat(tmp_path / "pipe").st_mode)


def test_the_temp_file_and_directory_are_fsynced_before_and_after_the_rename(tmp_path, monkeypatch):
    import gridnav_env.storage as storage

    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(storage.os, "fsync", lambda fd: (events.append(("fsync", stat.S_ISDIR(os.fstat(fd).st_mode))),
                                                         real_fsync(fd)))
    monkeypatch.setattr(storage.os, "replace", lambda a, b: (events.append(("replace", None)), real_replace(a, b)))
    write_text_atomic(tmp_path / "out.txt", "hello")
    assert events == [("fsync", False), ("replace", None), ("fsync", True)]
    assert (tmp_path / "out.txt").read_text() == "hello"


def test_a_second_run_into_a_locked_output_is_refused_before_work(tmp_path):
    with output_lock(tmp_path, is_dir=True):
        started = time.perf_counter()
        with pytest.raises(OutputLockedError, match="another gridnav run"):
            reproduce(ReproduceConfig(size=8, out_dir=str(tmp_path), progress=False), log=_silent)
        assert time.perf_counter() - started < 5
        with pytest.raises(OutputLockedError):
            with output_lock(tmp_path, is_dir=True):
                pass
    with output_lock(tmp_path, is_dir=True):  # released when the first run ends
        pass


# -- 3. resume refuses other settings ----------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_vin_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("vin") / "vin.pt"
    maps, val = generate_maps(12, 8, seed=3), generate_maps(8, 8, seed=4)
    config = VINTrainConfig(size=8, epochs=1, maps_per_batch=4, out=str(out), progress=False)
    train_vin(config, maps, val)
    return config, maps, val


@pytest.mark.parametrize("change, named", [
    ({"seed": 1}, "seed"), ({"maps_per_batch": 3}, "maps_per_batch"), ({"epochs": 2}, "epochs"),
    ({"max_grad_norm": 5.0}, "max_grad_norm"), ("maps", "maps (saved"),
])
def test_train_vin_resume_refuses_other_settings_and_names_them(tiny_vin_run, change, named, capsys):
    config, maps, val = tiny_vin_run
    if change == "maps":
        changed, maps = config, generate_maps(12, 8, seed=99)
    else:
        changed = VINTrainConfig(**{**config.__dict__, **change})
    changed = VINTrainConfig(**{**changed.__dict__, "resume": True})
    with pytest.raises(ValueError, match="other settings") as info:
        train_vin(changed, maps, val)
    assert named in str(info.value)


def test_train_vin_resume_refuses_another_size_and_a_truncated_state(tiny_vin_run, tmp_path):
    config, maps, val = tiny_vin_run
    with pytest.raises(ValueError, match="size"):
        train_vin(VINTrainConfig(**{**config.__dict__, "size": 16, "resume": True}),
                  generate_maps(4, 16, seed=1), generate_maps(4, 16, seed=2))
    out = tmp_path / "vin.pt"
    state = Path(config.out + ".state")
    shutil.copy(state, str(out) + ".state")
    Path(str(out) + ".state").write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    with pytest.raises(ValueError, match="vin.pt.state.* exists and is not a gridnav torch file"):
        train_vin(VINTrainConfig(**{**config.__dict__, "out": str(out), "resume": True}), maps, val)


def test_train_vin_resume_with_the_same_settings_is_accepted(tiny_vin_run, tmp_path):
    config, maps, val = tiny_vin_run
    out = tmp_path / "vin.pt"
    shutil.copy(config.out + ".state", str(out) + ".state")
    policy = train_vin(VINTrainConfig(**{**config.__dict__, "out": str(out), "resume": True}), maps, val)
    assert len(policy.metadata["history"]) == 1  # the saved epoch, not a new one


SWEEP8 = dict(size=8, validation_maps=40, map_set_size=1_600, train_maps=1_000, test_maps=300, theta1=(1.0,),
              theta2=(0.5,), omega3=(0.05,), progress=False)


def test_sweep_resume_refuses_other_maps_and_another_checkpoint(tmp_path):
    out = tmp_path / "sweep.json"
    sweep(SweepConfig(out=str(out), **SWEEP8), log=_silent)
    with pytest.raises(ValueError, match="validation_maps"):
        sweep(SweepConfig(out=str(out), **{**SWEEP8, "validation_maps": 2000}), resume=True, log=_silent)
    other = tmp_path / "vin8.pt"
    policy = VINPolicy.pretrained(8)
    policy.metadata["note"] = "another file"
    policy.save(other)
    with pytest.raises(ValueError, match="checkpoint"):
        sweep(SweepConfig(out=str(out), checkpoint=str(other), **SWEEP8), resume=True, log=_silent)
    out.write_text("{not json")
    with pytest.raises(ValueError, match="sweep.json"):
        sweep(SweepConfig(out=str(out), **SWEEP8), resume=True, log=_silent)


REPRO8 = dict(size=8, map_set_size=1_600, train_maps=1_000, test_maps=300, n_values=(1,), methods=("paper",),
              figures=False, progress=False)


def test_reproduce_resume_refuses_another_checkpoint_and_damaged_files(tmp_path):
    config = ReproduceConfig(out_dir=str(tmp_path), **REPRO8)
    other = tmp_path / "vin8.pt"
    policy = VINPolicy.pretrained(8)
    policy.metadata["note"] = "another file"
    policy.save(other)
    progress = tmp_path / "progress.json"
    record = {FINGERPRINT_KEY: run_identity(config), "units": {"paper/n=1": {}}, DIGESTS_KEY: {}}
    progress.write_text(json.dumps({**record, RECORD_DIGEST_KEY: record_digest(record)}))  # sealed, as a run does
    with pytest.raises(ValueError, match="checkpoint_sha256"):
        reproduce(ReproduceConfig(out_dir=str(tmp_path), checkpoint=str(other), **REPRO8), resume=True, log=_silent)
    (tmp_path / "outcomes.npz").write_bytes(b"PK\x03\x04truncated")
    with pytest.raises(ValueError, match="outcomes.npz"):
        reproduce(config, resume=True, log=_silent)
    progress.write_text('{"config": ')
    assert main(["reproduce", "--size", "8", "--out", str(tmp_path), "--resume", "--quiet"]) == 2


def test_a_fresh_run_leaves_no_file_of_an_earlier_run(tmp_path):
    # An earlier gridnav run into the output: its writes are in the output's journal (its lock file).
    with output_lock(tmp_path, is_dir=True):
        write_json_atomic(tmp_path / "results.json", {"from": "another run"})
        write_text_atomic(tmp_path / "table1.csv", "from another run\n")
        for name in ("fig2_candidates.png", "fig3_success.png"):
            with atomic_path(tmp_path / name, kind=None) as tmp:
                tmp.write_bytes(b"\x89PNG\r\n\x1a\n from another run")
    results = reproduce(ReproduceConfig(out_dir=str(tmp_path), **REPRO8), log=_silent)
    assert not (tmp_path / "fig2_candidates.png").exists() and not (tmp_path / "fig3_success.png").exists()
    assert json.loads((tmp_path / "results.json").read_text()) == json.loads(json.dumps(results))
    assert json.loads((tmp_path / "progress.json").read_text())["units"].keys() == {"paper/n=1"}


def test_a_fresh_run_keeps_a_file_no_run_recorded_and_refuses_a_foreign_one(tmp_path):
    (tmp_path / "fig4_gallery.png").write_bytes(b"\x89PNG\r\n\x1a\n the user's own")  # a PNG gridnav did not write
    reproduce(ReproduceConfig(out_dir=str(tmp_path), **REPRO8), log=_silent)
    assert (tmp_path / "fig4_gallery.png").read_bytes().endswith(b"the user's own")
    other = tmp_path / "other"
    other.mkdir()
    (other / "table1.csv").write_bytes(b"\x00\x01 binary")  # not text, and no run recorded writing it
    with pytest.raises(UnsafeOutputError, match="table1.csv.*not a gridnav text file"):
        reproduce(ReproduceConfig(out_dir=str(other), **REPRO8), log=_silent)


# -- 4. CLI failures: one line, exit 2, before the work -----------------------------------------
CLI_ERRORS = [
    (["reproduce", "--out", "{file}"], "is a regular file, not a directory"),
    (["sweep", "--out", "{dir}"], "is a directory"),
    (["train", "vin", "--size", "8", "--out", "{dir}"], "is a directory"),
    (["train", "vin", "--size", "8", "--out", "{file}/vin.pt"], "is a file, not a directory"),
    (["reproduce", "--theta1", "1e300"], "theta1 must be a finite number > 0"),
    (["sweep", "--theta1", ""], "at least one"),
    (["generate", "--n", "1000000000000", "--out", "x.npz"], "--n: expected at most"),
    (["generate", "--seed", "-1", "--out", "x.npz"], "--seed"),
    (["reproduce", "--seed", "-1"], "--seed"),
    (["train", "vin", "--seed", "-1"], "--seed"),
    (["robustness", "--seed", "-1"], "--seed"),
    (["reproduce", "--test-maps", "100000"], "test_maps must be at most 10000"),
    (["train", "vin", "--size", "8", "--max-grad-norm", "nan", "--out", "v.pt"], "expected a finite number"),
    (["train", "vin", "--size", "8", "--ema-decay", "2", "--out", "v.pt"], "ema_decay"),
    (["train", "vin", "--size", "8", "--ema-decay", "-1", "--out", "v.pt"], "ema_decay"),
    (["evaluate", "vin", "--size", "8", "--maps", "{dir}"], "is a directory"),
    (["evaluate", "vin", "--size", "8", "--checkpoint", "{dir}"], "is a directory"),
]


@pytest.mark.parametrize("argv, message", CLI_ERRORS)
def test_cli_failures_are_one_line_and_come_before_the_work(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("")
    argv = [a.format(file=tmp_path / "afile", dir=tmp_path / "adir") for a in argv]
    started = time.perf_counter()
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert "error:" in err.strip().splitlines()[-1]
    assert time.perf_counter() - started < 10


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is present")
def test_cuda_without_cuda_is_a_one_line_error(tmp_path, capsys):
    assert main(["train", "vin", "--size", "8", "--device", "cuda", "--out", str(tmp_path / "v.pt")]) == 2
    assert "CUDA is not available" in capsys.readouterr().err


def test_threads_are_capped_at_the_cores_present(capsys):
    cores = os.cpu_count() or 1
    args = build_parser().parse_args(["train", "vin", "--threads", str(cores + 1000)])
    assert args.threads == cores and "warning" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="CPU cores"):
        assert available_threads(cores + 1) == cores
    assert VINTrainConfig().threads == 1  # the shipped VINs' setting


# -- 5. silent cases refused at the door --------------------------------------------------------
def _free_map() -> np.ndarray:
    obstacles = np.zeros((8, 8), dtype=bool)
    obstacles[0], obstacles[-1], obstacles[:, 0], obstacles[:, -1] = True, True, True, True
    return obstacles


@pytest.mark.parametrize("cell", [(1.7, 1.2), "11", (True, 1), (1, 2, 3), np.array([1.0, 2.0])])
def test_cells_must_be_integers(cell):
    with pytest.raises(TypeError, match="pair of integers"):
        GridMap(_free_map(), cell, (5, 5))


def test_start_and_goal_must_differ():
    with pytest.raises(ValueError, match="must differ"):
        GridMap(_free_map(), (2, 2), (2, 2))
    with pytest.raises(ValueError, match="must differ"):
        MapDataset(_free_map()[None], np.array([[2, 2]]), np.array([[2, 2]]))


def test_env_refuses_float_obstacles_and_bool_actions():
    env = GridNavEnv(size=8)
    obs, _ = env.reset(seed=0)
    with pytest.raises(TypeError, match="pair of integers"):
        env.add_obstacles([[2.5, 3.5]])
    assert np.array_equal(env.add_obstacles([]), obs)  # nothing changed
    with pytest.raises(ValueError, match="action must be an int"):
        env.step(True)


def _save_arrays(path: Path, **arrays) -> Path:
    base = generate_maps(2, 8, seed=0)
    values = {"obstacles": base.obstacles, "starts": base.starts, "goals": base.goals,
              "metadata": np.array(json.dumps({"format_version": 1}))}
    values.update(arrays)
    with open(path, "wb") as fh:
        np.savez(fh, **values)
    return path


def test_dataset_load_validates_what_it_reads(tmp_path):
    base = generate_maps(2, 8, seed=0)
    half = base.obstacles.astype(np.float64) / 2
    twos = base.obstacles.astype(np.int64) * 2
    walled = base.obstacles.copy()
    g = base.goals[0]
    walled[0, g[0] - 1 : g[0] + 2, g[1] - 1 : g[1] + 2] = True
    walled[0, g[0], g[1]] = False
    cases = {
        "float": (dict(obstacles=half), r"must be bool \(or 0/1 integers\)"),
        "two": (dict(obstacles=twos), "only 0 and 1"),
        "unreachable": (dict(obstacles=walled), "cannot be reached"),
        "empty": (dict(obstacles=base.obstacles[:0], starts=base.starts[:0], goals=base.goals[:0]), "at least one"),
        "lengths": (dict(trajectory_lengths=np.array([3, 3]), trajectory_cells=np.zeros((5, 2), np.int64)),
                    "do not match"),
    }
    for name, (arrays, message) in cases.items():
        with pytest.raises((ValueError, TypeError), match=message):
            MapDataset.load(_save_arrays(tmp_path / f"{name}.npz", **arrays))
    noise = tmp_path / "noise.npz"
    noise.write_bytes(os.urandom(256))
    with pytest.raises(ValueError, match="not an .npz") as info:
        MapDataset.load(noise)
    assert "allow_pickle" not in str(info.value)
    with pytest.raises(ValueError, match="is a directory"):
        MapDataset.load(tmp_path)


def test_vin_predict_refuses_observations_that_are_not_gridnav_ones():
    policy = VINPolicy.pretrained(8)
    obs = _observations(8, 2).astype(np.float32)
    assert policy.predict(obs)[0].shape == (2,)
    nan, zero, two_agents = obs.copy(), obs.copy(), obs.copy()
    nan[0, 0, 3, 3] = np.nan
    zero[1] = 0
    free = np.argwhere((two_agents[0, 0] == 0) & (two_agents[0, 1] == 0) & (two_agents[0, 2] == 0))[0]
    two_agents[0, 2, free[0], free[1]] = 1
    for bad, message in ((nan, "only 0 and 1"), (zero, "exactly one goal"), (two_agents, "exactly one agent")):
        with pytest.raises(ValueError, match=message):
            policy.predict(bad)


def test_vin_load_refuses_other_sizes_nan_weights_and_bad_metadata(tmp_path):
    policy = VINPolicy.pretrained(8)
    blob = torch.load(shipped_path("ppo").parent / "vin_8x8.pt", weights_only=True)
    meta = json.loads(blob["metadata"])

    def variant(name, metadata=meta, state=blob["state_dict"]):
        path = tmp_path / name
        torch.save({"metadata": json.dumps(metadata) if not isinstance(metadata, str) else metadata,
                    "state_dict": state}, path)
        return path

    nan_state = {k: v.clone() for k, v in policy.vin.state_dict().items()}
    next(iter(nan_state.values())).view(-1)[0] = float("nan")
    cases = [
        (variant("size12.pt", {**meta, "size": 12}), "sizes"),
        (variant("nan.pt", state=nan_state), "non-finite"),
        (variant("nosize.pt", {k: v for k, v in meta.items() if k != "size"}), "size=None"),
        (variant("list.pt", [1, 2]), "not a mapping"),
    ]
    for path, message in cases:
        with pytest.raises(ValueError, match=message):
            VINPolicy.load(path)


@pytest.mark.parametrize("field, value", [("max_grad_norm", float("nan")), ("max_grad_norm", -1.0),
                                          ("ema_decay", 2.0), ("ema_decay", -1.0), ("seed", -1)])
def test_train_config_ranges(field, value):
    with pytest.raises(ValueError, match=field):
        VINTrainConfig(**{field: value}).validate()


def test_scorer_inputs_are_checked():
    obstacles = _free_map()
    path = [(1, 1), (2, 2), (3, 3)]
    assert vulnerability_scores(obstacles.astype(np.int64), path).shape == (8, 8)
    with pytest.raises(TypeError, match="bool or 0/1"):
        vulnerability_scores(obstacles.astype(np.float64), path)
    scores = vulnerability_scores(obstacles, path)
    with pytest.raises(ValueError, match="mask"):
        top_candidates(scores, 5, mask=np.ones((4, 4), dtype=bool))
    with pytest.raises(ValueError, match="2-D"):
        top_candidates(scores[None], 5)


def test_plan_budgets_must_be_ints_and_buffers_follow_the_steps_taken():
    policy = VINPolicy.pretrained(8)
    maps = generate_maps(2, 8, seed=0)
    with pytest.raises(ValueError, match="max_steps"):
        policy.plan(maps, max_steps=1.7)
    for planner in (policy, PredictPlanner(policy, size=8)):
        tracemalloc.start()
        trajectory, steps, reached = planner.plan_arrays(maps, max_steps=10**8)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert reached.all() and trajectory.shape == (2, steps.max() + 1, 2)
        assert peak < 50e6  # a budget-sized buffer would be 3.2 GB


# -- fuzz: the parser and the loaders never raise a traceback -------------------------------------
TOKENS = ["generate", "train", "vin", "ppo", "evaluate", "reproduce", "sweep", "robustness", "--size", "--n",
          "--seed", "--out", "--theta1", "--threads", "--test-maps", "--resume", "--max-grad-norm", "--device",
          "--maps", "--agents", "8", "16", "28", "-1", "0", "1e300", "nan", "", ".", "cuda", "/dev/full", "x,y"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(st.sampled_from(TOKENS), st.text(max_size=8)), max_size=8))
def test_fuzz_the_parser_exits_0_or_2(argv):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            build_parser().parse_args(argv)
        except SystemExit as exc:
            assert exc.code in (0, 2)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.one_of(st.binary(max_size=400), st.sampled_from([b"PK\x03\x04", b"PK\x05\x06" + bytes(18)])))
def test_fuzz_the_loaders_refuse_random_bytes_with_value_errors(blob, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "blob"
    path.write_bytes(blob)
    for load in (MapDataset.load, VINPolicy.load, load_vin_mat, lambda p: load_baseline_file("ppo", p)):
        with pytest.raises(ValueError):
            load(path)


def test_authors_mat_files_with_empty_or_numeric_trajectories_are_refused(tmp_path):


    images = np.ones((2, 64))
    for name, states in (("numeric", np.zeros((2, 2))), ("empty", np.empty((2, 1), dtype=object))):
        if name == "empty":
            states[0, 0], states[1, 0] = np.zeros((0, 2)), np.zeros((0, 2))
        path = tmp_path / f"{name}.mat"
        savemat(path, {"all_im_data": images, "all_states_xy": states})
        with pytest.raises(ValueError, match="trajector"):
            load_vin_mat(path)
