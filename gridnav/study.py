"""The run skeleton every study of the application shares (``reproduce``, ``robustness``, ``quality``, ``defence``,
``sweep``).

A study states what it is in a :class:`Study`: its name, the version of its results, the files it writes and
whether its output is a directory or one file, and (for a sharded study) its maps per shard task. The module
(``gridnav.experiment``, ``gridnav.robustness``, ...) keeps what is its own: its settings and their
validation, the settings that make its fingerprint, its units of work, and how it summarises and renders them.
What every run does around that lives here, once:

* :meth:`Study.open` checks the output before any work (:func:`gridnav_env.storage.check_output_dir`,
  :func:`~gridnav_env.storage.check_output_file`), holds the output's lock for the run
  (:func:`~gridnav_env.storage.output_lock`), and either continues a run with the same fingerprint
  (``resume``: a fingerprint that differs is refused, naming what differs, by :func:`check_identity`) or
  starts fresh, removing an earlier run's files and shards first so the output never holds a mixed set;
* :class:`ShardRunner` runs a study's shard tasks with the executor of ``--workers`` / ``--ray-address``
  (:mod:`gridnav.parallel`), keeps finished shards in the run's :class:`~gridnav.parallel.ShardStore`
  (``OUT/shards/``) and reads them back on ``--resume``, so a resumed run skips them with any executor;
* :func:`write_outputs` writes a study's results and tables atomically.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
from tqdm.auto import tqdm

from gridnav_env.storage import (
    check_output_dir,
    check_output_file,
    output_lock,
    remove_stale_temporaries,
    write_json_atomic,
    write_text_atomic,
)

from .parallel import Executor, ShardStore, make_executor

#: The version of every study's results files (raised when their layout changes).
RESULTS_VERSION = 1

#: The directory of a study's output with the finished shards of an unfinished run (:class:`ShardStore`).
SHARD_DIR = "shards"

#: The file of a sharded study's output with its fingerprint (and, for ``reproduce``, its finished units).
PROGRESS_FILE = "progress.json"


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes: the fingerprint of a model or detector file a run reads."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_json_file(path: Path, what: str) -> dict:
    """A JSON object from ``path``; ``ValueError`` names the file when it is damaged."""
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{what} {str(path)!r} is damaged ({exc}); remove it or drop --resume") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{what} {str(path)!r} is damaged (not a JSON object); remove it or drop --resume")
    return obj


def check_saved(path: Path, read: Callable[[], object]) -> None:
    """Read a resumed record as the study's tables and figures will (``read()``), before any work.

    Raises:
        ValueError: an entry is missing or of the wrong type (``KeyError``, ``TypeError``, ...); the message names
            the file and the entry.
    """
    try:
        read()
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:
        shown = f"missing entry {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise ValueError(f"--resume: {str(path)!r} is damaged ({shown}); remove it or drop --resume") from None


def identity_differences(saved: dict, current: dict) -> list[str]:
    """``name (saved X, now Y)`` for each setting (``config`` entries flattened) that differs."""
    def flat(d: dict) -> dict:
        config = d.get("config") if isinstance(d.get("config"), dict) else {}
        return {**{k: v for k, v in d.items() if k != "config"}, **config}

    a, b = flat(saved if isinstance(saved, dict) else {}), flat(current)
    return [f"{k} (saved {a.get(k, 'missing')!r}, now {b.get(k, 'missing')!r})"
            for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def check_identity(path: Path, saved: dict, current: dict) -> None:
    """Refuse to resume ``path``, written with the fingerprint ``saved``, when it is not ``current``.

    Raises:
        ValueError: the fingerprints differ; the message names every setting or file that does.
    """
    differences = identity_differences(saved, current)
    if differences:
        raise ValueError(f"--resume: {path} was written with other settings: {'; '.join(differences)}; "
                         "use the same arguments or another --out directory")


def write_outputs(out: Path, files: dict[str, Any]) -> None:
    """Write each of ``files`` into ``out`` atomically, in order: a ``str`` as text, anything else as JSON."""
    for name, content in files.items():
        if isinstance(content, str):
            write_text_atomic(out / name, content)
        else:
            write_json_atomic(out / name, content)


@dataclass
class StudyRun:
    """A run of a study, inside :meth:`Study.open`: its output locked, its fingerprint checked or written.

    Attributes:
        out: the output (a directory, or the file of a one-file study).
        record: the file that holds the run's fingerprint (``progress.json``, or the results file itself).
        identity: the fingerprint.
        resume: whether an earlier run with the same fingerprint is continued.
        saved: that run's record (None on a fresh start).
        store: the run's finished shards (``OUT/shards/``; None for a one-file study).
    """

    out: Path
    record: Path
    identity: dict
    resume: bool
    saved: dict | None
    store: ShardStore | None


@dataclass(frozen=True)
class Study:
    """What a study is, for the run skeleton (see the module docstring).

    Attributes:
        name: the command (``gridnav NAME``).
        files: the files a run writes in its output directory (checked before any work; a fresh run removes
            those of an earlier run); for a one-file study, empty.
        results_version: the version of its results' layout.
        shard_maps: maps per shard task by default (None: the study is not sharded).
        is_dir: whether the output is a directory (else the one file the study writes).
    """

    name: str
    files: tuple[str, ...] = ()
    results_version: int = RESULTS_VERSION
    shard_maps: int | None = None
    is_dir: bool = True

    def check_outputs(self, out: str | os.PathLike) -> Path:
        """Check the output and every file a run writes there before any work (see :mod:`gridnav_env.storage`)."""
        if not self.is_dir:
            check_output_file(out, "--out")
            return Path(out)
        directory = check_output_dir(out, "--out")
        for name in self.files:
            check_output_file(directory / name, "--out")
        return Path(out)

    @contextlib.contextmanager
    def open(
        self,
        out: str | os.PathLike,
        identity: dict,
        resume: bool,
        record: str | None = PROGRESS_FILE,
        saved_identity: Callable[[dict], dict] = lambda saved: saved,
        fresh: dict | None = None,
        what: str = "--resume:",
    ) -> Iterator[StudyRun]:
        """Check and lock the output for the block, and continue or start the run (see the module docstring).

        Args:
            out: the output directory (or file, for a one-file study).
            identity: the run's fingerprint: the settings that decide its numbers and its files' digests.
            resume: continue an earlier run in ``out`` whose record has this fingerprint.
            record: the file in ``out`` that holds the fingerprint (None: ``out`` itself, a one-file study).
            saved_identity: the fingerprint within a saved record (the whole record by default).
            fresh: the record a fresh run writes at once (None: it is written with the first results).
            what: how an error names the record.

        Raises:
            ValueError: the output cannot be written, another run holds it, the record is damaged, or it was
                written with another fingerprint.
        """
        path = self.check_outputs(out)
        with output_lock(path, is_dir=self.is_dir):
            record_path = path / record if record is not None else path
            store = ShardStore(path / SHARD_DIR) if self.is_dir else None
            saved = None
            # A killed run's temporaries (.NAME.XXXXXXXX.tmp.png): only the package's own names go.
            if self.is_dir:
                remove_stale_temporaries(path, self.files)
                store.remove_temporaries()
            else:
                remove_stale_temporaries(path.parent, [path.name])
            if resume and record_path.is_file():
                saved = read_json_file(record_path, what)
                check_identity(record_path, saved_identity(saved), identity)
            elif self.is_dir:
                # Nothing to continue: start clean, so that no file of an earlier run stays beside this run's.
                for name in self.files:
                    if (path / name).exists():
                        (path / name).unlink()
                store.clear()
            if saved is None and fresh is not None:
                write_json_atomic(record_path, fresh)
            yield StudyRun(path, record_path, identity, saved is not None, saved, store)


@dataclass
class Stage:
    """A piece of a study's work over consecutive shards of maps, each one shard task.

    Attributes:
        name: its directory in the :class:`ShardStore` (letters, digits and ``-_.=``).
        bounds: its shards, ``[(lo, hi), ...]`` in map order.
        args: the task function's arguments for the shard of maps ``lo..hi``.
        keep: save its finished shards to the store, and read them back on ``--resume``.
        check: checks a shard read back, ``check(arrays, lo, hi, where)``, returning its arrays or raising
            ``ValueError`` (None: taken as it is).
    """

    name: str
    bounds: list[tuple[int, int]]
    args: Callable[[int, int], tuple]
    keep: bool = True
    check: Callable[[dict, int, int, str], dict] | None = field(default=None, repr=False)


class ShardRunner:
    """Runs a study's :class:`Stage` objects as shard tasks, keeping finished shards in its store.

    One executor (``workers``, ``ray_address``: :func:`gridnav.parallel.make_executor`) serves every
    :meth:`run`; its workers start at the first task, and end when the runner's ``with`` block does. With
    ``timed``, each saved shard also holds its task's seconds (``__seconds__``), summed per stage in
    :attr:`seconds` whether the shard ran now or was read back.
    """

    def __init__(self, store: ShardStore, workers: int, ray_address: str | None, resume: bool,
                 log: Callable[[str], None] | None, progress: bool, desc: str, timed: bool = False) -> None:
        self.store, self.workers, self.ray_address, self.resume = store, workers, ray_address, resume
        self.log, self.progress, self.desc, self.timed = log, progress, desc, timed
        self.seconds: dict[str, float] = {}
        self.executor: Executor | None = None

    def __enter__(self) -> "ShardRunner":
        return self

    def __exit__(self, *exc: object) -> None:
        if self.executor is not None:
            self.executor.__exit__(*exc)
            self.executor = None

    def _kept(self, stage: Stage, lo: int, hi: int) -> dict[str, np.ndarray] | None:
        """A finished shard of ``stage`` read back from the store (``--resume``), or None."""
        arrays = self.store.load(stage.name, lo, hi) if self.resume and stage.keep else None
        if arrays is None:
            return None
        if self.timed:
            self.seconds[stage.name] += float(arrays.get("__seconds__", 0.0))
            arrays = {k: v for k, v in arrays.items() if k != "__seconds__"}
        return stage.check(arrays, lo, hi, str(self.store.path(stage.name, lo, hi))) if stage.check else arrays

    def run(self, fn: Callable[..., dict], stages: list[Stage],
            done: Callable[[Stage, list[dict]], None] | None = None) -> dict[str, list[dict]]:
        """Every stage's shards: those kept read back, the others run as ``fn(*stage.args(lo, hi))``.

        ``done(stage, shards)`` is called as each stage's last shard comes in (the stages whose shards were all
        kept first, in order). Returns each stage's shard results in map order.
        """
        found: dict[str, dict[tuple[int, int], dict]] = {stage.name: {} for stage in stages}
        tasks: list[tuple[Stage, int, int]] = []
        for stage in stages:
            self.seconds.setdefault(stage.name, 0.0)
            for lo, hi in stage.bounds:
                arrays = self._kept(stage, lo, hi)
                if arrays is None:
                    tasks.append((stage, lo, hi))
                else:
                    found[stage.name][(lo, hi)] = arrays
        kept = sum(len(v) for v in found.values())
        if kept and self.log is not None:
            self.log(f"--resume: {kept} finished shards kept, {len(tasks)} to run")

        def in_order(stage: Stage) -> list[dict]:
            return [found[stage.name][b] for b in stage.bounds]

        def finished(stage: Stage) -> None:
            if done is not None and len(found[stage.name]) == len(stage.bounds):
                done(stage, in_order(stage))

        for stage in stages:
            finished(stage)
        if tasks:
            if self.executor is None:
                self.executor = make_executor(self.workers, self.ray_address)
            if self.log is not None:
                self.log(f"{len(tasks)} shard tasks on {self.executor.describe()}")
            bar = tqdm(total=len(tasks), desc=self.desc, unit="task", disable=not self.progress)
            for i, arrays, seconds in self.executor.imap_unordered(fn, (s.args(lo, hi) for s, lo, hi in tasks)):
                stage, lo, hi = tasks[i]
                if stage.keep:
                    self.store.save(stage.name, lo, hi, {**arrays, "__seconds__": np.float64(seconds)}
                                    if self.timed else arrays)
                found[stage.name][(lo, hi)] = arrays
                if self.timed:
                    self.seconds[stage.name] += seconds
                finished(stage)
                bar.update()
            bar.close()
        return {stage.name: in_order(stage) for stage in stages}


__all__ = [
    "PROGRESS_FILE", "RESULTS_VERSION", "SHARD_DIR", "ShardRunner", "Stage", "Study", "StudyRun", "check_identity",
    "check_saved",
    "file_digest", "identity_differences", "read_json_file", "write_outputs",
]
