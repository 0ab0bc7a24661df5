"""Scale-out of the experiments: shard tasks run here, in worker processes, or on a Ray cluster.

A long run (``gridnav reproduce``, ``gridnav robustness``) splits its work
into *shard tasks*: a picklable module-level function and its arguments,
each covering a range of the test maps (or, for work that draws from one
random stream in map order, all of them). An :class:`Executor` maps the
function over the tasks and yields each result as it is ready:

* :class:`InProcessExecutor` (``--workers 1``, the default): one after the
  other in this process, with its torch threads as they are;
* :class:`ProcessExecutor` (``--workers N``): ``N`` worker processes of this
  machine (``spawn``), one torch thread each;
* :class:`RayExecutor` (``--ray-address ADDRESS``): tasks of one CPU each on an
  existing Ray cluster, or on one started here for the run (``local``); the
  optional extra ``pip install "gridnav[ray]"``.

Every outcome of these experiments depends on its own map alone (the fused
value-iteration kernel computes each map in its own vector lane; the gradient
and the detector give the same bits whatever the batch), so the results that
the caller merges in map order are the same, byte for byte, however the maps
were sharded and wherever the shards ran. Finished shards are written
atomically to the output directory (:class:`ShardStore`), so ``--resume``
skips them, with any executor.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
import os
import re
import socket
import time
import zipfile
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np
import torch

from gridnav_env.checks import check_int
from gridnav_env.storage import atomic_path

from ..cli.settings import check_ray_address, check_workers

try:  # the optional extra "ray"
    import ray
    from ray.exceptions import LocalRayletDiedError, NodeDiedError, RayTaskError, WorkerCrashedError
except ImportError:  # pragma: no cover - exercised through the monkeypatched name in the tests
    ray = None
    RayTaskError = None
    LocalRayletDiedError = NodeDiedError = WorkerCrashedError = None

#: How to install Ray, for the error of ``--ray-address`` without it.
RAY_INSTALL = 'pip install "gridnav[ray]"'

#: Seconds to wait for a Ray cluster's address (``--ray-address HOST:PORT``) to answer before ``ray.init``, which
#: has no timeout of its own and waits past 10 minutes on a port where nothing listens; a cluster on the network
#: answers in well under a second, so 10 s is a wide margin.
RAY_CONNECT_SECONDS = 10.0

#: Tasks kept in flight per worker: enough to keep every worker busy, few enough that the arguments of a long
#: list of tasks are not all built at once.
IN_FLIGHT_PER_WORKER = 2


class WorkerDiedError(OSError):
    """A worker process or a Ray node died under a run (killed, or out of memory); its finished shards are kept."""


def _worker_died(exc: BaseException) -> WorkerDiedError:
    first = (str(exc).strip().splitlines() or [""])[0][:200]
    return WorkerDiedError(f"a worker died under the run ({type(exc).__name__}{': ' + first if first else ''}; "
                           "killed, or out of memory?); the finished shards are kept: rerun the same command with "
                           "--resume to continue")


#: The most maps a shard may hold (a shard is one task's work; its arrays are held in memory at once).
MAX_SHARD_MAPS = 1_000_000


def check_shard_maps(shard_maps: object, label: str = "shard_maps") -> int:
    """``shard_maps`` as a positive int of at most :data:`MAX_SHARD_MAPS`, or ``ValueError`` naming ``label``."""
    check_int(label, shard_maps, minimum=1, maximum=MAX_SHARD_MAPS, note="maps per shard")
    return int(shard_maps)


def shard_bounds(maps: int, shard_maps: int) -> list[tuple[int, int]]:
    """``[(lo, hi), ...]``: maps ``0..maps`` in consecutive shards of ``shard_maps`` (the last may be shorter)."""
    check_shard_maps(shard_maps)
    return [(lo, min(lo + shard_maps, maps)) for lo in range(0, maps, shard_maps)]


def _init_worker() -> None:
    """A worker process or Ray task: one torch thread (and so one thread of the fused kernel), one core."""
    torch.set_num_threads(1)


def _timed(fn: Callable[..., Any], args: tuple) -> tuple[Any, float]:
    """``fn(*args)`` and its wall-clock seconds (in the worker)."""
    started = time.perf_counter()
    return fn(*args), time.perf_counter() - started


def _ray_task(fn: Callable[..., Any], args: tuple) -> tuple[Any, float]:
    """The body of every Ray task."""
    _init_worker()
    return _timed(fn, args)


class Executor:
    """Maps a shard-task function over its tasks; results come back as each task ends (see the module docstring).

    Attributes:
        workers: tasks that run at once.
    """

    workers: int = 1

    def describe(self) -> str:
        """Where the tasks run, for the log."""
        raise NotImplementedError

    def imap_unordered(self, fn: Callable[..., Any], tasks: Iterable[tuple]) -> Iterator[tuple[int, Any, float]]:
        """``(i, fn(*tasks[i]), seconds)`` for every task, in the order they end.

        ``tasks`` is consumed lazily, at most a few tasks per worker ahead. An exception of a task is raised here
        as it was raised there; the tasks still running are abandoned.
        """
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers (a Ray instance this executor started is shut down)."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcessExecutor(Executor):
    """Every task in this process, one after the other (``--workers 1``)."""

    def describe(self) -> str:
        return "this process"

    def imap_unordered(self, fn, tasks):
        for i, args in enumerate(tasks):
            result, seconds = _timed(fn, args)
            yield i, result, seconds


class _BoundedExecutor(Executor):
    """Keeps at most :data:`IN_FLIGHT_PER_WORKER` tasks per worker submitted; subclasses submit and wait."""

    #: The exceptions that mean a worker died (not that a task failed).
    _died: tuple[type[BaseException], ...] = ()

    def _submit(self, fn, args) -> Any:
        raise NotImplementedError

    def _wait(self, pending: list) -> list:
        """Those of ``pending`` that have ended (at least one)."""
        raise NotImplementedError

    def _result(self, handle) -> tuple[Any, float]:
        raise NotImplementedError

    def _cancel(self, pending: list) -> None:
        pass

    def imap_unordered(self, fn, tasks):
        it = enumerate(tasks)
        index: dict[Any, int] = {}
        limit = max(1, self.workers * IN_FLIGHT_PER_WORKER)
        exhausted = False
        try:
            while True:
                while not exhausted and len(index) < limit:
                    nxt = next(it, None)
                    if nxt is None:
                        exhausted = True
                        break
                    index[self._submit(fn, nxt[1])] = nxt[0]
                if not index:
                    return
                try:
                    ended = self._wait(list(index))
                except self._died as exc:  # a worker killed under the run: one line, and --resume continues
                    raise _worker_died(exc) from None
                for handle in ended:
                    i = index.pop(handle)
                    try:
                        result, seconds = self._result(handle)
                    except self._died as exc:
                        raise _worker_died(exc) from None
                    yield i, result, seconds
        finally:
            if index:
                self._cancel(list(index))


class ProcessExecutor(_BoundedExecutor):
    """``workers`` processes of this machine (``--workers N``), started with ``spawn``, one torch thread each."""

    _died = (BrokenProcessPool,)

    def __init__(self, workers: int) -> None:
        self.workers = check_workers(workers)
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_worker)

    def describe(self) -> str:
        return f"{self.workers} worker processes"

    def _submit(self, fn, args) -> Future:
        return self._pool.submit(_timed, fn, args)

    def _wait(self, pending):
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return [f for f in pending if f in done]  # in submission order: the same order on every run

    def _result(self, handle):
        return handle.result()

    def _cancel(self, pending):
        for f in pending:
            f.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:  # an error or Ctrl-C: do not wait for the tasks still running
            self._pool.shutdown(wait=False, cancel_futures=True)


def probe_ray_address(address: str, timeout: float = RAY_CONNECT_SECONDS) -> None:
    """Check that something listens at ``[ray://]HOST:PORT`` within ``timeout`` seconds (``local`` and ``auto``
    pass: Ray finds those itself).

    Raises:
        ValueError: nothing answered there in time; the message names the address and the limit.
    """
    if address in ("local", "auto"):
        return
    host, port = address.removeprefix("ray://").rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:  # refused, unreachable, unknown host, or no answer in time
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or type(exc).__name__)
        raise ValueError(f"--ray-address {address}: no Ray cluster answered there within {timeout:g} s ({reason}; "
                         "RAY_CONNECT_SECONDS); start one (ray start --head) or check the address") from None


class RayExecutor(_BoundedExecutor):
    """Tasks of one CPU each on a Ray cluster (``--ray-address``).

    ``address`` ``"local"`` starts a Ray instance on this machine with ``num_cpus`` CPUs (default: all) and shuts it
    down on :meth:`close`; any other address connects to a running cluster (``ray.init(address=...)``), whose CPUs
    all take tasks. Where Ray is already initialised in this process (a test, a notebook) it is used as it is.
    Every node must have the same gridnav installed, and any checkpoint file a run names at the same path.

    Raises:
        ValueError: Ray is not installed (the message says how to install it), the address is malformed, or no
            cluster answers there.
    """

    def __init__(self, address: str, num_cpus: int | None = None) -> None:
        check_ray_address(address, "--ray-address")
        if ray is None:
            raise ValueError(f"--ray-address {address} needs Ray, the optional extra 'ray': {RAY_INSTALL}")
        self.address = address
        self._started = False
        if not ray.is_initialized():
            probe_ray_address(address)  # ray.init would wait without end where nothing listens
            options = dict(include_dashboard=False, logging_level="ERROR", log_to_driver=False)
            try:
                if address == "local":
                    ray.init(num_cpus=num_cpus, **options)
                else:
                    ray.init(address=address, **options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ValueError(f"--ray-address {address}: no Ray cluster could be reached ({exc})") from None
            self._started = True
        self._remote = ray.remote(num_cpus=1)(_ray_task)
        self._died = tuple(e for e in (LocalRayletDiedError, NodeDiedError, WorkerCrashedError) if e is not None)
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))

    def describe(self) -> str:
        return f"Ray ({self.address}, {self.workers} CPUs)"

    def _submit(self, fn, args):
        return self._remote.remote(fn, args)

    def _wait(self, pending):
        done, _ = ray.wait(pending, num_returns=1)
        return done

    def _result(self, handle):
        try:
            return ray.get(handle)
        except RayTaskError as exc:  # the task's own exception, without Ray's wrapping
            cause = getattr(exc, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from None
            raise

    def _cancel(self, pending):
        for ref in pending:
            ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started and ray.is_initialized():
            ray.shutdown()
        self._started = False


def make_executor(workers: int = 1, ray_address: str | None = None) -> Executor:
    """The executor of ``--workers`` and ``--ray-address`` (see the module docstring).

    With ``ray_address``, ``workers`` is the CPUs of a ``local`` Ray instance (1, the default, means all the
    cores here); an existing cluster uses all of its CPUs.
    """
    workers = check_workers(workers, "--workers")
    if ray_address is not None:
        return RayExecutor(ray_address, num_cpus=None if workers == 1 else workers)
    return InProcessExecutor() if workers == 1 else ProcessExecutor(workers)


# -- arrays on disk ----------------------------------------------------------------------
def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """``arrays`` as the bytes of a compressed ``.npz`` (``numpy.load`` reads it), the same bytes every time.

    ``numpy.savez_compressed`` stamps each member with the time of writing; here every member has the zip
    format's first date, and the members are in the order of ``arrays``.
    """
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    return buffer.getvalue()


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`gridnav_env.storage.atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """``arrays`` as a compressed ``.npz`` (:func:`npz_bytes`), written atomically."""
    write_bytes_atomic(path, npz_bytes(arrays))


def read_npz(path: str | os.PathLike, what: str, data: bytes | None = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file (or of its bytes ``data``, already read); ``ValueError`` names it (``what``)
    when it is damaged."""
    try:
        with np.load(io.BytesIO(data) if data is not None else path, allow_pickle=False) as arrays:
            return {name: arrays[name] for name in arrays.files}
    except Exception as exc:  # a truncated zip, random bytes, a pickled object
        raise ValueError(f"{what} {str(path)!r} is damaged ({type(exc).__name__}: {exc}); "
                         "remove it or drop --resume") from None


#: The name of a finished shard's file in its stage's directory.
SHARD_FILE = re.compile(r"\d{6}-\d{6}\.npz")


class ShardStore:
    """The finished shards of a run: ``ROOT/<stage>/<lo>-<hi>.npz``, one file of arrays per shard, written atomically.

    ``stage`` names a piece of the work (a unit of the experiment, one agent's clean runs, ...): letters, digits
    and ``-_.=`` only; ``lo``, ``hi`` the shard's maps.
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def path(self, stage: str, lo: int, hi: int) -> Path:
        if not re.fullmatch(r"[A-Za-z0-9_.=-]+", stage) or stage.startswith("."):
            raise ValueError(f"a shard stage is letters, digits and -_.= only, got {stage!r}")
        return self.root / stage / f"{lo:06d}-{hi:06d}.npz"

    def save(self, stage: str, lo: int, hi: int, arrays: dict[str, np.ndarray]) -> None:
        write_npz(self.path(stage, lo, hi), arrays)

    def load(self, stage: str, lo: int, hi: int) -> dict[str, np.ndarray] | None:
        """The arrays of a finished shard, or None when it has not been written."""
        path = self.path(stage, lo, hi)
        return read_npz(path, "--resume: shard") if path.is_file() else None

    def remove_stage(self, stage: str) -> None:
        """Delete a stage's shard files (once the caller has merged and saved them)."""
        directory = self.root / stage
        if directory.is_dir() and not directory.is_symlink():
            for f in directory.glob("*.npz"):
                f.unlink()
            for empty in (directory, self.root):  # the store's directory goes too once it is empty
                try:
                    empty.rmdir()
                except OSError:  # something else is there: leave it
                    break

    def clear(self) -> None:
        """Delete every shard of an earlier run (a fresh run starts without them).

        Only the store's own shard files go: ``STAGE/LO-HI.npz`` (:data:`SHARD_FILE`), and then the directories
        left empty. A file of anyone else's stays, with its directory; a link is not followed (a store that is a
        link is unlinked, its target left as it is). Temporaries are never removed here by their names: a killed
        run's are those its output's journal lists (:func:`gridnav_env.storage.output_lock`).
        """
        if self.root.is_symlink():
            self.root.unlink()
        self._remove(SHARD_FILE)

    def _remove(self, *patterns: re.Pattern) -> None:
        """Delete the store's files named as one of ``patterns``, and the directories that are then empty."""
        if self.root.is_symlink() or not self.root.is_dir():
            return
        for directory in self.root.iterdir():
            if (directory.is_symlink() or not directory.is_dir()
                    or not re.fullmatch(r"[A-Za-z0-9_.=-]+", directory.name)):
                continue
            for f in directory.iterdir():
                if not f.is_symlink() and f.is_file() and any(p.fullmatch(f.name) for p in patterns):
                    f.unlink()
            with contextlib.suppress(OSError):  # something else is there: leave it
                directory.rmdir()
        with contextlib.suppress(OSError):
            self.root.rmdir()


__all__ = [
    "RAY_CONNECT_SECONDS", "RAY_INSTALL", "Executor", "InProcessExecutor", "ProcessExecutor", "RayExecutor",
    "MAX_SHARD_MAPS", "ShardStore", "WorkerDiedError", "check_shard_maps",
    "make_executor", "npz_bytes",
    "probe_ray_address", "read_npz", "shard_bounds", "write_bytes_atomic", "write_npz",
]
