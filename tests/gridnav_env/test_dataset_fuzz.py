"""Issue #43: crafted map datasets (.npz) are refused in one line, before anything large is inflated.

A few dozen variants of a valid dataset with expert paths: inconsistent shapes, wrong dtypes, paths through
walls, declared shapes far beyond the file, members that do not belong. Each must raise a one-line ValueError
naming the file; nothing may crash or allocate the declared size.
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

from gridnav_env.datasets import MapDataset, generate_maps
from gridnav_env.rollouts import shortest_path

N, SIZE = 12, 8


@pytest.fixture(scope="module")
def base() -> dict[str, np.ndarray]:
    maps = generate_maps(N, SIZE, seed=5)
    paths = [np.asarray(shortest_path(maps[i]), dtype=np.int64) for i in range(N)]
    lengths = np.array([len(p) for p in paths], dtype=np.int64)
    return {"obstacles": maps.obstacles, "starts": maps.starts, "goals": maps.goals,
            "metadata": np.array(json.dumps({"format_version": 1, "source": "test"})),
            "trajectory_lengths": lengths, "trajectory_cells": np.concatenate(paths)}


def _write(path, arrays: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _raw_member(path, arrays: dict[str, np.ndarray], name: str, header: dict, payload: bytes) -> None:
    """An .npz with ``arrays`` and a member ``name`` whose .npy header is ``header`` over ``payload``."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            if key == name:
                continue
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
            zf.writestr(f"{key}.npy", buffer.getvalue())
        buffer = io.BytesIO()
        np.lib.format.write_array_header_1_0(buffer, header)
        zf.writestr(f"{name}.npy", buffer.getvalue() + payload)


def _through_a_wall(b):
    """Map 0's path moved onto an obstacle cell next to it, keeping start, goal and adjacency where possible."""
    cells = b["trajectory_cells"].copy()
    obstacles = b["obstacles"]
    length = int(b["trajectory_lengths"][0])
    for k in range(1, length - 1):
        r, c = cells[k]
        for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1)):
            if obstacles[0, r + dr, c + dc] and max(abs(cells[k - 1] - (r + dr, c + dc))) <= 1 \
                    and max(abs(cells[k + 1] - (r + dr, c + dc))) <= 1:
                cells[k] = (r + dr, c + dc)
                return {"trajectory_cells": cells}
    cells[1] = (0, 0)  # no such neighbour: the border corner (an obstacle, and not adjacent)
    return {"trajectory_cells": cells}


VARIANTS = {
    "starts_short": lambda b: {"starts": b["starts"][:-1]},
    "goals_3_columns": lambda b: {"goals": np.zeros((N, 3), np.int64)},
    "starts_float": lambda b: {"starts": b["starts"].astype(np.float64)},
    "goals_bool": lambda b: {"goals": b["goals"].astype(bool)},
    "obstacles_2d": lambda b: {"obstacles": b["obstacles"][0]},
    "obstacles_float": lambda b: {"obstacles": b["obstacles"].astype(np.float32)},
    "obstacles_values_2": lambda b: {"obstacles": b["obstacles"].astype(np.int8) * 2},
    "obstacles_no_border": lambda b: {"obstacles": np.zeros_like(b["obstacles"])},
    "start_outside": lambda b: {"starts": b["starts"] + SIZE},
    "start_negative": lambda b: {"starts": -b["starts"]},
    "start_equals_goal": lambda b: {"starts": b["goals"]},
    "metadata_not_json": lambda b: {"metadata": np.array("{not json")},
    "metadata_list": lambda b: {"metadata": np.array("[1, 2]")},
    "metadata_2d": lambda b: {"metadata": np.array([["a"]])},
    "metadata_bytes": lambda b: {"metadata": np.frombuffer(b"{}", dtype=np.uint8)},
    "metadata_version_2": lambda b: {"metadata": np.array(json.dumps({"format_version": 2}))},
    "lengths_sum_off": lambda b: {"trajectory_lengths": b["trajectory_lengths"] + 1},
    "lengths_zero": lambda b: {"trajectory_lengths": np.zeros(N, np.int64),
                               "trajectory_cells": np.zeros((0, 2), np.int64)},
    "lengths_short": lambda b: {"trajectory_lengths": b["trajectory_lengths"][:-1]},
    "lengths_float": lambda b: {"trajectory_lengths": b["trajectory_lengths"].astype(np.float64)},
    "cells_3_columns": lambda b: {"trajectory_cells": np.zeros((len(b["trajectory_cells"]), 3), np.int64)},
    "cells_float": lambda b: {"trajectory_cells": b["trajectory_cells"].astype(np.float32)},
    "cells_too_many": lambda b: {"trajectory_cells": np.zeros((N * SIZE * SIZE + 1, 2), np.int64)},
    "cells_outside": lambda b: {"trajectory_cells": b["trajectory_cells"] + SIZE},
    "path_reversed": lambda b: {"trajectory_cells": b["trajectory_cells"][::-1].copy()},
    "path_through_wall": _through_a_wall,
    "path_jumps": lambda b: {"trajectory_cells": np.concatenate(
        [b["trajectory_cells"][:1], b["trajectory_cells"][2:], b["trajectory_cells"][:1]])},
    "path_stays": lambda b: {"trajectory_lengths": np.concatenate([[b["trajectory_lengths"][0] + 1],
                                                                   b["trajectory_lengths"][1:]]),
                             "trajectory_cells": np.concatenate([b["trajectory_cells"][:1],
                                                                 b["trajectory_cells"]])},
    "lengths_without_cells": lambda b: {"trajectory_cells": None},
    "missing_goals": lambda b: {"goals": None},
    "extra_member": lambda b: {"payload": np.zeros(3)},
    "no_maps": lambda b: {"obstacles": b["obstacles"][:0], "starts": b["starts"][:0], "goals": b["goals"][:0],
                          "trajectory_lengths": b["trajectory_lengths"][:0],
                          "trajectory_cells": np.zeros((0, 2), np.int64)},
}


def _assert_one_line_refusal(path, match: str | None = None) -> str:
    with pytest.raises(ValueError) as info:
        MapDataset.load(path)
    line = str(info.value)
    assert "\n" not in line and path.name in line, line
    if match:
        assert match in line, line
    return line


def test_the_base_dataset_loads(base, tmp_path):
    path = tmp_path / "ok.npz"
    _write(path, base)
    maps = MapDataset.load(path)
    assert len(maps) == N and len(maps.trajectories) == N


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_a_crafted_dataset_is_refused_in_one_line(base, tmp_path, variant):
    arrays = dict(base)
    for key, value in VARIANTS[variant](base).items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    path = tmp_path / f"{variant}.npz"
    _write(path, arrays)
    _assert_one_line_refusal(path)


def test_an_expert_path_through_an_obstacle_is_refused(tmp_path):
    """The labels of ``gridnav evaluate vin --maps``: a path that walks through a wall is no expert's."""
    obstacles = np.zeros((1, SIZE, SIZE), dtype=bool)
    obstacles[0, [0, -1]] = obstacles[0, :, [0, -1]] = True
    obstacles[0, 3, 3] = True
    cells = np.array([(3, 1), (3, 2), (3, 3), (3, 4), (3, 5)], dtype=np.int64)
    arrays = {"obstacles": obstacles, "starts": cells[:1], "goals": cells[-1:],
              "metadata": np.array(json.dumps({"format_version": 1})),
              "trajectory_lengths": np.array([5]), "trajectory_cells": cells}
    path = tmp_path / "wall.npz"
    _write(path, arrays)
    _assert_one_line_refusal(path, "obstacle")
    with pytest.raises(ValueError, match="obstacle"):
        MapDataset(obstacles, cells[:1], cells[-1:], trajectories=[cells])


@pytest.mark.parametrize("name, header", [
    ("obstacles", {"descr": "|b1", "fortran_order": False, "shape": (10**6, 28, 28)}),
    ("obstacles", {"descr": "|b1", "fortran_order": False, "shape": (2**40, 8, 8)}),
    ("starts", {"descr": "<i8", "fortran_order": False, "shape": (10**7, 2)}),
    ("trajectory_cells", {"descr": "<i8", "fortran_order": False, "shape": (2**28, 2)}),
    ("trajectory_lengths", {"descr": "<i8", "fortran_order": False, "shape": (-1,)}),
    ("goals", {"descr": "|O", "fortran_order": False, "shape": (N, 2)}),
    ("metadata", {"descr": "<U100000000", "fortran_order": False, "shape": ()}),
])
def test_a_huge_declared_shape_is_refused_from_its_header(base, tmp_path, name, header):
    """The header declares far more than the member holds (or than the map count allows): refused before numpy
    allocates the array."""
    path = tmp_path / "huge.npz"
    try:
        _raw_member(path, base, name, header, b"\x00" * 64)
    except ValueError:  # numpy refuses to write such a header (a negative dimension): nothing to test
        pytest.skip("numpy cannot write this header")
    _assert_one_line_refusal(path)


def test_a_consistent_but_wrong_shape_is_refused_before_it_is_inflated(base, tmp_path):
    """trajectory_cells of more rows than N maps of H*W cells can hold, declared honestly: refused by shape."""
    arrays = dict(base)
    arrays["trajectory_cells"] = np.zeros((N * SIZE * SIZE * 4, 2), np.int64)
    path = tmp_path / "cells.npz"
    _write(path, arrays)
    line = _assert_one_line_refusal(path, "trajectory_cells")
    assert "declares shape" in line


def test_a_damaged_member_header_is_refused(base, tmp_path):
    path = tmp_path / "header.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for key in base:
            zf.writestr(f"{key}.npy", b"\x93NUMPY\x09\x00garbage")
    _assert_one_line_refusal(path, "header")
