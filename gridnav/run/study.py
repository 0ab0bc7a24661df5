"""The run skeleton every study of the application shares (``reproduce``, ``robustness``, ``leaderboard``,
``quality``, ``defence``, ``sweep``).

A study states what it is in a :class:`Study`: its name, the version of its results, the files it writes and
whether its output is a directory or one file, the file of its record, and (for a sharded study) its maps per
shard task. Its settings (a :class:`gridnav.cli.settings.StudySettings`) declare, once, which fields are not part of a
run's identity (``RUN_FIELDS``: output, progress, workers, ...). The module (``gridnav.studies.experiment``,
``gridnav.studies.robustness``, ...) keeps what is its own: its settings' validation, its units of work, and how it
summarises and renders them. What every run does around that lives here, once:

* :meth:`Study.start` runs, in one call: the settings' validation, the output's check before any work
  (:meth:`Study.check_outputs`: :func:`gridnav_env.storage.check_output_dir`,
  :func:`~gridnav_env.storage.check_output_file`), the fingerprint (:meth:`Study.fingerprint`: the settings'
  identity and the digests of the model files the run reads), and :meth:`Study.open`: it holds the output's lock
  for the run (:func:`~gridnav_env.storage.output_lock`), and either continues a run with the same fingerprint
  (``resume``: a fingerprint that differs is refused, naming what differs, by :func:`check_identity`) or
  starts fresh, removing an earlier run's files and shards first so the output never holds a mixed set. Only
  the files the output's journal (its lock file, :class:`~gridnav_env.storage.OutputJournal`) lists as written
  by gridnav go, and only the temporaries it lists as made by a killed run: nothing is removed by its name;
* every study's record has one layout (:data:`RECORD_LAYOUT`): its fingerprint (:data:`FINGERPRINT_KEY`), the
  study's content (its finished work), and, for a sealed study, the digests below;
* :class:`ShardRunner` runs a study's shard tasks with the executor of ``--workers`` / ``--ray-address``
  (:mod:`gridnav.run.parallel`), keeps finished shards in the run's :class:`~gridnav.run.parallel.ShardStore`
  (``OUT/shards/``) and reads them back on ``--resume``, so a resumed run skips them with any executor;
* :func:`write_outputs` writes a study's results and tables atomically.

A *sealed* study (``Study(sealed=True)``) also checks on ``--resume`` what it reads back: each file it writes to
read back (a shard, ``outcomes.npz``) goes through :meth:`StudyRun.write_file`, which records the sha256 of its
bytes in the run's record (``progress.json``, entry :data:`DIGESTS_KEY`) before the file is written; the record
holds the sha256 of its own content (:data:`RECORD_DIGEST_KEY`). ``--resume`` reads those files through
:meth:`StudyRun.read_file` and refuses a record or a file that does not match (:func:`digest_mismatch`), so an
edited record, a replaced or truncated file or a flipped byte never reaches the results.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
from tqdm.auto import tqdm

from agents.models import ModelRef
from gridnav_env.storage import (
    check_output_dir,
    check_output_file,
    journal_written,
    output_lock,
    read_json,
    write_json_atomic,
    write_text_atomic,
)

from ..cli.settings import StudySettings
from .parallel import Executor, ShardStore, make_executor, npz_bytes, read_npz, write_bytes_atomic

#: The version of every study's results files (raised when their layout changes).
RESULTS_VERSION = 1

#: The directory of a study's output with the finished shards of an unfinished run (:class:`ShardStore`).
SHARD_DIR = "shards"

#: The file of a sharded study's output with its fingerprint (and, for ``reproduce``, its finished units).
PROGRESS_FILE = "progress.json"


#: The entry of every run's record with the run's fingerprint (:meth:`Study.fingerprint`).
FINGERPRINT_KEY = "fingerprint"

#: The entry of a sealed run's record with the sha256 of each file the run wrote to read back on ``--resume``
#: (its path relative to the output: the digests it may have, the last the newest).
DIGESTS_KEY = "digests"

#: The entry of a sealed run's record with the sha256 of the record's own content (:func:`record_digest`).
RECORD_DIGEST_KEY = "record_sha256"


#: The layout of every study's record (``progress.json``, or the results file of a study whose record it is):
#: the fingerprint, the study's content (its finished work), then, when sealed, the digests and the record's own.
RECORD_LAYOUT = (FINGERPRINT_KEY, "...", DIGESTS_KEY, RECORD_DIGEST_KEY)


def record_digest(record: dict) -> str:
    """SHA-256 of a record's content: its JSON without :data:`RECORD_DIGEST_KEY`, keys sorted."""
    body = {k: v for k, v in record.items() if k != RECORD_DIGEST_KEY}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def digest_mismatch(path: str | os.PathLike) -> ValueError:
    """The refusal of a file that ``--resume`` reads and whose bytes are not those this run recorded."""
    return ValueError(f"--resume: {str(path)!r} does not match the digest this run recorded when it wrote it; "
                      "remove it (and --resume recomputes it) or drop --resume")


def _saved_digests(path: Path, saved: dict) -> dict[str, list[str]]:
    """The digests of a sealed record ``saved`` (read from ``path``), checked against its own digest."""
    digests = saved.get(DIGESTS_KEY)
    if (saved.get(RECORD_DIGEST_KEY) != record_digest(saved) or not isinstance(digests, dict)
            or not all(isinstance(v, list) and all(isinstance(d, str) for d in v) for v in digests.values())):
        raise digest_mismatch(path)
    return digests


def read_json_file(path: Path, what: str) -> dict:
    """A JSON object from ``path``; ``ValueError`` names the file when it is damaged."""
    try:
        obj = read_json(path, "")
    except ValueError as exc:
        raise ValueError(f"{what} is damaged ({exc}); remove it or drop --resume") from None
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
    """``name (saved X, now Y)`` for each entry of two fingerprints that differs (a record without one: every
    entry ``missing``)."""
    a, b = saved if isinstance(saved, dict) else {}, current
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
        saved: that run's record's content, without the fingerprint and the digests (None on a fresh start).
        store: the run's finished shards (``OUT/shards/``; None for a one-file study).
        sealed: whether the record holds the digests of the files the run reads back (see the module docstring).
        digests: those digests, by path relative to ``out``.
        content: the record's content as last written (without the digests).
    """

    out: Path
    record: Path
    identity: dict
    resume: bool
    saved: dict | None
    store: ShardStore | None
    sealed: bool = False
    digests: dict[str, list[str]] = field(default_factory=dict)
    content: dict = field(default_factory=dict)

    def _key(self, path: Path) -> str:
        return Path(path).relative_to(self.out).as_posix()

    def write_record(self, content: dict | None = None) -> None:
        """Write the record (:data:`RECORD_LAYOUT`): the fingerprint, ``content`` (or the content last written),
        and when sealed the digests and the record's own."""
        if content is not None:
            self.content = dict(content)
        record = {FINGERPRINT_KEY: self.identity, **self.content}
        if not self.sealed:
            write_json_atomic(self.record, record)
            return
        record[DIGESTS_KEY] = self.digests
        write_json_atomic(self.record, {**record, RECORD_DIGEST_KEY: record_digest(record)})

    def write_file(self, path: Path, data: bytes) -> None:
        """Write ``data`` to ``path`` (in ``out``) atomically, its digest recorded first (when sealed).

        The record is written with the file's earlier digest and the new one before the file, so that a run
        killed between the two writes still resumes; the next :meth:`write_record` keeps the new one only.
        """
        if self.sealed:
            key, new = self._key(path), hashlib.sha256(data).hexdigest()
            self.digests[key] = [*(d for d in self.digests.get(key, [])[-1:] if d != new), new]
            self.write_record()
            write_bytes_atomic(path, data)
            self.digests[key] = [new]
        else:
            write_bytes_atomic(path, data)

    def read_file(self, path: Path) -> bytes | None:
        """The bytes of ``path`` (in ``out``), or None when it is not there.

        Raises:
            ValueError: the run is sealed and they are not those it recorded (:func:`digest_mismatch`).
        """
        try:
            data = Path(path).read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise ValueError(f"--resume: {str(path)!r} cannot be read ({exc}); remove it or drop --resume") from None
        if self.sealed and hashlib.sha256(data).hexdigest() not in self.digests.get(self._key(path), []):
            raise digest_mismatch(path)
        return data

    def forget(self, path: Path) -> None:
        """Drop the digest of ``path`` (a file the run has removed)."""
        self.digests.pop(self._key(path), None)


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
        sealed: whether its record holds the digests of what ``--resume`` reads (see the module docstring); the
            study then writes the record with :meth:`StudyRun.write_record`.
        record: the file of the output directory that holds the run's record (None: the output itself, a
            one-file study).
    """

    name: str
    files: tuple[str, ...] = ()
    results_version: int = RESULTS_VERSION
    shard_maps: int | None = None
    is_dir: bool = True
    sealed: bool = False
    record: str | None = PROGRESS_FILE

    @property
    def what(self) -> str:
        """How an error names the record."""
        return "--resume:" if self.is_dir else f"--resume: {self.name} file"

    def check_outputs(self, out: str | os.PathLike) -> Path:
        """Check the output and every file a run writes there before any work (see :mod:`gridnav_env.storage`):
        none may be a symbolic link, and an existing file must be of the kind the study writes there."""
        if not self.is_dir:
            check_output_file(out, "--out", suffixes=(".json",), kind="JSON")
            return Path(out)
        directory = check_output_dir(out, "--out")
        if os.path.lexists(directory / SHARD_DIR):
            check_output_dir(Path(out) / SHARD_DIR, "--out")
        ours = journal_written(out, is_dir=True)  # files gridnav wrote here: --resume checks them by their digests
        for name in self.files:
            check_output_file(Path(out) / name, "--out", existing=name not in ours)
        return Path(out)

    def fingerprint(self, config: StudySettings, models: Mapping[str, ModelRef] | None = None,
                    extra: Mapping[str, Any] | None = None) -> dict:
        """A run's fingerprint: ``config``'s identity (its fields but its declared run fields:
        :meth:`gridnav.cli.settings.StudySettings.identity`), ``NAME_sha256`` of each of ``models`` (the bytes of every
        model file the run reads, by the name of the setting that names it) and ``extra`` (what else decides the
        numbers or the shard files: the code's constants), as JSON values.

        Raises:
            ValueError: two of them have the same name.
        """
        identity = config.identity()
        digests = {f"{name}_sha256": ref.digest for name, ref in (models or {}).items()}
        for part in (digests, dict(extra or {})):
            clash = sorted(set(part) & set(identity))
            if clash:
                raise ValueError(f"the fingerprint of {self.name} names {clash} twice")
            identity.update(part)
        return json.loads(json.dumps(identity))

    @contextlib.contextmanager
    def start(
        self,
        config: StudySettings,
        *,
        models: Mapping[str, ModelRef] | Callable[[], Mapping[str, ModelRef]] | None = None,
        resume: bool = False,
        extra: Mapping[str, Any] | None = None,
        fresh: dict | None = None,
    ) -> Iterator[StudyRun]:
        """A run of ``config``, in one call: validate the settings (``config.validate()``), check the output
        (:meth:`check_outputs`, once), make the fingerprint (:meth:`fingerprint`: reads the model files) and open
        the run (see :meth:`open`) for the block.

        Args:
            config: the settings (their output: :attr:`~gridnav.cli.settings.StudySettings.out_path`).
            models: the model files the run reads, by the setting that names each (or a function of none that
                gives them, called once the settings are valid).
            resume: continue an earlier run in the output whose record has this fingerprint.
            extra: more of the fingerprint (:meth:`fingerprint`).
            fresh: the content a fresh run's record is written with at once (None: with the first results).

        Raises:
            ValueError: settings out of range, an output that cannot be written, another run holding it, a damaged
                record, or one written with another fingerprint (naming each setting or file that differs).
        """
        config.validate()
        path = self.check_outputs(config.out_path)
        refs = models() if callable(models) else models
        with self._open(path, self.fingerprint(config, refs, extra), resume, fresh) as run:
            yield run

    @contextlib.contextmanager
    def open(self, out: str | os.PathLike, identity: dict, resume: bool,
             fresh: dict | None = None) -> Iterator[StudyRun]:
        """Check and lock the output for the block, and continue or start the run with the fingerprint ``identity``
        (see the module docstring); :meth:`start` does this from a study's settings.

        Args:
            out: the output directory (or file, for a one-file study).
            identity: the run's fingerprint: the settings that decide its numbers and its files' digests.
            resume: continue an earlier run in ``out`` whose record has this fingerprint.
            fresh: the content a fresh run's record is written with at once (None: with the first results).

        Raises:
            ValueError: the output cannot be written, another run holds it, the record is damaged, or it was
                written with another fingerprint.
        """
        with self._open(self.check_outputs(out), identity, resume, fresh) as run:
            yield run

    @contextlib.contextmanager
    def _open(self, path: Path, identity: dict, resume: bool, fresh: dict | None) -> Iterator[StudyRun]:
        """:meth:`open` of an output :meth:`check_outputs` has checked."""
        # The lock's journal has removed the temporaries a killed run listed there (never files by their names).
        with output_lock(path, is_dir=self.is_dir) as journal:
            record_path = path / self.record if self.is_dir and self.record is not None else path
            store = ShardStore(path / SHARD_DIR) if self.is_dir else None
            saved, digests = None, {}
            if resume and record_path.is_file():
                saved = read_json_file(record_path, self.what)
                # Other settings are named first (the likelier mistake), then the record's own digest is checked.
                check_identity(record_path, saved.get(FINGERPRINT_KEY), identity)
                if self.sealed:
                    digests = _saved_digests(record_path, saved)
                saved = {k: v for k, v in saved.items() if k not in (FINGERPRINT_KEY, DIGESTS_KEY, RECORD_DIGEST_KEY)}
            elif self.is_dir:
                # Nothing to continue: start clean, so that no file of an earlier run stays beside this run's: the
                # files the journal lists as written by gridnav here (a file it does not list is never removed).
                journal.remove_written()
            run = StudyRun(path, record_path, identity, saved is not None, saved, store, self.sealed, digests,
                           dict(saved or {}))
            if saved is None and fresh is not None:
                run.write_record(fresh)
            yield run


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
    """Runs a study's :class:`Stage` objects as shard tasks, keeping finished shards in its run's store.

    Each shard is written and read back through the run (:meth:`StudyRun.write_file`, :meth:`StudyRun.read_file`),
    so a sealed study's shards are checked against their recorded digests on ``--resume``.

    One executor (``workers``, ``ray_address``: :func:`gridnav.run.parallel.make_executor`) serves every
    :meth:`run`; its workers start at the first task, and end when the runner's ``with`` block does. With
    ``timed``, each saved shard also holds its task's seconds (``__seconds__``), summed per stage in
    :attr:`seconds` whether the shard ran now or was read back.
    """

    def __init__(self, run: StudyRun, workers: int, ray_address: str | None, resume: bool,
                 log: Callable[[str], None] | None, progress: bool, desc: str, timed: bool = False) -> None:
        self.run_ = run
        self.store, self.workers, self.ray_address, self.resume = run.store, workers, ray_address, resume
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
        if not (self.resume and stage.keep):
            return None
        path = self.store.path(stage.name, lo, hi)
        data = self.run_.read_file(path)  # its digest checked against the record's
        if data is None:
            return None
        arrays = read_npz(path, "--resume: shard", data)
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
                    self.run_.write_file(self.store.path(stage.name, lo, hi), npz_bytes(
                        {**arrays, "__seconds__": np.float64(seconds)} if self.timed else arrays))
                found[stage.name][(lo, hi)] = arrays
                if self.timed:
                    self.seconds[stage.name] += seconds
                finished(stage)
                bar.update()
            bar.close()
        return {stage.name: in_order(stage) for stage in stages}


__all__ = [
    "DIGESTS_KEY", "FINGERPRINT_KEY", "PROGRESS_FILE", "RECORD_DIGEST_KEY", "RECORD_LAYOUT", "RESULTS_VERSION",
    "SHARD_DIR", "ShardRunner", "Stage", "Study", "StudyRun", "check_identity", "check_saved", "digest_mismatch",
    "identity_differences",
    "read_json_file", "record_digest", "write_outputs",
]
