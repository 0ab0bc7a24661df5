"""Map datasets.

Batches of problems, drawn from the generator, saved as ``.npz``, and the authors' ``.mat`` test sets.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from importlib import resources
from pathlib import Path
from typing import Iterator, Sequence, overload

import numpy as np
from scipy import ndimage
from scipy.io import loadmat

from .checks import check_int, check_model_file
from .generation import DEFAULT_GENERATOR_VERSION, check_size, generate_arrays, settings_for
from .grid import EIGHT_CONNECTED, GridMap, validate_obstacles
from .storage import atomic_path

#: Version of the ``.npz`` layout written by :meth:`MapDataset.save`.
FORMAT_VERSION = 1

_REQUIRED_KEYS = ("obstacles", "starts", "goals", "metadata")

#: The largest (uncompressed) size of each array a dataset file may hold, checked in the zip's directory before
#: numpy inflates anything; an array of any other name is refused. The limits are those of the largest dataset the
#: package writes: 1,000,000 maps (``gridnav generate``'s most) of 28x28 cells as bools is 784 MB of obstacles and
#: 16 MB of starts or goals; their paths (``trajectory_cells``) a few hundred int64 cells per map at most; the
#: metadata is a short JSON text. A 1.5 MB file can declare a 1.5 GB array, which numpy would allocate.
MAX_ARRAY_BYTES = {
    "obstacles": 1 * 2**30,
    "starts": 64 * 2**20,
    "goals": 64 * 2**20,
    "metadata": 2**20,
    "trajectory_lengths": 64 * 2**20,
    "trajectory_cells": 4 * 2**30,
}


#: The most maps a dataset file may declare: ``gridnav generate``'s most.
MAX_MAPS = 1_000_000

#: The largest compression ratio (declared bytes over stored bytes) of a member declaring more than
#: :data:`RATIO_CHECKED_BYTES`: generated maps compress about 10:1; deflate reaches about 1,000:1 on a run of one
#: byte, which is how a small file declares a huge array.
MAX_COMPRESSION_RATIO = 200

#: Members declaring at most this many bytes are not checked for their compression ratio.
RATIO_CHECKED_BYTES = 64 * 2**20


def _member_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[tuple[int, ...], bool, np.dtype]:
    """The ``(shape, fortran_order, dtype)`` an ``.npy`` member of ``archive`` declares, from its header alone: only
    the first bytes of the member are inflated."""
    with archive.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            return np.lib.format.read_array_header_1_0(fh)
        if version == (2, 0):
            return np.lib.format.read_array_header_2_0(fh)
        raise ValueError(f"npy format version {version} (a dataset holds versions 1.0 and 2.0)")


def npz_headers(source: str | os.PathLike | object) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The shape and dtype every ``.npy`` member of an ``.npz`` (a path or a binary file object) declares, read
    from the members' headers alone (nothing else is inflated), by member name without ``.npy``.

    Raises:
        ValueError: a member's header cannot be read (one line, naming the member).
    """
    headers = {}
    with zipfile.ZipFile(source) as archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            try:
                shape, _, dtype = _member_header(archive, info)
            except Exception as exc:
                shown = (str(exc).splitlines() or [""])[0][:200]
                raise ValueError(
                    f"array {name!r} has no readable .npy header ({type(exc).__name__}: {shown})") from None
            headers[name] = (tuple(shape), dtype)
    return headers


def _expected_members(headers: dict[str, tuple[tuple[int, ...], np.dtype]]) -> str | None:
    """The first member whose declared shape or dtype does not fit the map count and size (and why), else None."""
    obstacles = headers.get("obstacles")
    if obstacles is None:
        return None  # refused as a missing array later
    shape, dtype = obstacles
    if len(shape) != 3:
        return f"'obstacles' must be (N, H, W), it declares shape {shape}"
    if dtype != np.bool_ and dtype.kind not in "iu":
        return f"'obstacles' must be bool (or 0/1 integers), it declares dtype {dtype}"
    n, h, w = shape
    if n > MAX_MAPS:
        return f"'obstacles' declares {n:,} maps, more than the {MAX_MAPS:,} a dataset may hold"
    for name, value in headers.items():
        if name == "obstacles":
            continue
        shape, dtype = value
        if name == "metadata":
            if shape != () or dtype.kind != "U":
                return f"'metadata' must be one JSON string, it declares shape {shape} and dtype {dtype}"
            continue
        if dtype.kind not in "iu":
            return f"{name!r} must hold integers, it declares dtype {dtype}"
        if name in ("starts", "goals") and shape != (n, 2):
            return f"{name!r} declares shape {shape}, but {n:,} maps need ({n}, 2)"
        if name == "trajectory_lengths" and shape != (n,):
            return f"'trajectory_lengths' declares shape {shape}, but {n:,} maps need ({n},)"
        if name == "trajectory_cells":
            # An optimal trajectory visits a cell at most once: at most H*W cells a map.
            if len(shape) != 2 or shape[1] != 2 or shape[0] > n * h * w:
                return (f"'trajectory_cells' declares shape {shape}, but {n:,} maps of {h}x{w} cells hold "
                        f"at most ({n * h * w}, 2)")
    return None


def _check_members(path: Path) -> None:
    """Refuse a dataset file whose zip holds an array :data:`MAX_ARRAY_BYTES` does not name, one larger than it
    allows, one compressed beyond :data:`MAX_COMPRESSION_RATIO`, or one whose declared shape or dtype does not fit
    the map count and size that ``obstacles`` declares; nothing is inflated but each member's ``.npy`` header."""
    with zipfile.ZipFile(path) as archive:
        headers: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            limit = MAX_ARRAY_BYTES.get(name)
            if limit is None or name in headers:
                raise ValueError(f"{str(path)!r} is not a GridNav map dataset: it holds an array {info.filename!r} "
                                 f"that a dataset does not have (only {sorted(MAX_ARRAY_BYTES)}, once each)")
            if info.file_size > limit:
                raise ValueError(f"{str(path)!r}: array {name!r} declares {info.file_size:,} bytes, more than the "
                                 f"{limit:,} a dataset's {name!r} may have (gridnav_env.datasets.MAX_ARRAY_BYTES)")
            if (info.file_size > RATIO_CHECKED_BYTES
                    and info.file_size > MAX_COMPRESSION_RATIO * max(info.compress_size, 1)):
                raise ValueError(f"{str(path)!r}: array {name!r} declares {info.file_size:,} bytes stored in "
                                 f"{info.compress_size:,}, compressed more than {MAX_COMPRESSION_RATIO}:1 as no map "
                                 "data is; refused before it is inflated")
            try:
                shape, fortran, dtype = _member_header(archive, info)
            except Exception as exc:  # a damaged header, a bad magic string, a truncated member
                shown = (str(exc).splitlines() or [""])[0][:200]
                raise ValueError(f"{str(path)!r}: array {name!r} has no readable .npy header "
                                 f"({type(exc).__name__}: {shown})") from None
            if dtype.hasobject or any(not isinstance(d, int) or d < 0 for d in shape):
                raise ValueError(f"{str(path)!r}: array {name!r} declares dtype {dtype} and shape {shape}, which no "
                                 "dataset array has")
            declared = dtype.itemsize * int(np.prod(shape, dtype=object))
            if declared > limit or declared > info.file_size:
                raise ValueError(f"{str(path)!r}: array {name!r} declares shape {shape} of {dtype} "
                                 f"({declared:,} bytes), but its member holds {info.file_size:,} bytes (at most "
                                 f"{limit:,})")
            headers[name] = (tuple(shape), dtype)
        problem = _expected_members(headers)
        if problem is not None:
            raise ValueError(f"{str(path)!r} is not a valid GridNav map dataset: array {problem}")


class MapDataset(Sequence[GridMap]):
    """A sequence of :class:`~gridnav_env.grid.GridMap` stored as batch arrays.

    Attributes:
        obstacles: bool ``(N, H, W)``.
        starts: int64 ``(N, 2)``.
        goals: int64 ``(N, 2)``.
        trajectories: for datasets read from the authors' files, the stored
            optimal trajectory of each map as an int64 ``(L_i, 2)`` array of
            0-indexed cells from start to goal; otherwise None.
        metadata: a JSON-serialisable dict (generator settings, seed, source).

    Indexing with an int gives a ``GridMap``; with a slice or an index array,
    a new ``MapDataset``.

    With ``validate=True`` (the default, and always for :meth:`load`, which
    also requires at least one map) the arrays are checked at the door: obstacles bool, or
    integers holding only 0 and 1, with an obstacle border; starts and goals
    integer cells inside the grid, free, different from each other, and the
    goal reachable from the start; each trajectory a non-empty path of
    neighbouring free cells (one of the 8 moves apart) from the start to the goal, checked with numpy over
    the whole set. :meth:`load` first reads each member's ``.npy`` header (nothing inflated) and refuses a
    declared shape or dtype that does not fit the map count and size ``obstacles`` declares.
    """

    def __init__(
        self,
        obstacles: np.ndarray,
        starts: np.ndarray,
        goals: np.ndarray,
        *,
        trajectories: Sequence[np.ndarray] | None = None,
        metadata: dict | None = None,
        validate: bool = True,
    ) -> None:
        obstacles = np.asarray(obstacles)
        starts = np.asarray(starts)
        goals = np.asarray(goals)
        if obstacles.ndim != 3:
            raise ValueError(f"obstacles must be (N, H, W), got shape {obstacles.shape}")
        n = len(obstacles)
        for name, arr in (("starts", starts), ("goals", goals)):
            if arr.shape != (n, 2):
                raise ValueError(f"{name} must have shape ({n}, 2), got {arr.shape}")
            if not np.issubdtype(arr.dtype, np.integer):
                raise TypeError(f"{name} must be an integer array, got dtype {arr.dtype}")
        if trajectories is not None and len(trajectories) != n:
            raise ValueError(f"trajectories must have {n} entries, got {len(trajectories)}")
        if validate and obstacles.dtype != np.bool_:
            if not np.issubdtype(obstacles.dtype, np.integer):
                raise TypeError(f"obstacles must be a bool or 0/1 integer array, got dtype {obstacles.dtype}")
            if not np.isin(obstacles, (0, 1)).all():
                raise ValueError(f"obstacles must hold only 0 and 1, got values {np.unique(obstacles)[:10]}")
        self.obstacles = np.ascontiguousarray(obstacles, dtype=bool)
        self.starts = starts.astype(np.int64)
        self.goals = goals.astype(np.int64)
        self.trajectories = None if trajectories is None else [np.asarray(t, dtype=np.int64) for t in trajectories]
        self.metadata = dict(metadata or {})
        if validate:
            self._validate()

    def _validate(self) -> None:
        if len(self) == 0:
            return
        h, w = self.obstacles.shape[1:]
        validate_obstacles(self.obstacles[0], "obstacles[0]")
        if not (self.obstacles[:, 0].all() and self.obstacles[:, -1].all()
                and self.obstacles[:, :, 0].all() and self.obstacles[:, :, -1].all()):
            raise ValueError("obstacles must have an obstacle on every border cell of every map")
        for name, cells in (("starts", self.starts), ("goals", self.goals)):
            outside = (cells[:, 0] < 0) | (cells[:, 0] >= h) | (cells[:, 1] < 0) | (cells[:, 1] >= w)
            if outside.any():
                i = int(np.argmax(outside))
                raise ValueError(f"{name}[{i}] {tuple(cells[i])} lies outside the {h}x{w} grid")
            on_obstacle = self.obstacles[np.arange(len(self)), cells[:, 0], cells[:, 1]]
            if on_obstacle.any():
                i = int(np.argmax(on_obstacle))
                raise ValueError(f"{name}[{i}] {tuple(cells[i])} is on an obstacle")
        same = (self.starts == self.goals).all(axis=1)
        if same.any():
            i = int(np.argmax(same))
            raise ValueError(f"starts[{i}] and goals[{i}] must differ, both are {tuple(self.starts[i].tolist())}")
        # One labelling of the whole batch: the structure joins the 8 neighbours within a map, never across maps.
        structure = np.zeros((3, 3, 3), dtype=bool)
        structure[1] = EIGHT_CONNECTED
        labels, _ = ndimage.label(~self.obstacles, structure=structure)
        rows = np.arange(len(self))
        cut_off = labels[rows, self.starts[:, 0], self.starts[:, 1]] != labels[rows, self.goals[:, 0], self.goals[:, 1]]
        if cut_off.any():
            i = int(np.argmax(cut_off))
            raise ValueError(f"goals[{i}] {tuple(self.goals[i].tolist())} cannot be reached from "
                             f"starts[{i}] {tuple(self.starts[i].tolist())}")
        if self.trajectories is not None:
            self._validate_trajectories()

    def _validate_trajectories(self) -> None:
        """Check every trajectory at once (numpy over the concatenated cells, no loop over cells): a non-empty
        ``(L, 2)`` array of cells inside the grid, on free cells only, from the start to the goal, consecutive
        cells one of the 8 moves apart (the move rule checks only the target cell)."""
        trajectories = self.trajectories or []
        if not trajectories:
            return
        h, w = self.obstacles.shape[1:]
        shapes = [t.shape for t in trajectories]
        bad = [i for i, shape in enumerate(shapes) if len(shape) != 2 or shape[1] != 2 or shape[0] == 0]
        if bad:
            i = bad[0]
            raise ValueError(f"trajectories[{i}] must be a non-empty (L, 2) array of cells, got shape {shapes[i]}")
        lengths = np.array([shape[0] for shape in shapes], dtype=np.int64)
        cells = np.concatenate(trajectories)
        owner = np.repeat(np.arange(len(lengths)), lengths)

        def first(mask: np.ndarray) -> int:
            return int(owner[np.argmax(mask)])

        outside = (cells[:, 0] < 0) | (cells[:, 0] >= h) | (cells[:, 1] < 0) | (cells[:, 1] >= w)
        if outside.any():
            i = first(outside)
            raise ValueError(f"trajectories[{i}] has cells outside the {h}x{w} grid")
        ends = np.cumsum(lengths)
        starts_at, ends_at = cells[ends - lengths], cells[ends - 1]
        wrong = ~((starts_at == self.starts).all(axis=1) & (ends_at == self.goals).all(axis=1))
        if wrong.any():
            i = int(np.argmax(wrong))
            raise ValueError(f"trajectories[{i}] must run from starts[{i}] {tuple(self.starts[i].tolist())} to "
                             f"goals[{i}] {tuple(self.goals[i].tolist())}, got {tuple(starts_at[i].tolist())} to "
                             f"{tuple(ends_at[i].tolist())}")
        blocked = self.obstacles[owner, cells[:, 0], cells[:, 1]]
        if blocked.any():
            k = int(np.argmax(blocked))
            raise ValueError(f"trajectories[{owner[k]}] runs through an obstacle at {tuple(cells[k].tolist())}; "
                             "an expert path holds free cells only")
        same_map = owner[1:] == owner[:-1]
        steps = np.abs(np.diff(cells, axis=0))
        far = same_map & (steps > 1).any(axis=1)
        if far.any():
            i = int(owner[1:][np.argmax(far)])
            raise ValueError(f"trajectories[{i}] has consecutive cells more than one move apart")
        still = same_map & (steps.max(axis=1, initial=0) == 0)
        if still.any():
            i = int(owner[1:][np.argmax(still)])
            raise ValueError(f"trajectories[{i}] stays on one cell between consecutive states; each step of a "
                             "trajectory is one of the 8 moves")

    # -- Sequence protocol -------------------------------------------------
    def __len__(self) -> int:
        return len(self.obstacles)

    @overload
    def __getitem__(self, index: int) -> GridMap: ...

    @overload
    def __getitem__(self, index: slice | np.ndarray | Sequence[int]) -> "MapDataset": ...

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, (int, np.integer)):
            i = int(index)
            if not -len(self) <= i < len(self):
                raise IndexError(f"index {i} out of range for a dataset of {len(self)} maps")
            return GridMap(self.obstacles[i], tuple(self.starts[i]), tuple(self.goals[i]))
        idx = np.arange(len(self))[index]
        trajectories = None if self.trajectories is None else [self.trajectories[i] for i in idx]
        return MapDataset(
            self.obstacles[idx], self.starts[idx], self.goals[idx],
            trajectories=trajectories, metadata=self.metadata, validate=False,
        )

    def __iter__(self) -> Iterator[GridMap]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        shape = "x".join(map(str, self.obstacles.shape[1:]))
        return f"MapDataset({len(self)} maps of {shape}, metadata={self.metadata})"

    @property
    def size(self) -> int:
        """Side length of the (square) maps."""
        return self.obstacles.shape[1]

    @classmethod
    def from_maps(cls, maps: Sequence[GridMap], metadata: dict | None = None) -> "MapDataset":
        """Stack ``GridMap``s of one shape into a dataset."""
        maps = list(maps)
        if not maps:
            raise ValueError("maps must hold at least one GridMap")
        shapes = {m.shape for m in maps}
        if len(shapes) != 1:
            raise ValueError(f"maps must all have one shape, got {sorted(shapes)}")
        return cls(
            np.stack([m.obstacles for m in maps]),
            np.array([m.start for m in maps]),
            np.array([m.goal for m in maps]),
            metadata=metadata, validate=False,
        )

    # -- Files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the dataset to ``path`` (``.npz``), atomically."""
        arrays = {
            "obstacles": self.obstacles,
            "starts": self.starts,
            "goals": self.goals,
            "metadata": np.array(json.dumps({"format_version": FORMAT_VERSION, **self.metadata}, sort_keys=True)),
        }
        if self.trajectories is not None:
            lengths = np.array([len(t) for t in self.trajectories], dtype=np.int64)
            arrays["trajectory_lengths"] = lengths
            arrays["trajectory_cells"] = (
                np.concatenate(self.trajectories) if len(lengths) else np.zeros((0, 2), np.int64)
            )
        with atomic_path(path, kind="map dataset") as tmp:  # an existing file is replaced only if it is a dataset
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MapDataset":
        """Read a dataset written by :meth:`save`.

        The file is data: ``allow_pickle=False``, and every array is validated
        (see the class docstring) before a dataset is returned.

        Raises:
            ValueError: the file is not a GridNav dataset, is damaged, has
                another format version, holds no map, or holds maps that are
                not valid problems (the message names the first one).
        """
        path = Path(path)
        check_model_file(path, "map dataset (.npz)", missing=f"path {str(path)!r} does not exist")
        if not zipfile.is_zipfile(path):
            # Checked first: numpy would read other bytes as a pickle, and its refusal suggests allow_pickle.
            raise ValueError(f"{str(path)!r} is not a GridNav map dataset: not an .npz (zip) archive")
        try:
            _check_members(path)
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in _REQUIRED_KEYS if k not in data.files]
                if missing:
                    raise ValueError(f"{str(path)!r} is not a GridNav map dataset: missing arrays {missing}")
                arrays = {k: data[k] for k in data.files}
        except ValueError:
            raise
        except Exception as exc:  # zipfile.BadZipFile, OSError, EOFError, ...
            raise ValueError(f"{str(path)!r} cannot be read as a GridNav map dataset (.npz): {exc}") from None
        try:
            metadata = json.loads(str(arrays["metadata"]))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{str(path)!r} has damaged metadata: {exc}") from None
        except RecursionError:
            raise ValueError(f"{str(path)!r} has damaged metadata: JSON nested too deeply to read") from None
        if not isinstance(metadata, dict):
            raise ValueError(f"{str(path)!r} has damaged metadata: not a JSON object")
        version = metadata.pop("format_version", None)
        if version != FORMAT_VERSION:
            raise ValueError(
                f"{str(path)!r} has format_version {version!r}; this gridnav reads version {FORMAT_VERSION}"
            )
        trajectories = None
        if "trajectory_lengths" in arrays:
            if "trajectory_cells" not in arrays:
                raise ValueError(f"{str(path)!r} is damaged: trajectory_lengths without trajectory_cells")
            lengths, cells = arrays["trajectory_lengths"], arrays["trajectory_cells"]
            if (lengths.ndim != 1 or not np.issubdtype(lengths.dtype, np.integer) or (lengths < 1).any()
                    or cells.ndim != 2 or cells.shape[1:] != (2,) or not np.issubdtype(cells.dtype, np.integer)
                    or int(lengths.sum()) != len(cells)):
                raise ValueError(
                    f"{str(path)!r} is damaged: trajectory_lengths (shape {lengths.shape}, sum "
                    f"{int(lengths.sum()) if lengths.size and np.issubdtype(lengths.dtype, np.number) else 0}) "
                    f"do not match trajectory_cells (shape {cells.shape})"
                )
            trajectories = np.split(cells, np.cumsum(lengths)[:-1]) if len(lengths) else []
        if len(arrays["obstacles"]) == 0:
            raise ValueError(f"{str(path)!r} holds no maps; a map dataset must hold at least one")
        try:
            return cls(arrays["obstacles"], arrays["starts"], arrays["goals"],
                       trajectories=trajectories, metadata=metadata)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{str(path)!r} is not a valid GridNav map dataset: {exc}") from None


def load_vin_mat(path: str | os.PathLike) -> MapDataset:
    """Read one of the VIN authors' ``gridworld_{8,16,28}_test.mat`` files.

    The images are stored column-major with 1 = free; trajectories are
    1-indexed ``(row, col)`` states from start to goal. The dataset keeps the
    stored trajectory of each map (0-indexed) in ``trajectories``.

    Raises:
        ValueError: the file cannot be read or lacks the authors' arrays.
    """
    path = Path(path)
    check_model_file(path, "VIN test set (.mat)", missing=f"path {str(path)!r} does not exist")
    try:
        data = loadmat(path)
    except Exception as exc:
        raise ValueError(f"{str(path)!r} cannot be read as a MATLAB .mat file: {exc}") from None
    for key in ("all_im_data", "all_states_xy"):
        if key not in data:
            raise ValueError(f"{str(path)!r} is not a VIN test set: missing {key!r}")
    images = np.asarray(data["all_im_data"])
    if images.ndim != 2 or len(images) == 0 or not np.issubdtype(images.dtype, np.number):
        raise ValueError(f"{str(path)!r}: all_im_data must be a non-empty (N, H*W) numeric array, "
                         f"got shape {images.shape}")
    side = int(round(np.sqrt(images.shape[1])))
    if side * side != images.shape[1]:
        raise ValueError(f"{str(path)!r}: images of {images.shape[1]} cells are not square")
    obstacles = images.reshape(-1, side, side).transpose(0, 2, 1) == 0
    states = np.asarray(data["all_states_xy"], dtype=object).reshape(-1)
    if len(states) != len(obstacles):
        raise ValueError(f"{str(path)!r}: {len(obstacles)} images but {len(states)} trajectories")
    trajectories = []
    for i, s in enumerate(states):
        cells = np.asarray(s[0] if isinstance(s, np.ndarray) and s.dtype == object and s.size else s)
        if cells.ndim != 2 or cells.shape[1:] != (2,) or len(cells) == 0 or not np.issubdtype(cells.dtype, np.number) \
                or not np.array_equal(cells, np.round(cells)):
            raise ValueError(f"{str(path)!r}: trajectory {i} must be a non-empty (L, 2) array of integer cells, "
                             f"got shape {cells.shape}")
        trajectories.append(cells.astype(np.int64) - 1)
    starts = np.array([t[0] for t in trajectories])
    goals = np.array([t[-1] for t in trajectories])
    try:
        return MapDataset(
            obstacles, starts, goals, trajectories=trajectories,
            metadata={"source": "vin-author", "file": path.name, "size": side},
        )
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{str(path)!r} is not a valid VIN test set: {exc}") from None


def vin_author_test_set(size: int = 28) -> MapDataset:
    """The authors' 1,000-map test set for ``size`` in (8, 16, 28), shipped with the package."""
    size = check_size(size)
    ref = resources.files("gridnav_env") / "data" / f"gridworld_{size}_test.mat"
    with resources.as_file(ref) as p:
        return load_vin_mat(p)


def generate_maps(
    n: int, size: int = 28, seed: int = 0, *, version: int = DEFAULT_GENERATOR_VERSION, progress: bool = False
) -> MapDataset:
    """Draw ``n`` solvable problems with the authors' generator (:mod:`gridnav_env.generation`).

    The same ``(n, size, seed)`` gives the same maps, and the first ``m`` maps
    of a larger set equal the set of ``m`` maps.

    Args:
        n: number of maps, at least 1.
        size: 8, 16 or 28.
        seed: seed of the ``numpy.random.Generator``.
        version: the generator version, 0 or 1 (the default; the maps of ``GridNav-*-v1``).
        progress: show a tqdm progress bar.
    """
    check_int("n", n, minimum=1)
    settings = settings_for(size, version)
    rng = np.random.default_rng(seed)
    obstacles, starts, goals = generate_arrays(int(n), settings, rng, progress=progress)
    metadata = {"source": "generator", "seed": int(seed), "generator": settings.to_dict()}
    return MapDataset(obstacles, starts, goals, metadata=metadata, validate=False)


def map_ids(maps: MapDataset) -> np.ndarray:
    """A 64-bit identity of every map of ``maps``, from its obstacles, start and goal: uint64 ``(N,)``.

    Equal problems have equal ids; different ones collide with probability about
    ``2**-64`` per pair (the first 8 bytes of BLAKE2b). Used to prove that two
    sets of maps share none.
    """
    n = len(maps)
    obstacles = np.packbits(maps.obstacles.reshape(n, -1), axis=1)
    ends = np.concatenate([maps.starts, maps.goals], axis=1).astype("<i4")
    rows = np.concatenate([obstacles, ends.view(np.uint8).reshape(n, -1)], axis=1)
    return np.array([int.from_bytes(hashlib.blake2b(r.tobytes(), digest_size=8).digest(), "little") for r in rows],
                    dtype=np.uint64)


def as_dataset(maps: MapDataset | GridMap | Sequence[GridMap]) -> MapDataset:
    """Accept a ``MapDataset``, one ``GridMap`` or a sequence of them; ``TypeError`` for anything else."""
    if isinstance(maps, MapDataset):
        return maps
    if isinstance(maps, GridMap):
        return MapDataset.from_maps([maps])
    if isinstance(maps, (str, bytes)) or not isinstance(maps, Sequence):
        raise TypeError(f"maps must be a MapDataset, a GridMap or a sequence of GridMaps, got {type(maps).__name__}")
    maps = list(maps)
    for i, m in enumerate(maps):
        if not isinstance(m, GridMap):
            raise TypeError(f"maps[{i}] must be a GridMap, got {type(m).__name__}")
    return MapDataset.from_maps(maps)


__all__ = [
    "FORMAT_VERSION", "MAX_ARRAY_BYTES", "MAX_COMPRESSION_RATIO", "MAX_MAPS", "MapDataset", "as_dataset",
    "generate_maps", "load_vin_mat", "map_ids",
    "npz_headers", "vin_author_test_set",
]
