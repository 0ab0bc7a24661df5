"""Safe file writes: a reader never sees a half-written file, and only gridnav's own regular files are replaced.

* :func:`atomic_path` writes a temporary file beside the target, flushes it to
  disk (``fsync``), renames it over the target and flushes the directory, so a
  crash leaves the old file or the new one, never a mixture.
* Every writer resolves its output once through :func:`check_output_file` (a
  file) or :func:`check_output_dir` (a directory) before anything is written:

  - only a regular file (or nothing) is replaced: a directory, a FIFO, a socket
    or a device is refused with :class:`UnsafeOutputError`, so ``--out /dev/null``
    cannot turn a device node into a zip file;
  - a symbolic link is refused, never followed: ``--out LINK`` does not replace
    the file the link points to (nor write into the directory it points to);
  - the path must carry the suffix of what the command writes (``suffixes``);
  - an existing file is replaced only when it is the kind of file the command
    writes (``kind``, by default the kind of the path's suffix, :data:`SUFFIX_KINDS`):
    a JSON object, an ``.npz`` archive, a torch file, an SB3 zip, a PNG, text. A
    file of another kind (``generate --out model.pt`` over a checkpoint) is refused
    naming it. An empty file holds nothing to lose and may be replaced;
  - an output file whose directory is in ``/dev``, ``/proc`` or ``/sys`` or holds
    device nodes is refused.
* Temporaries are named ``.NAME.<pid>-<random>.tmpSUFFIX``: a name only this
  write could have made. Nothing is ever deleted by its name's pattern.
* :func:`output_lock` holds an exclusive ``flock`` on a lock file for the
  length of a run, so a second run into the same output is refused while the
  first runs (:class:`OutputLockedError`). Lock files are left in place
  (removing them would race a run that is just taking the lock). The lock file
  is also the run's journal (:class:`OutputJournal`): while the lock is held,
  every :func:`atomic_path` write under the output records its temporary before
  making it and its file once it is written. The next run into that output
  removes the temporaries the journal lists (a killed run's), and a fresh study
  run removes the files it lists (:meth:`OutputJournal.remove_written`); a file
  no journal lists is never removed.
"""

from __future__ import annotations

import codecs
import contextlib
import json
import os
import secrets
import stat
import threading
import zipfile
from pathlib import Path
from typing import Callable, Iterator

try:  # POSIX (Linux, macOS): the run lock is an flock, released by the kernel when a run dies
    import fcntl
except ImportError:  # Windows: outputs are still written atomically, but a second run into one --out is not refused
    fcntl = None


class UnsafeOutputError(ValueError):
    """An output path is not something gridnav may replace (a link, a directory, FIFO, socket, device, a file of
    another kind, a wrong suffix, or no path)."""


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


def _refuse_link(path: str | os.PathLike, shown: str) -> None:
    """Refuse ``path`` when it is a symbolic link (a link is never followed by a write)."""
    try:
        is_link = stat.S_ISLNK(os.lstat(path).st_mode)
    except OSError:  # absent, or not reachable: the checks that follow say why
        return
    if is_link:
        raise UnsafeOutputError(f"{shown} is a symbolic link (to {os.readlink(path)!r}); gridnav never writes "
                                "through links: give the real path or another --out")


#: Directories no output may be in (the kernel's pseudo file systems); ``/dev`` is refused by its device nodes.
SYSTEM_DIRS = (Path("/proc"), Path("/sys"))

#: Directories no output file may be written into: :data:`SYSTEM_DIRS` and ``/dev``.
DEVICE_DIRS = (Path("/dev"), *SYSTEM_DIRS)


def _special_entry(directory: Path, devices_only: bool = False) -> str | None:
    """The first entry of ``directory`` that is a device, FIFO or socket (only a device with ``devices_only``;
    not followed through links), or None."""
    try:
        with os.scandir(directory) as entries:
            for entry in entries:
                if entry.is_symlink() or entry.is_dir(follow_symlinks=False) or entry.is_file(follow_symlinks=False):
                    continue
                mode = entry.stat(follow_symlinks=False).st_mode
                if devices_only and not (stat.S_ISCHR(mode) or stat.S_ISBLK(mode)):
                    continue
                return f"{entry.name!r}, a {_file_kind(mode)}"
    except OSError:  # unreadable: the writes that follow say so
        return None
    return None


def _check_file_parent(target: Path, shown: str) -> None:
    """Refuse an output file whose directory is (in) ``/dev``, ``/proc``, ``/sys`` or holds device nodes."""
    parent = target.parent
    if any(parent == root or root in parent.parents for root in DEVICE_DIRS):
        raise UnsafeOutputError(f"{shown} lies in {', '.join(map(str, DEVICE_DIRS))}, the kernel's own file "
                                "systems; choose a directory of your own")
    if parent.is_dir():
        special = _special_entry(parent, devices_only=True)
        if special is not None:
            raise UnsafeOutputError(f"{shown} lies in {str(parent)!r}, which holds {special} (a device directory "
                                    "such as /dev?); gridnav writes only into directories of plain files")


# -- the kinds of files gridnav writes -----------------------------------------------------------------------
def _zip_names(path: Path) -> list[str] | None:
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.namelist()
    except (OSError, zipfile.BadZipFile, ValueError, EOFError):
        return None


def _is_json_object(path: Path) -> bool:
    try:
        return isinstance(read_json(path, ""), dict)
    except ValueError:
        return False


def _is_npz(path: Path) -> bool:
    names = _zip_names(path)
    return bool(names) and all(n.endswith(".npy") for n in names)


def _is_map_dataset(path: Path) -> bool:
    names = _zip_names(path)
    return bool(names) and "metadata.npy" in names and "obstacles.npy" in names


def _is_torch_file(path: Path) -> bool:
    names = _zip_names(path)
    return bool(names) and any(n == "data.pkl" or n.endswith("/data.pkl") for n in names)


def _is_sb3_zip(path: Path) -> bool:
    names = _zip_names(path)
    return bool(names) and "data" in names


def _head(path: Path, n: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError:
        return b""


def _is_png(path: Path) -> bool:
    return _head(path, 8) == b"\x89PNG\r\n\x1a\n"


def _is_text(path: Path) -> bool:
    head = _head(path, 1 << 16)
    if not head or b"\0" in head:
        return False
    try:
        codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
    except UnicodeDecodeError:
        return False
    return True


#: The kinds of file an output may be (the name used in messages) and the check that an existing file is one.
FILE_KINDS: dict[str, Callable[[Path], bool]] = {
    "JSON": _is_json_object,
    "npz": _is_npz,
    "map dataset": _is_map_dataset,
    "torch": _is_torch_file,
    "SB3 model": _is_sb3_zip,
    "PNG": _is_png,
    "text": _is_text,
}

#: The kind of an output by its suffix, when its writer names none; a file of another suffix is checked for
#: nothing but being a regular file.
SUFFIX_KINDS = {
    ".json": "JSON", ".npz": "npz", ".pt": "torch", ".pth": "torch", ".state": "torch", ".zip": "SB3 model",
    ".png": "PNG", ".csv": "text", ".md": "text", ".jsonl": "text", ".txt": "text", ".log": "text",
}


def _check_suffix(name: str, suffixes: tuple[str, ...] | None, shown: str) -> None:
    if suffixes is not None and not any(name.endswith(s) for s in suffixes):
        raise UnsafeOutputError(f"{shown} must end in {' or '.join(suffixes)}, the file this command writes")


def check_output_file(path: str | os.PathLike, label: str = "output", *, suffixes: tuple[str, ...] | None = None,
                      kind: str | None = None, existing: bool = True) -> Path:
    """Check that ``path`` can be written as a regular file, and return where the bytes will go.

    Nothing is created and nothing is followed: the returned path is ``path``
    with its directory resolved (``os.path.realpath``) and its own name kept.

    Args:
        path: the output file.
        label: how messages name it (``--out``).
        suffixes: the suffixes the file may have (``(".npz",)``); None: any.
        kind: the kind of file the writer writes (a key of :data:`FILE_KINDS`); None: the kind of the path's
            suffix (:data:`SUFFIX_KINDS`). An existing file of another kind is refused.
        existing: check what an existing file holds (False: only that it is a regular file).

    Raises:
        UnsafeOutputError: ``path`` is empty, a symbolic link, is a directory, FIFO, socket or device, lies under
            a file or in a device directory, lacks the suffix, or is an existing file of another kind.
    """
    if not str(path):
        raise UnsafeOutputError(f"{label or 'the'} path must not be empty")
    shown = _named(label, path)
    name = Path(path).name
    if kind is not None and kind not in FILE_KINDS:
        raise ValueError(f"kind must be one of {', '.join(FILE_KINDS)}, got {kind!r}")
    _refuse_link(path, shown)
    try:
        target = Path(os.path.realpath(os.path.dirname(os.path.abspath(path)))) / name
        mode = os.lstat(target).st_mode
    except FileNotFoundError:
        try:
            _check_parent(target, shown)
            _check_file_parent(target, shown)
        except OSError as exc:  # a component over 255 bytes above the file
            raise UnsafeOutputError(f"{shown} cannot be used: {exc.strerror or exc}") from None
        _check_suffix(name, suffixes, shown)
        return target
    except NotADirectoryError:
        _check_parent(target, shown)
        raise UnsafeOutputError(f"{shown} lies under a file, not a directory") from None
    except OSError as exc:  # a name over 255 bytes (ENAMETOOLONG), a path over PATH_MAX, a loop of links
        raise UnsafeOutputError(f"{shown} cannot be used: {exc.strerror or exc}") from None
    if stat.S_ISLNK(mode):  # its directory was a link to one that holds a link of that name
        _refuse_link(target, shown)
    if not stat.S_ISREG(mode):
        raise UnsafeOutputError(
            f"{shown} is a {_file_kind(mode)}, not a regular file; gridnav only replaces regular files"
        )
    _check_file_parent(target, shown)
    _check_suffix(name, suffixes, shown)
    kind = kind if kind is not None else SUFFIX_KINDS.get(Path(name).suffix.lower())
    if existing and kind is not None and os.lstat(target).st_size > 0 and not _journal_wrote(target) \
            and not FILE_KINDS[kind](target):
        raise UnsafeOutputError(f"{shown} exists and is not a gridnav {kind} file; remove it or choose another "
                                "--out")
    return target


def check_output_dir(path: str | os.PathLike, label: str = "output directory") -> Path:
    """Check that ``path`` is a directory or can be made one (nothing is created).

    Raises:
        UnsafeOutputError: ``path`` is empty or a symbolic link, or it or an ancestor is a file or a special file.
    """
    if not str(path):
        raise UnsafeOutputError(f"{label or 'the'} path must not be empty")
    _refuse_link(os.path.normpath(path), _named(label, path))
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


# -- the journal of a locked run -----------------------------------------------------------------------------
#: The entry that marks a lock file's content as a gridnav run journal.
JOURNAL_KEY = "gridnav_run_journal"


def _inside(root: Path, rel: object) -> Path | None:
    """``root / rel`` for a relative path ``rel`` without ``..`` (a journal's entry), else None."""
    if not isinstance(rel, str) or not rel or rel.startswith("/") or "\\" in rel:
        return None
    parts = rel.split("/")
    if any(p in ("", ".", "..") for p in parts):
        return None
    return root.joinpath(*parts)


def _remove_regular(path: Path) -> bool:
    """Unlink ``path`` when it is a regular file reached without links; whether it went."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return False
    if not stat.S_ISREG(mode) or path.parent.resolve() != Path(os.path.abspath(path.parent)):
        return False  # a link, or in a directory reached through one
    path.unlink()
    return True


class OutputJournal:
    """The record of a locked run's writes under its output (kept in the output's lock file).

    ``written``: the files written by the runs of this output so far (kept across ``--resume``);
    ``temporaries``: the temporaries a write has made and not yet renamed. Entries are paths relative to
    :attr:`root` (the output directory, or an output file's directory).
    """

    def __init__(self, root: Path, lock: Path, fd: int, given: Path) -> None:
        self.root, self.lock, self.fd, self.given = root, lock, fd, given
        self.written: dict[str, None] = {}
        self.temporaries: dict[str, None] = {}
        self.previous_written: list[str] = []
        self.removed_temporaries: list[Path] = []

    # the journal on disk
    def _read(self) -> dict:
        try:
            size = os.fstat(self.fd).st_size
            data = os.pread(self.fd, min(size, MAX_JSON_BYTES), 0) if size else b""
            saved = loads_json(data, "journal") if data else {}
        except (OSError, ValueError):
            return {}
        if not isinstance(saved, dict) or saved.get(JOURNAL_KEY) != 1:
            return {}
        return saved

    def _save(self) -> None:
        data = json.dumps({JOURNAL_KEY: 1, "written": list(self.written), "temporaries": list(self.temporaries)},
                          sort_keys=True).encode()
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, data, 0)

    def _start(self) -> None:
        """Take over the journal a previous run left: remove its temporaries, keep its files' names."""
        saved = self._read()
        for rel in saved.get("temporaries", []) if isinstance(saved.get("temporaries"), list) else []:
            path = _inside(self.root, rel)
            if path is not None and _remove_regular(path):
                self.removed_temporaries.append(path)
        written = saved.get("written", [])
        self.previous_written = [r for r in written if isinstance(r, str)] if isinstance(written, list) else []
        self.written = dict.fromkeys(self.previous_written)
        if saved or self.removed_temporaries:
            self._save()

    # what the run writes
    def relative(self, path: Path) -> str | None:
        """``path`` relative to the root (checking no directory in between is a link), or None when outside."""
        path = Path(os.path.abspath(path))
        for root in (self.given, self.root):
            if root in path.parents:
                rel = path.relative_to(root)
                for i in range(1, len(rel.parts)):
                    _refuse_link(root.joinpath(*rel.parts[:i]), repr(str(root.joinpath(*rel.parts[:i]))))
                return rel.as_posix()
        return None

    def note_temporary(self, rel: str) -> None:
        self.temporaries[rel] = None
        self._save()

    def note_done(self, rel_tmp: str, rel_target: str | None) -> None:
        self.temporaries.pop(rel_tmp, None)
        if rel_target is not None:
            self.written[rel_target] = None
        self._save()

    def wrote(self, path: Path) -> bool:
        """Whether ``path`` is a file this output's runs recorded writing."""
        rel = self.relative(path)
        return rel is not None and rel in self.written

    def remove_written(self, keep: Callable[[str], bool] = lambda rel: False) -> list[Path]:
        """Remove the files the journal lists as written (a fresh run's clean start), but those ``keep`` names,
        and the directories under the root they leave empty. Only regular files reached without links go;
        returns them."""
        removed = []
        for rel in list(self.written):
            if keep(rel):
                continue
            path = _inside(self.root, rel)
            if path is not None and _remove_regular(path):
                removed.append(path)
                parent = path.parent
                while parent != self.root and self.root in parent.parents:
                    try:
                        parent.rmdir()
                    except OSError:  # something else is there: leave it
                        break
                    parent = parent.parent
            del self.written[rel]
        self._save()
        return removed


def journal_written(path: str | os.PathLike, is_dir: bool) -> set[str]:
    """The files the journal of the output ``path`` lists as written (read without taking its lock; empty when
    there is none): files of gridnav's that :func:`check_output_file` need not look inside."""
    try:
        lock = lock_path_for(path, is_dir)
        fd = os.open(lock, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return set()
    try:
        written = OutputJournal(lock.parent, lock, fd, lock.parent)._read().get("written", [])
    finally:
        os.close(fd)
    return {r for r in written if isinstance(r, str)} if isinstance(written, list) else set()


_JOURNALS: list[OutputJournal] = []
_JOURNALS_LOCK = threading.Lock()


def _active_journals(path: Path) -> list[tuple[OutputJournal, str]]:
    with _JOURNALS_LOCK:
        journals = list(_JOURNALS)
    return [(j, rel) for j in journals if (rel := j.relative(path)) is not None]


def _journal_wrote(path: Path) -> bool:
    with _JOURNALS_LOCK:
        journals = list(_JOURNALS)
    return any(j.wrote(path) for j in journals)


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


def temporary_name(target: str | os.PathLike) -> str:
    """The name of a temporary of ``target``: ``.NAME.<pid>-<random>.tmpSUFFIX``, one only this write makes."""
    target = Path(target)
    return f".{target.name}.{os.getpid()}-{secrets.token_hex(6)}.tmp{target.suffix}"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffixes: tuple[str, ...] | None = None, kind: str | None = None,
                label: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; flush it and rename it onto ``path`` on success.

    The temporary file keeps ``path``'s suffix so that writers which append a
    suffix of their own (``numpy.savez`` adds ``.npz``) leave it unchanged. On
    an exception the temporary file is removed and ``path`` is untouched. The
    target is checked before the writer runs (:func:`check_output_file` with
    ``suffixes`` and ``kind``) and again before the rename: only a regular file
    is ever replaced, and a symbolic link is refused, never followed. Under a
    locked output (:func:`output_lock`) the temporary and the file are recorded
    in its journal.

    Raises:
        UnsafeOutputError: ``path`` is not something that may be replaced.
    """
    target = check_output_file(path, label, suffixes=suffixes, kind=kind)
    journals = _active_journals(Path(path))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = target.with_name(temporary_name(target))
    noted = []
    for journal, rel in journals:
        rel_tmp = (Path(rel).parent / tmp_path.name).as_posix()
        journal.note_temporary(rel_tmp)
        noted.append((journal, rel_tmp, rel))
    done = False
    try:
        # O_EXCL: a new file, never an existing one nor a link's target; the mode a plain open() would give.
        os.close(os.open(tmp_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o666))
        yield tmp_path
        fd = os.open(tmp_path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        check_output_file(path, label, existing=False)  # something other than a regular file may have appeared
        os.replace(tmp_path, target)
        done = True
        _fsync_dir(target.parent)
    finally:
        if os.path.lexists(tmp_path):
            tmp_path.unlink()
        for journal, rel_tmp, rel in noted:
            journal.note_done(rel_tmp, rel if done else None)


def write_text_atomic(path: str | os.PathLike, text: str, **check: object) -> None:
    """Write ``text`` to ``path`` atomically (``check``: :func:`atomic_path`'s ``suffixes``, ``kind``, ``label``)."""
    with atomic_path(path, **check) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | os.PathLike, obj: object, **check: object) -> None:
    """Write ``obj`` as indented, key-sorted JSON to ``path`` atomically (``check``: as :func:`write_text_atomic`)."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n", **check)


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
    target = Path(os.path.realpath(path)) if is_dir else Path(os.path.realpath(os.path.dirname(
        os.path.abspath(path)))) / Path(path).name
    return target / ".gridnav.lock" if is_dir else target.with_name(f".{target.name}.lock")


@contextlib.contextmanager
def output_lock(path: str | os.PathLike, is_dir: bool) -> Iterator[OutputJournal]:
    """Hold an exclusive lock on the output ``path`` (a directory or a file) for the block; yield its journal.

    The lock is an ``fcntl.flock`` on :func:`lock_path_for`'s file, released when
    the block ends or the process dies. Directories are created as needed. The
    lock file holds the run's :class:`OutputJournal`: on entry the temporaries a
    killed run listed there are removed; in the block every :func:`atomic_path`
    write under the output (the directory, or the output file's directory) is
    recorded in it.

    Raises:
        OutputLockedError: another process holds the lock.
        UnsafeOutputError: ``path`` cannot be an output of that kind (or its lock file is a link).
    """
    if is_dir:
        check_output_dir(path)
    else:
        check_output_file(path, existing=False)
    lock = lock_path_for(path, is_dir)
    lock.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
    except OSError as exc:  # ELOOP: the lock file is a link
        _refuse_link(lock, f"the lock file {str(lock)!r}")
        raise UnsafeOutputError(f"the lock file {str(lock)!r} cannot be opened: {exc.strerror or exc}") from None
    journal = None
    try:
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputLockedError(
                f"another gridnav run is writing to {str(path)!r} (it holds {str(lock)!r}); "
                "wait for it to finish or choose another --out"
            ) from None
        root = lock.parent
        given = Path(os.path.abspath(path)) if is_dir else Path(os.path.abspath(path)).parent
        journal = OutputJournal(root, lock, fd, given)
        journal._start()
        with _JOURNALS_LOCK:
            _JOURNALS.append(journal)
        yield journal
    finally:
        if journal is not None:
            with _JOURNALS_LOCK:
                _JOURNALS.remove(journal)
        os.close(fd)  # closing the descriptor releases the flock


__all__ = [
    "DEVICE_DIRS", "FILE_KINDS", "JOURNAL_KEY", "MAX_JSON_BYTES", "MAX_JSON_DEPTH", "OutputJournal",
    "OutputLockedError", "SUFFIX_KINDS", "SYSTEM_DIRS", "UnsafeOutputError", "atomic_path", "check_output_dir",
    "check_output_file", "journal_written", "loads_json", "lock_path_for", "output_lock", "read_json", "temporary_name",
    "write_json_atomic", "write_text_atomic",
]
