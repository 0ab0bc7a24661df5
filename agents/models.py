"""One door for model files: :class:`ModelRef` names one, :func:`load_model` reads it.

A model file, a victim (a VIN, GPPN, FCN, PPO, A2C or DQN) or a detector alike, is named by a
:class:`ModelRef`: its kind, map size, variant and path (None: the file the package ships). The reference knows
its :attr:`~ModelRef.file`, its :attr:`~ModelRef.digest` (SHA-256, read once per state of the file) and its
victim :attr:`~ModelRef.name`, and :meth:`~ModelRef.check` says, before anything heavy is imported, whether the
file can be one of its kind at all (a readable regular file; for SB3 kinds a zip with SB3's ``data`` record).

:func:`load_model` is the only loader: it checks the file, compares its digest with the one a run started with
(when given), and reads it with the loader its kind registered (:attr:`agents.registry.ModelKind.loader`:
``agents`` registers the victims', ``attacks`` its detectors' when it is imported), keeping the
:data:`MODEL_CACHE_SIZE` most recently used models of the process by file content, so that a study, its
workers, the wrapper's sub-environments and the explorer share one.

Torch-free at import: the loaders are imported when first used.

>>> ref = ModelRef("vin", 8)
>>> ref.name, ref.file.name, ref.digest == ref.recorded_digest
('vin', 'vin_8x8.pt', True)
"""

from __future__ import annotations

import os
import threading
import zipfile
from collections import OrderedDict
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any, Callable

from .registry import (
    STANDARD,
    check_model_file,
    file_digest,
    model_kind,
    model_path,
    parse_victim,
    recorded_digest,
    shipped_model,
    victim_name,
)

#: Models kept loaded per process (the least recently used is dropped first).
MODEL_CACHE_SIZE = 16

#: The model kinds read from SB3 zips, and how their messages name them.
_ZIP_KINDS = ("ppo", "a2c", "dqn")

#: What messages call the files of the kinds that are not checkpoints of a planner or SB3 zips.
_WHAT = {"detector": "detector", "pair-detector": "pair detector"}


@dataclass(frozen=True)
class ModelRef:
    """A model file: its ``kind`` (a registered :func:`agents.registry.kinds`), the map ``size`` it serves, its
    shipped ``variant`` and its ``path`` (None or ``""``: the file shipped for ``size`` and ``variant``).

    Making one reads nothing; :meth:`check` looks at the file, :attr:`digest` reads it, :func:`load_model`
    loads it.

    Raises:
        ValueError: an unknown kind, a size that is not an int, a variant given with a path.
    """

    kind: str
    size: int
    variant: str = STANDARD
    path: str | None = None

    def __post_init__(self) -> None:
        model_kind(self.kind)
        if isinstance(self.size, bool) or not isinstance(self.size, int):
            try:
                size = int(self.size)
            except (TypeError, ValueError):
                raise ValueError(f"a model's size must be an int, got {self.size!r}") from None
            if size != self.size:
                raise ValueError(f"a model's size must be an int, got {self.size!r}")
            object.__setattr__(self, "size", size)
        path = os.fspath(self.path) if self.path is not None else None
        object.__setattr__(self, "path", path or None)
        if self.path is not None and self.variant != STANDARD:
            raise ValueError(f"a variant ({self.variant!r}) names a shipped file; a path ({self.path!r}) needs none")

    @classmethod
    def victim(cls, name: str, size: int, *, bare_path: bool = False) -> "ModelRef":
        """The reference of a victim name (:func:`agents.registry.parse_victim`): ``"vin"``, ``"ppo:PATH"``, ..."""
        kind, path = parse_victim(name, bare_path=bare_path)
        return cls(kind, size, path=path or None)

    @classmethod
    def of(cls, kind: str, size: int, path: str | os.PathLike | None = None) -> "ModelRef":
        """``ModelRef(kind, size, path=path)``: the file at ``path``, or the standard one shipped for ``size``."""
        return cls(kind, size, path=path)

    @property
    def shipped(self) -> bool:
        """Whether this names a file the package ships (no path given)."""
        return self.path is None

    @property
    def file(self) -> Path:
        """The file: the given path, else the checkpoint shipped for ``size`` and ``variant`` (which may be missing)."""
        return Path(self.path) if self.path is not None else model_path(self.kind, self.size, self.variant)

    @property
    def name(self) -> str:
        """The victim name: ``"ppo"`` (the standard shipped file), ``"ppo:PATH"`` (any other)."""
        if self.shipped and self.variant == STANDARD:
            return victim_name(self.kind)
        return victim_name(self.kind, self.file)

    @property
    def label(self) -> str:
        """How messages name the file: its path, or ``"the shipped one"``."""
        return str(self.path) if self.path is not None else "the shipped one"

    @property
    def what(self) -> str:
        """What messages call a file of this kind: ``"VIN checkpoint"``, ``"PPO model"``, ``"detector"``."""
        if self.kind in _ZIP_KINDS:
            return f"{self.kind.upper()} model"
        return _WHAT.get(self.kind, f"{self.kind.upper()} checkpoint")

    @property
    def recorded_digest(self) -> str | None:
        """The SHA-256 the registry records for the shipped file (None for a path, or where none is shipped)."""
        return recorded_digest(self.kind, self.size, self.variant) if self.shipped else None

    @property
    def digest(self) -> str:
        """SHA-256 of the file's bytes (read once per state of the file), after :meth:`check`."""
        return file_digest(self.check().file)

    def check(self) -> "ModelRef":
        """This reference, if its file can be a model of its kind; reads no more than a zip's directory.

        A readable regular file (not a directory, FIFO or device: :func:`agents.registry.check_model_file`); for
        a shipped file, one the registry lists for this size and variant; for an SB3 kind (``ppo``, ``a2c``,
        ``dqn``), a zip with SB3's ``data`` record. Imports neither torch nor SB3.

        Raises:
            FileNotFoundError: no such file, or the shipped file is missing.
            ValueError: not a regular file, a size or variant nothing is shipped for, not an SB3 zip.
            PermissionError: the file cannot be read.
        """
        what = self.what
        if self.shipped:
            shipped_model(self.kind, self.size, self.variant)  # ValueError: nothing shipped for this size/variant
            check_model_file(self.file, what, missing=f"no shipped {what} for {self.size}x{self.size}: {self.file} is "
                                                      "missing; pass a model file explicitly")
        else:
            check_model_file(self.file, what, missing=f"{what} file {self.path!r} does not exist")
        if self.kind in _ZIP_KINDS:
            check_sb3_zip(self.file, self.kind)
        elif model_kind(self.kind).suffix == ".pt":
            check_torch_zip(self.file, what)
        return self


def check_sb3_zip(path: str | os.PathLike, kind: str) -> None:
    """``path`` is a zip with SB3's ``data`` record (its directory is read, nothing inflated); else a ValueError
    in the words of :func:`agents.sb3_files.load_baseline_file`."""
    where, what = repr(str(path)), f"{kind.upper()} model"
    try:
        with zipfile.ZipFile(path) as archive:
            members = set(archive.namelist())
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise ValueError(f"{where} is not a readable {what} (an SB3 zip): {exc}") from None
    if "data" not in members:
        raise ValueError(f"{where} is not a readable {what}: no JSON 'data' record")


def check_torch_zip(path: str | os.PathLike, what: str) -> None:
    """``path`` is a zip archive as ``torch.save`` writes it (a ``data.pkl`` record; the directory is read, nothing
    inflated or unpickled); else a ValueError naming the file. Every gridnav ``.pt`` file is one."""
    where = repr(str(path))
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise ValueError(f"{where} is not a readable {what} file (not a torch zip archive: {exc})") from None
    if not any(name == "data.pkl" or name.endswith("/data.pkl") for name in names):
        raise ValueError(f"{where} is not a readable {what} file (a zip, but no torch data.pkl record)")


def check_model(kind: str, size: int, path: str | os.PathLike | None = None) -> ModelRef:
    """``ModelRef(kind, size, path=path).check()``: a settings' model file, refused before any work if it cannot
    be one (even when the run would not read it)."""
    return ModelRef(kind, size, path=path).check()


_LOCK = threading.Lock()
_MODELS: OrderedDict[tuple[str, int, str, str], Any] = OrderedDict()
_LOADERS: dict[str, Callable[[ModelRef], Any]] = {}


def _loader(kind: str) -> Callable[[ModelRef], Any]:
    if kind not in _LOADERS:
        spec = model_kind(kind).loader
        if not spec:
            raise ValueError(f"model kind {kind!r} registers no loader")
        module, _, name = spec.partition(":")
        _LOADERS[kind] = getattr(import_module(module), name)
    return _LOADERS[kind]


def load_model(ref: ModelRef, digest: str | None = None) -> Any:
    """The model of ``ref``, loaded once per process per file content: the one door for model files.

    The file is checked (:meth:`ModelRef.check`), its SHA-256 compared with ``digest`` if given (the one a run
    started with), and read by its kind's loader: a victim as a planner (:func:`agents.victims.load_victim_ref`),
    a detector as a detector. The :data:`MODEL_CACHE_SIZE` most recently used are kept, by kind, size, resolved
    file and digest; a load that fails is not kept.

    Raises:
        ValueError: the file is not the one ``digest`` names, or not such a model for ``ref.size``.
        FileNotFoundError: no such file, or nothing shipped.
    """
    if not isinstance(ref, ModelRef):
        raise TypeError(f"load_model takes an agents.models.ModelRef, got {type(ref).__name__}")
    actual = ref.digest
    if digest is not None and actual != digest:
        raise ValueError(f"the {ref.kind} file read here ({ref.label}) is not the one this run started with "
                         f"(SHA-256 {actual[:16]}..., expected {digest[:16]}...); every worker needs the same file")
    key = (ref.kind, ref.size, str(ref.file.resolve()), actual)
    with _LOCK:
        if key in _MODELS:
            _MODELS.move_to_end(key)
            return _MODELS[key]
    model = _loader(ref.kind)(ref)
    with _LOCK:
        model = _MODELS.setdefault(key, model)
        _MODELS.move_to_end(key)
        while len(_MODELS) > MODEL_CACHE_SIZE:
            _MODELS.popitem(last=False)
    return model


def clear_models() -> None:
    """Forget every model :func:`load_model` has kept."""
    with _LOCK:
        _MODELS.clear()


__all__ = [
    "MODEL_CACHE_SIZE", "ModelRef", "check_model", "check_sb3_zip", "check_torch_zip", "clear_models", "load_model",
]
