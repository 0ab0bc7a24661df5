"""``MapDataset``: indexing, validation, ``.npz`` files and the authors' ``.mat`` files."""

from __future__ import annotations

import json
import os
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.io import savemat

from gridnav_env import GridMap, MapDataset, generate_maps, load_vin_mat, vin_author_test_set
from gridnav_env.datasets import FORMAT_VERSION
from gridnav_env.rollouts import shortest_path


def author_mat(size: int = 8) -> Path:
    return Path(str(resources.files("gridnav_env") / "data" / f"gridworld_{size}_test.mat"))


def assert_same(a: MapDataset, b: MapDataset) -> None:
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)
    assert a.obstacles.dtype == b.obstacles.dtype == bool
    assert a.starts.dtype == b.starts.dtype == np.int64
    assert a.metadata == b.metadata
    if a.trajectories is None:
        assert b.trajectories is None
    else:
        assert b.trajectories is not None and len(a.trajectories) == len(b.trajectories)
        for ta, tb in zip(a.trajectories, b.trajectories):
            np.testing.assert_array_equal(ta, tb)
            assert tb.dtype == np.int64 and tb.shape == ta.shape


def listing(path: Path) -> list[str]:
    return sorted(os.listdir(path))


# -- in memory -----------------------------------------------------------------


def test_indexing_and_sequence_protocol():
    data = generate_maps(10, size=8, seed=0)
    assert len(data) == 10 and data.size == 8
    m = data[3]
    assert isinstance(m, GridMap)
    assert m.start == tuple(data.starts[3]) and m.goal == tuple(data.goals[3])
    assert data[-1] == data[9]
    with pytest.raises(IndexError):
        data[10]
    sub = data[2:5]
    assert isinstance(sub, MapDataset) and len(sub) == 3 and sub[0] == data[2]
    picked = data[np.array([7, 1])]
    assert picked[0] == data[7] and picked[1] == data[1]
    assert list(data)[4] == data[4]
    assert "10 maps of 8x8" in repr(data)


def test_from_maps_round_trip():
    data = generate_maps(5, size=8, seed=1)
    again = MapDataset.from_maps(list(data), metadata={"x": 1})
    np.testing.assert_array_equal(again.obstacles, data.obstacles)
    assert again.metadata == {"x": 1}
    with pytest.raises(ValueError):
        MapDataset.from_maps([])
    mixed = [data[0], generate_maps(1, size=16)[0]]
    with pytest.raises(ValueError):
        MapDataset.from_maps(mixed)


def test_constructor_validation():
    good = generate_maps(3, size=8, seed=2)
    o, s, g = good.obstacles, good.starts, good.goals
    with pytest.raises(ValueError):
        MapDataset(o[0], s, g)  # 2-D obstacles
    with pytest.raises(ValueError):
        MapDataset(o, s[:2], g)
    with pytest.raises(TypeError):
        MapDataset(o, s.astype(float), g)
    with pytest.raises(ValueError):
        MapDataset(o, s, g, trajectories=[np.zeros((1, 2))])
    holed = o.copy()
    holed[2, 0, 3] = False
    with pytest.raises(ValueError, match="border"):
        MapDataset(holed, s, g)
    outside = s.copy()
    outside[1] = (8, 2)
    with pytest.raises(ValueError, match="outside"):
        MapDataset(o, outside, g)
    on_wall = g.copy()
    on_wall[2] = (0, 0)
    with pytest.raises(ValueError, match="obstacle"):
        MapDataset(o, s, on_wall)


def test_author_test_sets_load():
    for size in (8, 16, 28):
        data = vin_author_test_set(size)
        assert len(data) == 1000 and data.size == size
        assert data.metadata["source"] == "vin-author" and data.metadata["size"] == size
        assert data.trajectories is not None
        for i in (0, 500, 999):
            t = data.trajectories[i]
            assert tuple(t[0]) == tuple(data.starts[i]) and tuple(t[-1]) == tuple(data.goals[i])
    with pytest.raises(ValueError):
        vin_author_test_set(10)


# -- files ---------------------------------------------------------------------


def test_save_load_round_trip(tmp_path):
    data = generate_maps(25, size=8, seed=4)
    path = tmp_path / "maps.npz"
    data.save(path)
    loaded = MapDataset.load(path)
    assert_same(data, loaded)
    assert "format_version" not in loaded.metadata
    assert loaded.metadata["generator"]["size"] == 8


def test_round_trip_keeps_author_trajectories(tmp_path):
    data = load_vin_mat(author_mat(8))[:40]
    path = tmp_path / "author.npz"
    data.save(path)
    loaded = MapDataset.load(path)
    assert_same(data, loaded)


def test_an_empty_dataset_saves_but_does_not_load(tmp_path):
    """A file of zero maps is no dataset to train or attack on: the loader refuses it by name."""
    for trajectories in (None, []):
        data = MapDataset(np.ones((0, 5, 5), bool), np.zeros((0, 2), int), np.zeros((0, 2), int),
                          trajectories=trajectories)
        data.save(tmp_path / "empty.npz")
        with pytest.raises(ValueError, match="at least one"):
            MapDataset.load(tmp_path / "empty.npz")


def test_file_holds_format_version_and_metadata(tmp_path):
    data = generate_maps(3, size=8, seed=4)
    data.metadata["note"] = "hello"
    data.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz", allow_pickle=False) as raw:
        assert {"obstacles", "starts", "goals", "metadata"} <= set(raw.files)
        meta = json.loads(str(raw["metadata"]))
    assert meta["format_version"] == FORMAT_VERSION
    assert meta["note"] == "hello" and meta["seed"] == 4


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path, monkeypatch):
    data = generate_maps(3, size=8, seed=0)
    target = tmp_path / "sub" / "maps.npz"
    data.save(target)  # creates the folder
    assert listing(target.parent) == ["maps.npz"]
    before = target.read_bytes()
    # A failing write leaves the old file untouched and no temporary behind.
    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(RuntimeError):
        generate_maps(4, size=8, seed=1).save(target)
    assert listing(target.parent) == ["maps.npz"]
    assert target.read_bytes() == before
    monkeypatch.undo()
    # Overwriting works and keeps a single file; a suffix-less name gets no suffix added.
    generate_maps(4, size=8, seed=1).save(target)
    assert len(MapDataset.load(target)) == 4
    data.save(tmp_path / "sub" / "plain")
    assert listing(target.parent) == ["maps.npz", "plain"]


def test_load_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        MapDataset.load(tmp_path / "nope.npz")
    with pytest.raises(FileNotFoundError):
        load_vin_mat(tmp_path / "nope.mat")


def _good_file(tmp_path: Path) -> Path:
    path = tmp_path / "good.npz"
    load_vin_mat(author_mat(8))[:20].save(path)
    return path


@pytest.mark.parametrize("damage", ["truncate-half", "truncate-tail", "flip-middle", "empty"])
def test_damaged_file_raises_value_error(tmp_path, damage):
    raw = _good_file(tmp_path).read_bytes()
    if damage == "truncate-half":
        raw = raw[: len(raw) // 2]
    elif damage == "truncate-tail":
        raw = raw[:-10]
    elif damage == "flip-middle":
        mid = len(raw) // 2
        raw = raw[:mid] + bytes(b ^ 0xFF for b in raw[mid : mid + 64]) + raw[mid + 64 :]
    else:
        raw = b""
    bad = tmp_path / "bad.npz"
    bad.write_bytes(raw)
    with pytest.raises(ValueError):
        MapDataset.load(bad)


def test_random_bytes_raise_value_error(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(5):
        bad = tmp_path / f"rand{i}.npz"
        bad.write_bytes(rng.bytes(int(rng.integers(1, 4000))))
        with pytest.raises(ValueError):
            MapDataset.load(bad)
    # a pickle is refused, never executed
    bad = tmp_path / "pickle.npz"
    with open(bad, "wb") as fh:
        np.save(fh, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError):
        MapDataset.load(bad)


def _write_npz(path: Path, **arrays) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _arrays(meta: object = None) -> dict:
    data = generate_maps(2, size=8, seed=0)
    meta = {"format_version": FORMAT_VERSION} if meta is None else meta
    return {
        "obstacles": data.obstacles, "starts": data.starts, "goals": data.goals,
        "metadata": np.array(meta if isinstance(meta, str) else json.dumps(meta)),
    }


def test_wrong_format_version(tmp_path):
    for version in (FORMAT_VERSION + 1, 0, "1", None):
        meta = {"format_version": version} if version is not None else {}
        path = _write_npz(tmp_path / "v.npz", **_arrays(meta))
        with pytest.raises(ValueError, match="format_version"):
            MapDataset.load(path)
    # the right version loads
    assert len(MapDataset.load(_write_npz(tmp_path / "ok.npz", **_arrays()))) == 2


@pytest.mark.parametrize("missing", ["obstacles", "starts", "goals", "metadata"])
def test_missing_arrays(tmp_path, missing):
    arrays = _arrays()
    del arrays[missing]
    path = _write_npz(tmp_path / "m.npz", **arrays)
    with pytest.raises(ValueError, match="missing"):
        MapDataset.load(path)


@pytest.mark.parametrize("meta", ["{not json", "[1, 2]", "5", '"text"'])
def test_damaged_metadata(tmp_path, meta):
    path = _write_npz(tmp_path / "m.npz", **_arrays(meta))
    with pytest.raises(ValueError, match="metadata"):
        MapDataset.load(path)


def test_trajectory_lengths_without_cells(tmp_path):
    arrays = _arrays()
    arrays["trajectory_lengths"] = np.array([1, 1])
    path = _write_npz(tmp_path / "m.npz", **arrays)
    with pytest.raises(ValueError):
        MapDataset.load(path)


def test_invalid_maps_in_file(tmp_path):
    arrays = _arrays()
    arrays["starts"] = np.array([[0, 0], [1, 1]])  # on the border
    with pytest.raises(ValueError):
        MapDataset.load(_write_npz(tmp_path / "m.npz", **arrays))


# -- the authors' .mat -----------------------------------------------------------


@pytest.mark.parametrize("damage", ["truncate", "flip", "random", "empty"])
def test_load_vin_mat_corrupted(tmp_path, damage):
    raw = author_mat(8).read_bytes()
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "flip":
        raw = raw[:1000] + bytes(b ^ 0xFF for b in raw[1000:3000]) + raw[3000:]
    elif damage == "random":
        raw = np.random.default_rng(1).bytes(5000)
    else:
        raw = b""
    bad = tmp_path / "bad.mat"
    bad.write_bytes(raw)
    with pytest.raises(ValueError):
        load_vin_mat(bad)


def test_load_vin_mat_missing_arrays(tmp_path):
    path = tmp_path / "other.mat"
    savemat(path, {"something": np.ones(3)})
    with pytest.raises(ValueError, match="missing"):
        load_vin_mat(path)


def test_load_vin_mat_reads_layout():
    data = load_vin_mat(author_mat(8))
    assert data.metadata == {"source": "vin-author", "file": "gridworld_8_test.mat", "size": 8}
    # border is obstacle everywhere (column-major images were transposed correctly)
    o = data.obstacles
    assert o[:, 0].all() and o[:, -1].all() and o[:, :, 0].all() and o[:, :, -1].all()


# -- property ------------------------------------------------------------------


@st.composite
def small_datasets(draw):
    """Valid datasets: distinct start and goal in one connected area, trajectories that are shortest paths."""
    n = draw(st.integers(1, 4))
    h = draw(st.integers(4, 7))
    w = draw(st.integers(4, 7))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    obstacles = np.ones((n, h, w), dtype=bool)
    obstacles[:, 1:-1, 1:-1] = rng.random((n, h - 2, w - 2)) < draw(st.floats(0, 0.6))
    obstacles[:, 1, 1:3] = False  # at least two joined free cells
    starts, goals = [], []
    for i in range(n):
        labels, _ = ndimage.label(~obstacles[i], structure=np.ones((3, 3), bool))
        area = np.argwhere(labels == labels[1, 1])
        start, goal = area[rng.choice(len(area), size=2, replace=False)]
        starts.append(start)
        goals.append(goal)
    trajectories = None
    if draw(st.booleans()):
        trajectories = [np.array(shortest_path(GridMap(obstacles[i], tuple(starts[i]), tuple(goals[i]))))
                        for i in range(n)]
    metadata = draw(st.dictionaries(
        st.text(min_size=1, max_size=8).filter(lambda k: k != "format_version"),
        st.one_of(st.integers(-10**9, 10**9), st.text(max_size=10), st.booleans(), st.none(),
                  st.lists(st.integers(0, 9), max_size=3)),
        max_size=4,
    ))
    return MapDataset(obstacles, np.array(starts), np.array(goals), trajectories=trajectories, metadata=metadata)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_datasets())
def test_property_round_trip(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "d.npz"
        data.save(path)
        loaded = MapDataset.load(path)
        assert listing(Path(tmp)) == ["d.npz"]
    assert_same(data, loaded)
