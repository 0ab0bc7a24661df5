"""Writing outputs (issue 43): links are refused, suffixes and the kind of an existing file are checked, a fresh
run removes only what its journal lists, and no output file lands in a device directory."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli

from agents.policy import save_torch_file
from gridnav.run.parallel import npz_bytes
from gridnav.run.study import Study
from gridnav_env.datasets import generate_maps
from gridnav_env.storage import (
    UnsafeOutputError,
    atomic_path,
    check_output_dir,
    check_output_file,
    lock_path_for,
    output_lock,
    write_json_atomic,
    write_text_atomic,
)

#: ``main(argv)``'s exit status and its stderr, which must hold no traceback.
_cli = run_cli


def _one_line_error(err: str) -> str:
    lines = [line for line in err.splitlines() if "error" in line]
    assert len(lines) == 1, err
    return lines[0]


def _link(tmp_path: Path, name: str, content: bytes) -> tuple[Path, Path]:
    target = tmp_path / f"real{Path(name).suffix}"
    target.write_bytes(content)
    link = tmp_path / name
    link.symlink_to(target)
    return link, target


# -- symbolic links --------------------------------------------------------------------------------------------
def test_a_json_writer_refuses_a_link_to_a_file(tmp_path, capsys):
    link, target = _link(tmp_path, "LINK.json", b'{"mine": 1}\n')
    code, err = _cli(["sweep", "--size", "8", "--maps", "5", "--out", str(link), "--quiet"], capsys)
    line = _one_line_error(err)
    assert code == 2 and "symbolic link" in line and "LINK.json" in line
    assert target.read_bytes() == b'{"mine": 1}\n' and link.is_symlink()
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        write_json_atomic(link, {"x": 1})
    assert target.read_bytes() == b'{"mine": 1}\n'


def test_generate_refuses_a_link_to_a_file(tmp_path, capsys):
    link, target = _link(tmp_path, "LINK.npz", b"precious")
    code, err = _cli(["generate", "--size", "8", "--n", "5", "--out", str(link), "--quiet"], capsys)
    assert code == 2 and "symbolic link" in _one_line_error(err) and "LINK.npz" in err
    assert target.read_bytes() == b"precious"
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        generate_maps(2, 8, seed=0).save(link)
    assert target.read_bytes() == b"precious"


def test_a_pt_writer_refuses_a_link_to_a_file(tmp_path, capsys):
    link, target = _link(tmp_path, "LINK.pt", b"precious")
    code, err = _cli(["train", "vin", "--size", "8", "--maps", "4", "--epochs", "1", "--out", str(link),
                      "--quiet"], capsys)
    assert code == 2 and "symbolic link" in _one_line_error(err) and "LINK.pt" in err
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        save_torch_file({"x": torch.zeros(1)}, link, "checkpoint")
    assert target.read_bytes() == b"precious" and link.is_symlink()


def test_an_output_directory_that_is_a_link_is_refused(tmp_path, capsys):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "results"
    link.symlink_to(real)
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        check_output_dir(link, "--out")
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        check_output_dir(f"{link}/", "--out")
    code, err = _cli(["reproduce", "--size", "8", "--out", str(link), "--quiet"], capsys)
    assert code == 2 and "symbolic link" in _one_line_error(err)
    assert list(real.iterdir()) == []


def test_a_study_refuses_a_link_among_the_files_it_writes(tmp_path):
    elsewhere = tmp_path / "elsewhere.json"
    elsewhere.write_text('{"mine": 1}')
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").symlink_to(elsewhere)
    study = Study("test", ("results.json",))
    with pytest.raises(UnsafeOutputError, match="results.json.*symbolic link"):
        study.check_outputs(out)
    (out / "results.json").unlink()
    (tmp_path / "shards").mkdir()
    (out / "shards").symlink_to(tmp_path / "shards")
    with pytest.raises(UnsafeOutputError, match="shards.*symbolic link"):
        study.check_outputs(out)
    assert elsewhere.read_text() == '{"mine": 1}'


def test_a_directory_link_inside_a_locked_output_is_not_written_through(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "stage").symlink_to(tmp_path / "elsewhere")
    with output_lock(tmp_path / "out", is_dir=True):
        with pytest.raises(UnsafeOutputError, match="symbolic link"):
            write_text_atomic(tmp_path / "out" / "stage" / "x.csv", "a\n")
    assert list((tmp_path / "elsewhere").iterdir()) == []


def test_a_lock_file_that_is_a_link_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    lock_path_for(tmp_path / "s.json", is_dir=False).symlink_to(victim)
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        with output_lock(tmp_path / "s.json", is_dir=False):
            pass
    assert victim.read_text() == "mine"


# -- suffixes --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, suffix", [
    (["generate", "--size", "8", "--n", "5", "--out", "{d}/maps.pt", "--quiet"], ".npz"),
    (["sweep", "--size", "8", "--maps", "5", "--out", "{d}/sweep.csv", "--quiet"], ".json"),
    (["train", "vin", "--size", "8", "--out", "{d}/vin.npz", "--quiet"], ".pt"),
    (["train", "detector", "--size", "8", "--out", "{d}/detector.zip", "--quiet"], ".pt"),
])
def test_a_wrong_suffix_is_refused_naming_the_file_and_the_suffix(argv, suffix, tmp_path, capsys):
    argv = [a.format(d=tmp_path) for a in argv]
    code, err = _cli(argv, capsys)
    line = _one_line_error(err)
    assert code == 2 and f"must end in {suffix}" in line and argv[argv.index("--out") + 1] in line
    assert list(tmp_path.iterdir()) == []


def test_check_output_file_names_every_allowed_suffix(tmp_path):
    with pytest.raises(UnsafeOutputError, match=r"x.txt' must end in \.pt or \.zip"):
        check_output_file(tmp_path / "x.txt", "--out", suffixes=(".pt", ".zip"))
    assert check_output_file(tmp_path / "x.zip", "--out", suffixes=(".pt", ".zip")) == tmp_path / "x.zip"


# -- existing files: only gridnav's own kind is replaced --------------------------------------------------------
def test_generate_refuses_to_replace_a_checkpoint_or_a_foreign_npz(tmp_path, capsys):
    checkpoint = tmp_path / "model.npz"
    save_torch_file({"x": torch.zeros(1)}, tmp_path / "model.pt")
    os.replace(tmp_path / "model.pt", checkpoint)  # a checkpoint under a dataset's name
    foreign = tmp_path / "arrays.npz"
    np.savez(foreign, x=np.arange(3))  # an npz, but not a gridnav dataset
    for path in (checkpoint, foreign):
        before = path.read_bytes()
        code, err = _cli(["generate", "--size", "8", "--n", "5", "--out", str(path), "--quiet"], capsys)
        line = _one_line_error(err)
        assert code == 2 and "exists and is not a gridnav map dataset file" in line and path.name in line
        assert "remove it or choose another --out" in line and path.read_bytes() == before


def test_generate_replaces_its_own_dataset(tmp_path, capsys):
    out = tmp_path / "maps.npz"
    assert _cli(["generate", "--size", "8", "--n", "3", "--out", str(out), "--quiet"], capsys)[0] == 0
    assert _cli(["generate", "--size", "8", "--n", "5", "--seed", "1", "--out", str(out), "--quiet"], capsys)[0] == 0
    fresh = tmp_path / "fresh.npz"
    assert _cli(["generate", "--size", "8", "--n", "5", "--seed", "1", "--out", str(fresh), "--quiet"], capsys)[0] == 0
    assert out.read_bytes() == fresh.read_bytes()  # the same bytes as a run into a new file


def test_sweep_refuses_a_json_file_that_is_not_an_object(tmp_path, capsys):
    out = tmp_path / "list.json"
    out.write_text("[1, 2, 3]\n")
    code, err = _cli(["sweep", "--size", "8", "--maps", "5", "--out", str(out), "--quiet"], capsys)
    assert code == 2 and "exists and is not a gridnav JSON file" in _one_line_error(err)
    assert out.read_text() == "[1, 2, 3]\n"


def test_train_vin_refuses_to_replace_a_file_that_is_not_a_torch_file(tmp_path, capsys):
    out = tmp_path / "vin.pt"
    out.write_bytes(b"not a checkpoint")
    code, err = _cli(["train", "vin", "--size", "8", "--maps", "4", "--epochs", "1", "--out", str(out), "--quiet"],
                     capsys)
    assert code == 2 and "exists and is not a gridnav torch file" in _one_line_error(err)
    assert out.read_bytes() == b"not a checkpoint"


@pytest.mark.parametrize("name, own, foreign", [
    ("a.json", b'{"a": 1}', b"[1]"),
    ("a.csv", b"x,y\n1,2\n", b"\x00\x01\x02"),
    ("a.png", b"\x89PNG\r\n\x1a\nrest", b"GIF89a"),
    ("a.npz", npz_bytes({"x": np.arange(2)}), b"PK\x03\x04 not a zip"),
])
def test_each_kind_replaces_its_own_files_and_refuses_others(name, own, foreign, tmp_path):
    path = tmp_path / name
    path.write_bytes(own)
    with atomic_path(path) as tmp:
        tmp.write_bytes(own)
    path.write_bytes(foreign)
    with pytest.raises(UnsafeOutputError, match="exists and is not a gridnav"):
        with atomic_path(path) as tmp:
            tmp.write_bytes(own)
    assert path.read_bytes() == foreign
    path.write_bytes(b"")  # an empty file holds nothing to lose
    with atomic_path(path) as tmp:
        tmp.write_bytes(own)
    assert path.read_bytes() == own


def test_the_torch_and_sb3_kinds_look_inside_the_zip(tmp_path):
    pt = tmp_path / "m.pt"
    save_torch_file({"x": torch.zeros(1)}, pt)
    save_torch_file({"x": torch.ones(1)}, pt)  # a torch file: replaced
    with zipfile.ZipFile(tmp_path / "other.pt", "w") as zf:
        zf.writestr("readme.txt", "a zip, not a torch file")
    with pytest.raises(UnsafeOutputError, match="not a gridnav torch file"):
        check_output_file(tmp_path / "other.pt", "--out")
    with pytest.raises(UnsafeOutputError, match="not a gridnav SB3 model file"):
        check_output_file(pt.rename(tmp_path / "m.zip"), "--out", suffixes=(".zip",))


# -- a fresh run removes only what its journal lists ------------------------------------------------------------
def test_a_fresh_study_run_removes_the_files_its_journal_lists_and_nothing_else(tmp_path):
    study = Study("test", ("results.json", "table.csv"))
    with study.open(tmp_path, {"x": 1}, resume=False):
        write_json_atomic(tmp_path / "results.json", {"n": 1})
        write_text_atomic(tmp_path / "shards" / "s" / "000000-000010.npz", "x")
    journal = json.loads(lock_path_for(tmp_path, is_dir=True).read_text())
    assert sorted(journal["written"]) == ["results.json", "shards/s/000000-000010.npz"]
    assert journal["temporaries"] == []
    mine = tmp_path / "table.csv"
    mine.write_text("the user's\n")
    with study.open(tmp_path, {"x": 2}, resume=False):
        assert not (tmp_path / "results.json").exists() and not (tmp_path / "shards").exists()
        assert mine.read_text() == "the user's\n"


def test_normal_writes_leave_only_the_file(tmp_path):
    write_text_atomic(tmp_path / "a.txt", "hello")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert (tmp_path / "a.txt").read_text() == "hello"


# -- device directories ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", ["/dev/sweep.json", "/dev/shm/x/sweep.json", "/proc/sweep.json", "/sys/x.json"])
def test_an_output_file_in_a_device_directory_is_refused(path):
    with pytest.raises(UnsafeOutputError, match="lies in /dev, /proc, /sys"):
        check_output_file(path, "--out")


def test_sweep_into_dev_is_refused_in_one_line(capsys):
    code, err = _cli(["sweep", "--size", "8", "--maps", "5", "--out", "/dev/sweep.json", "--quiet"], capsys)
    assert code == 2 and "/dev/sweep.json" in _one_line_error(err) and not os.path.exists("/dev/sweep.json")


def test_an_output_file_beside_a_device_node_is_refused(tmp_path):
    import stat

    try:
        os.mknod(tmp_path / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here: {exc}")
    with pytest.raises(UnsafeOutputError, match="holds 'null', a character device"):
        check_output_file(tmp_path / "out.json", "--out")


def test_a_fifo_beside_an_output_file_is_no_reason_to_refuse_it(tmp_path):
    os.mkfifo(tmp_path / "pipe")  # /tmp often holds sockets and pipes of other programs
    write_text_atomic(tmp_path / "out.txt", "x")
    assert (tmp_path / "out.txt").read_text() == "x"
