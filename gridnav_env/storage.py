"""Safe file writes: a reader never sees a half-written file, and only regular files are ever replaced.

* :func:`atomic_path` writes a temporary file beside the target, flushes it to
  disk (``fsync``), renames it over the target and flushes the directory, so a
  crash leaves the old file or the new one, never a mixture.
* Only a regular file (or nothing) is replaced. A target that is a directory,
  a FIFO, a socket or a device is refused with :class:`UnsafeOutputError`
  before anything is written (:func:`check_output_file`), so ``--out /dev/null``
  cannot turn a device node into a zip file.
* Symlinks are written through: the file a link points to is replaced (in the
  directory where that file lives) and the link stays a link, as a shell's
  ``>`` would do. A link to a directory or a device is refused like the thing
  it points to.
* :func:`output_lock` holds an exclusive ``flock`` on a lock file for the
  length of a run, so a second run into the same output is refused while the
  first runs (:class:`OutputLockedError`). Lock files are left in place
  (removing them would race a run that is just taking the lock).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

try:  # POSIX (Linux, macOS): the run lock is an flock, released by the kernel when a run dies
    import fcntl
except ImportError:  # Windows: outputs are still written atomically, but a second run into one --out is not refused
    fcntl = None


class UnsafeOutputError(ValueError):
    """An output path is not something gridnav may replace (a directory, FIFO, socket, device, or no path)."""


class OutputLockedError(ValueError):
    """Another run holds the lock of an output (the same ``--out``)."""


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "FIFO (named pipe)"),
                       (stat.S_ISSOCK, "socket"), (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device")):
        if test(mode):
            return name
    return "special file"


def _named(label: str, path: str | os.PathLike) -> str:
    return f"{label} {str(path)!r}" if label else repr(str(path))


def _check_parent(target: Path, shown: str) -> None:
    """The nearest existing ancestor of ``target`` must be a directory (``a_file/out.npz`` cannot be made)."""
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UnsafeOutputError(f"{shown} cannot be made: {str(parent)!r} is a file, not a directory")
            return


def check_output_file(path: str | os.PathLike, label: str = "output") -> Path:
    """Check that ``path`` can be written as a regular file, and return where the bytes will go.

    A symlink is followed (its target is what gets replaced). Nothing is created.

    Raises:
        UnsafeOutputError: ``path`` is empty, is (or points to) a directory, FIFO,
            socket or device, or lies under a file.
    """
    if not str(path):
        raise UnsafeOutputError(f"{label or 'the'} path must not be empty")
    target = Path(os.path.realpath(path))
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        try:
            _check_parent(target, _named(label, path))
        except OSError as exc:  # a component over 255 bytes above the file
            raise UnsafeOutputError(f"{_named(label, path)} cannot be used: {exc.strerror or exc}") from None
        return target
    except NotADirectoryError:
        _check_parent(target, _named(label, path))
        raise UnsafeOutputError(f"{_named(label, path)} lies under a file, not a directory") from None
    except OSError as exc:  # a name over 255 bytes (ENAMETOOLONG), a path over PATH_MAX, a loop of links
        raise UnsafeOutputError(f"{_named(label, path)} cannot be used: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        shown = str(path) if str(target) == os.path.abspath(path) else f"{str(path)} -> {target}"
        raise UnsafeOutputError(
            f"{_named(label, shown)} is a {_file_kind(mode)}, not a regular file; gridnav only replaces regular files"
        )
    return target


def check_output_dir(path: str | os.PathLike, label: str = "output directory") -> Path:
    """Check that ``path`` is a directory or can be made one (nothing is created).

    Raises:
        UnsafeOutputError: ``path`` is empty, or it or an ancestor is a file or a special file.
    """
    if not str(path):
        raise UnsafeOutputError(f"{label or 'the'} path must not be empty")
    target = Path(os.path.realpath(path))
    try:
        exists = target.exists()
        if not exists:
            _check_parent(target, _named(label, path))
    except OSError as exc:  # a name over 255 bytes (ENAMETOOLONG), a path over PATH_MAX, a loop of links
        raise UnsafeOutputError(f"{_named(label, path)} cannot be used: {exc.strerror or exc}") from None
    if any(target == root or root in target.parents for root in SYSTEM_DIRS):
        raise UnsafeOutputError(f"{_named(label, path)} lies in {', '.join(map(str, SYSTEM_DIRS))}, the kernel's own "
                                "file systems; choose a directory of your own")
    if exists:
        if not target.is_dir():
            mode = os.stat(target).st_mode
            kind = "regular file" if stat.S_ISREG(mode) else _file_kind(mode)
            raise UnsafeOutputError(f"{_named(label, path)} is a {kind}, not a directory")
        special = _special_entry(target)
        if special is not None:
            raise UnsafeOutputError(f"{_named(label, path)} holds {special}, which is not a regular file or "
                                    "directory (a device directory such as /dev?); gridnav writes only into "
                                    "directories of plain files")
    return target


#: Directories no output may be in (the kernel's pseudo file systems); ``/dev`` is refused by its device nodes.
SYSTEM_DIRS = (Path("/proc"), Path("/sys"))


def _special_entry(directory: Path) -> str | None:
    """The first entry of ``directory`` that is a device, FIFO or socket (not followed through links), or None."""
    try:
        with os.scandir(directory) as entries:
            for entry in entries:
                if entry.is_symlink() or entry.is_dir(follow_symlinks=False) or entry.is_file(follow_symlinks=False):
                    continue
                mode = entry.stat(follow_symlinks=False).st_mode
                return f"{entry.name!r}, a {_file_kind(mode)}"
    except OSError:  # unreadable: the writes that follow say so
        return None
    return None


#: The temporary file of :func:`atomic_path`: ``.NAME.RANDOM.tmpSUFFIX`` (``tempfile.mkstemp``'s 8 characters).
TEMPORARY_FILE = re.compile(r"\..+\.[A-Za-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?")


def remove_stale_temporaries(directory: str | os.PathLike, names: Iterable[str]) -> list[Path]:
    """Remove the temporaries :func:`atomic_path` left in ``directory`` for the files ``names`` (a killed run's).

    Only regular files named as :data:`TEMPORARY_FILE` for one of ``names`` go; returns them.
    """
    directory = Path(directory)
    removed = []
    if not directory.is_dir() or directory.is_symlink():
        return removed
    patterns = [re.compile(re.escape(f".{n}.") + r"[A-Za-z0-9_]{8}\.tmp" + re.escape(Path(n).suffix)) for n in names]
    for f in directory.iterdir():
        if any(p.fullmatch(f.name) for p in patterns) and not f.is_symlink() and f.is_file():
            f.unlink()
            removed.append(f)
    return removed


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # some file systems do not open directories; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; flush it and rename it onto ``path`` on success.

    The temporary file keeps ``path``'s suffix so that writers which append a
    suffix of their own (``numpy.savez`` adds ``.npz``) leave it unchanged. On
    an exception the temporary file is removed and ``path`` is untouched. The
    target is checked before the writer runs and again before the rename
    (:func:`check_output_file`): only a regular file is ever replaced, and a
    symlink's target is replaced, not the link.

    Raises:
        UnsafeOutputError: ``path`` is not something that may be replaced.
    """
    target = check_output_file(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{target.suffix}", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp makes the file private (0600); give it the mode a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        fd = os.open(tmp_path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        check_output_file(path)  # something other than a regular file may have appeared meanwhile
        os.replace(tmp_path, target)
        _fsync_dir(target.parent)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | os.PathLike, obj: object) -> None:
    """Write ``obj`` as indented, key-sorted JSON to ``path`` atomically."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


#: The largest JSON text :func:`loads_json` parses (records, requests, metadata): 64 MiB.
MAX_JSON_BYTES = 64 * 2**20

#: The deepest nesting of arrays and objects :func:`loads_json` accepts; gridnav's own files nest at most 8 deep.
MAX_JSON_DEPTH = 64


def _json_depth_exceeds(obj: object, limit: int) -> bool:
    """Whether ``obj`` nests lists and dicts deeper than ``limit`` (an explicit stack: no recursion)."""
    stack = [(obj, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, (list, dict)):
            if depth > limit:
                return True
            stack.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict) else item))
    return False


def loads_json(data: str | bytes, what: str, *, max_bytes: int = MAX_JSON_BYTES,
               max_depth: int = MAX_JSON_DEPTH) -> object:
    """Parse JSON text from an outside source with bounded size and depth; every failure is one ``ValueError``.

    ``what`` names the source in the message (a file, a request). Text over
    ``max_bytes``, nesting over ``max_depth``, bytes that are not UTF-8 and text
    that is not JSON are all refused the same way, so a caller needs one
    ``except ValueError`` (a nesting deep enough to exhaust Python's stack is
    caught here as well, never raised as ``RecursionError``).
    """
    size = len(data)
    if size > max_bytes:
        raise ValueError(f"{what} is too large to be gridnav's JSON ({size:,} bytes; at most {max_bytes:,})")
    try:
        obj = json.loads(data)
    except RecursionError:
        raise ValueError(f"{what} is not valid JSON (nested deeper than {max_depth} levels)") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except ValueError as exc:  # json.JSONDecodeError
        raise ValueError(f"{what} is not valid JSON ({exc})") from None
    if _json_depth_exceeds(obj, max_depth):
        raise ValueError(f"{what} is not valid JSON (nested deeper than {max_depth} levels)")
    return obj


def read_json(path: str | os.PathLike, what: str = "file", *, max_bytes: int = MAX_JSON_BYTES,
              max_depth: int = MAX_JSON_DEPTH) -> object:
    """:func:`loads_json` of a file's bytes; ``ValueError`` names the file (also when it cannot be read)."""
    shown = f"{what} {str(path)!r}" if what else repr(str(path))
    try:
        size = os.stat(path).st_size
        if size > max_bytes:
            raise ValueError(f"{shown} is too large to be gridnav's JSON ({size:,} bytes; at most {max_bytes:,})")
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"{shown} cannot be read ({exc.strerror or exc})") from None
    return loads_json(data, shown, max_bytes=max_bytes, max_depth=max_depth)


def lock_path_for(path: str | os.PathLike, is_dir: bool) -> Path:
    """The lock file of an output: ``DIR/.gridnav.lock`` for a directory, ``PARENT/.NAME.lock`` for a file."""
    target = Path(os.path.realpath(path))
    return target / ".gridnav.lock" if is_dir else target.with_name(f".{target.name}.lock")


@contextlib.contextmanager
def output_lock(path: str | os.PathLike, is_dir: bool) -> Iterator[Path]:
    """Hold an exclusive lock on the output ``path`` (a directory or a file) for the block.

    The lock is an ``fcntl.flock`` on :func:`lock_path_for`'s file, released when
    the block ends or the process dies. Directories are created as needed.

    Raises:
        OutputLockedError: another process holds the lock.
        UnsafeOutputError: ``path`` cannot be an output of that kind.
    """
    if is_dir:
        check_output_dir(path)
    else:
        check_output_file(path)
    lock = lock_path_for(path, is_dir)
    lock.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputLockedError(
                f"another gridnav run is writing to {str(path)!r} (it holds {str(lock)!r}); "
                "wait for it to finish or choose another --out"
            ) from None
        yield lock
    finally:
        os.close(fd)  # closing the descriptor releases the flock


__all__ = [
    "MAX_JSON_BYTES", "MAX_JSON_DEPTH", "OutputLockedError", "SYSTEM_DIRS", "TEMPORARY_FILE", "UnsafeOutputError", "atomic_path", "check_output_dir",
    "check_output_file", "loads_json", "lock_path_for", "output_lock", "read_json", "remove_stale_temporaries", "write_json_atomic",
    "write_text_atomic",
]
