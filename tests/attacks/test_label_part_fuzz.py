"""Issue #43: crafted detector label parts are refused in one line, naming the file.

One part is labelled once (8x8, against the shipped VIN); each variant edits a copy of its directory: the part's
arrays (shapes, dtypes, values: every ``success_steps`` True, identity intact), its bytes (truncated, a flipped
byte, empty), its labelling record (missing, edited, without the part's entry), and, re-sealed as a writer
would, content the digest alone does not judge (other maps, labels of the wrong shape, huge declared arrays).
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import zipfile

import numpy as np
import pytest

from agents.policy import VINPolicy
from attacks.detector_training import LABEL_RECORD, RECORD_DIGEST_KEY, _record_digest, labelled_part
from attacks.settings import DetectorTrainConfig

PART = 150


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    directory = tmp_path_factory.mktemp("labels")
    victim = VINPolicy.pretrained(8)
    labelled_part(DetectorTrainConfig(size=8, labels=str(directory)), victim, PART, log=None)
    return directory, victim


def _reseal(path) -> None:
    record_path = path.parent / LABEL_RECORD
    parts = json.loads(record_path.read_text())["parts"]
    parts[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
    record = {"parts": parts}
    record_path.write_text(json.dumps({**record, RECORD_DIGEST_KEY: _record_digest(record)}))


def _arrays(path) -> tuple[dict[str, np.ndarray], str]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files if k != "identity"}, str(f["identity"])


def _edit_arrays(change):
    def edit(path):
        data, identity = _arrays(path)
        data.update(change(data))
        identity = data.pop("__identity__", identity)
        data = {k: v for k, v in data.items() if v is not None}
        np.savez_compressed(path, identity=identity, **data)
    return edit


def _huge_member(path):
    data, identity = _arrays(path)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in {**data, "identity": np.array(identity)}.items():
            buffer = io.BytesIO()
            if key == "success_cost":
                np.lib.format.write_array_header_1_0(buffer, {"descr": "|b1", "fortran_order": False,
                                                              "shape": (10**9, 28, 28)})
                buffer.write(b"\x00" * 64)
            else:
                np.lib.format.write_array(buffer, value, allow_pickle=False)
            zf.writestr(f"{key}.npy", buffer.getvalue())


def _flip(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _record(edit):
    def change(path):
        record_path = path.parent / LABEL_RECORD
        edit(record_path)
    return change


def _drop_entry(record_path):
    record = json.loads(record_path.read_text())
    record["parts"] = {}
    body = {"parts": {}}
    record_path.write_text(json.dumps({**body, RECORD_DIGEST_KEY: _record_digest(body)}))


# name: (edit of the part file, re-seal afterwards)
VARIANTS = {
    "all_steps_true": (_edit_arrays(lambda d: {"success_steps": np.ones_like(d["success_steps"])}), False),
    "all_cost_true": (_edit_arrays(lambda d: {"success_cost": np.ones_like(d["success_cost"])}), False),
    "step_increase_inflated": (_edit_arrays(lambda d: {"step_increase": d["step_increase"] + 10}), False),
    "labels_int": (_edit_arrays(lambda d: {"success_steps": d["success_steps"].astype(np.int64)}), False),
    "paths_shifted": (_edit_arrays(lambda d: {"paths": d["paths"][::-1].copy()}), False),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[:200]), False),
    "flipped_byte": (_flip, False),
    "empty": (lambda p: p.write_bytes(b""), False),
    "not_a_zip": (lambda p: p.write_bytes(b"not a zip at all"), False),
    "record_missing": (_record(lambda r: r.unlink()), False),
    "record_edited": (_record(lambda r: r.write_text(r.read_text().replace("a", "b", 1))), False),
    "record_not_json": (_record(lambda r: r.write_text("{")), False),
    "record_a_list": (_record(lambda r: r.write_text("[]")), False),
    "record_without_the_part": (_record(_drop_entry), False),
    # Re-sealed: past the digest, the content checks still hold.
    "sealed_other_maps": (_edit_arrays(lambda d: {"goals": d["goals"][::-1].copy()}), True),
    "sealed_label_shape": (_edit_arrays(lambda d: {"success_steps": d["success_steps"][:, :4]}), True),
    "sealed_label_dtype": (_edit_arrays(lambda d: {"success_cost": d["success_cost"].astype(np.int64)}), True),
    "sealed_increase_shape": (_edit_arrays(lambda d: {"step_increase": d["step_increase"][:10]}), True),
    "sealed_paths_off_grid": (_edit_arrays(lambda d: {"paths": d["paths"] + 8}), True),
    "sealed_paths_2d": (_edit_arrays(lambda d: {"paths": d["paths"][..., 0]}), True),
    "sealed_paths_float": (_edit_arrays(lambda d: {"paths": d["paths"].astype(np.float32)}), True),
    "sealed_missing_array": (_edit_arrays(lambda d: {"paths": None}), True),
    "sealed_identity_other_victim": (_edit_arrays(lambda d: {"__identity__": json.dumps({"victim": "x"})}), True),
    "sealed_identity_a_list": (_edit_arrays(lambda d: {"__identity__": "[1]"}), True),
    "sealed_identity_not_json": (_edit_arrays(lambda d: {"__identity__": "{"}), True),
    "sealed_huge_declared": (_huge_member, True),
    "sealed_truncated": (lambda p: p.write_bytes(p.read_bytes()[:300]), True),
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_a_crafted_label_part_is_refused_in_one_line(labelled, tmp_path, variant):
    source, victim = labelled
    directory = tmp_path / "labels"
    shutil.copytree(source, directory)
    path = directory / f"part{PART:03d}.npz"
    edit, reseal = VARIANTS[variant]
    edit(path)
    if reseal:
        _reseal(path)
    with pytest.raises(ValueError) as info:
        labelled_part(DetectorTrainConfig(size=8, labels=str(directory)), victim, PART, log=None)
    line = str(info.value)
    assert "\n" not in line and line.startswith("labels: "), line
    assert path.name in line or LABEL_RECORD in line, line


def test_the_untouched_part_reads_back(labelled, tmp_path):
    source, victim = labelled
    directory = tmp_path / "labels"
    shutil.copytree(source, directory)
    data = labelled_part(DetectorTrainConfig(size=8, labels=str(directory)), victim, PART, log=None)
    assert data["success_steps"].shape == (1000, 8, 8) and not data["success_steps"].all()
