"""The model registry: every model file the package ships, where it lies, its digest, and victims by name.

One place knows the checkpoint file names (``{kind}_{size}x{size}[_{variant}]{suffix}``, :func:`checkpoint_name`),
which kinds, sizes and variants are shipped, and the SHA-256 of each shipped file. The VIN, PPO, DQN (and A2C,
of which nothing is shipped) kinds live in ``agents/checkpoints`` and are registered here; a package above
``agents`` registers its own kinds with :func:`register_kind` (``attacks`` registers its ``detector``, in
``attacks/checkpoints``, when it is imported: ``agents`` never imports ``attacks``).

Victims by name (the grammar of :func:`attacks.wrapper.resolve_victim` and ``gridnav quality``) are parsed by
:func:`parse_victim` only. Every model file, victim or detector, is named by an :class:`agents.models.ModelRef`
and loaded through one door, :func:`agents.models.load_model` (once per process per file content, the digest
checked); each kind names its loader here (:attr:`ModelKind.loader`). What a file is, and its digest, are known
here: :func:`check_model_file` (a readable regular file, else one line saying what it is) and
:func:`file_digest` (SHA-256, read once per state of the file).

This module imports neither torch nor Stable-Baselines3 (``gridnav --help`` may read it); the loaders do.
"""

from __future__ import annotations

import hashlib
import os
import threading
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from gridnav_env.checks import check_model_file

#: The variant of a model file without a variant suffix.
STANDARD = "standard"

#: Victims the package ships (a bare name) and the kinds of model file a victim can name (``KIND:PATH``).
SHIPPED_VICTIMS = ("vin", "gppn", "fcn", "ppo", "dqn")
VICTIM_KINDS = ("vin", "gppn", "fcn", "ppo", "a2c", "dqn")

@dataclass(frozen=True)
class ModelKind:
    """A kind of model file: the package whose ``checkpoints/`` holds it, its file suffix, and what is shipped.

    Attributes:
        name: the kind (``"vin"``, ``"ppo"``, ``"dqn"``, ``"a2c"``, ``"detector"``).
        package: the package whose ``checkpoints/`` folder holds the shipped files.
        suffix: the file suffix (``".pt"``, ``".zip"``).
        digests: SHA-256 of every shipped file, by ``(size, variant)``; empty where none is shipped.
        loader: ``"module:function"``, the function that reads a file of this kind given its
            :class:`agents.models.ModelRef` (imported when first used: this module stays torch-free).
    """

    name: str
    package: str
    suffix: str
    digests: Mapping[tuple[int, str], str] = field(default_factory=dict)
    loader: str = ""

    def variants(self) -> dict[str, tuple[int, ...]]:
        """The shipped variants and the sizes each ships for, standard first."""
        out: dict[str, list[int]] = {}
        for size, variant in sorted(self.digests, key=lambda sv: (sv[1] != STANDARD, sv[0])):
            out.setdefault(variant, []).append(size)
        return {variant: tuple(sizes) for variant, sizes in out.items()}


@dataclass(frozen=True)
class ShippedModel:
    """One shipped model file: its kind, map size, variant and the SHA-256 its bytes must have."""

    kind: str
    size: int
    variant: str
    sha256: str

    @property
    def path(self) -> Path:
        """Where the file lies in the installed package."""
        return model_path(self.kind, self.size, self.variant)

    def matches(self) -> bool:
        """Whether the file is there and its bytes have :attr:`sha256`."""
        return self.path.is_file() and file_digest(self.path) == self.sha256


_KINDS: dict[str, ModelKind] = {}


def register_kind(kind: ModelKind) -> None:
    """Add a kind of model file (a package above ``agents`` registers what its ``checkpoints/`` ships).

    Registering the same kind again with the same settings is a no-op; with other settings, a ValueError.
    """
    known = _KINDS.get(kind.name)
    if known is not None and known != kind:
        raise ValueError(f"model kind {kind.name!r} is already registered with other settings: {known}")
    _KINDS[kind.name] = ModelKind(kind.name, kind.package, kind.suffix, MappingProxyType(dict(kind.digests)),
                                  kind.loader)


#: The loader of the victim kinds (:func:`agents.victims.load_victim_ref`).
_VICTIM_LOADER = "agents.victims:load_victim_ref"


register_kind(ModelKind("vin", "agents", ".pt", {
    (8, STANDARD): "db71d84923d437f2e906f0dfa1287189992a5d87775939981dcfd0787f62ee09",
    (16, STANDARD): "52b496b7e77bf9249f57ccb216bdd41ea6d7e46a93a41e1f900e111f7aa3fac3",
    (28, STANDARD): "d1f28a9e809587d9ae543206141e65d08c7f1e1ecee98a500d9d7f10aaa00b7c",
    (28, "robust"): "bb3f1574a1394a18603475bcad4d19c168ca081291fb8d9a08061f95d3c1b913",
    (28, "v1"): "cf33548bfdd1c0761baa45188df4a08d52bc29ddac4ef1dcf374ac5b96573717",
    (28, "robust_v1"): "170904f42dff3e7480cf2bb69c0f3667d5c675911a6bf11d6aea070cf55bd361",
}, _VICTIM_LOADER))
register_kind(ModelKind("ppo", "agents", ".zip", {
    (8, STANDARD): "dba7668df6588c7b0a236a84b911675dee8f4d363e3cdcee376271af3a2d2a00",
    (16, STANDARD): "9ad5cdae88e15bb6d5382781071c275b7949b5a5024815c266b1540cba5bf516",
    (28, STANDARD): "be017e71cc2d06c02cd571dc7b0ace7c1b49ab237d94bc3718ff3ae47a23764a",
}, _VICTIM_LOADER))
register_kind(ModelKind("dqn", "agents", ".zip", {
    (8, STANDARD): "a8d89e5daf6801bde9b09e57f96b75572f121a195c127af42f381cacfb822813",
    (16, STANDARD): "d237bfc3ecc62a1e6043702acc40a8d9a6a3131a63ebdc7ccb4a59c691c1f4f9",
    (28, STANDARD): "d0bb65fa6adc15ef4318e193eea9e52a51f5827e68f559729f5adc2ed56a3f8d",
}, _VICTIM_LOADER))
register_kind(ModelKind("a2c", "agents", ".zip", {}, _VICTIM_LOADER))
register_kind(ModelKind("gppn", "agents", ".pt", {
    (8, STANDARD): "47b80471530a3607389dfc8641cbde68ff4f936ccd13febd4aad2d8b2a3ebaf3",
    (16, STANDARD): "64bd057d0c7cfa9376820f23d596221d9c2662f6430d958aabdb101972afe6e6",
    (28, STANDARD): "9fea7ad8fdd16583efbfdae0e943803adb5a9cc147e1e8f1cc281da2b6eb8172",
}, _VICTIM_LOADER))
register_kind(ModelKind("fcn", "agents", ".pt", {
    (8, STANDARD): "3538bd845e7acbbbe91e9eaf0afad189802d836660b4386978ba56a8620063b5",
    (16, STANDARD): "0b72ec3a9d1188f4eabe5648bf64185422e611ddae3c3cccb430fec500641275",
    (28, STANDARD): "c9a2cc7d4c76eb5b36ca469ce25ab39b5ee5a94ea02aa9fc2b40327e7f73f445",
}, _VICTIM_LOADER))

#: The shipped VIN variants and the sizes each ships for (``agents.policy.PRETRAINED_VARIANTS``).
VIN_VARIANTS: dict[str, tuple[int, ...]] = _KINDS["vin"].variants()


def kinds() -> tuple[str, ...]:
    """The registered kinds of model file, sorted."""
    return tuple(sorted(_KINDS))


def model_kind(kind: str) -> ModelKind:
    """The registered :class:`ModelKind` called ``kind``.

    Raises:
        ValueError: no such kind is registered; the message names those that are.
    """
    if kind not in _KINDS:
        raise ValueError(f"model kind must be one of {list(kinds())}, got {kind!r}")
    return _KINDS[kind]


def checkpoint_name(kind: str, size: int, variant: str = STANDARD) -> str:
    """The file name of the ``kind`` model for ``size`` x ``size`` maps: ``vin_28x28_robust.pt``, ``ppo_8x8.zip``."""
    tail = "" if variant == STANDARD else f"_{variant}"
    return f"{kind}_{size}x{size}{tail}{model_kind(kind).suffix}"


def model_path(kind: str, size: int, variant: str = STANDARD) -> Path:
    """Where the package ships (or would ship) its ``kind`` model for ``size`` and ``variant``; it may be missing."""
    return Path(str(resources.files(model_kind(kind).package) / "checkpoints" / checkpoint_name(kind, size, variant)))


def shipped_model(kind: str, size: int, variant: str = STANDARD) -> ShippedModel:
    """The shipped ``kind`` model for ``size`` and ``variant``.

    Raises:
        ValueError: ``kind`` is not registered, or nothing is shipped for that size and variant; the message says
            what is.
    """
    entry = model_kind(kind)
    variants = entry.variants()
    if variant not in variants:
        allowed = list(variants) or "none (nothing is shipped)"
        raise ValueError(f"{kind} variant must be one of {allowed}, got {variant!r}")
    if size not in variants[variant]:
        raise ValueError(f"{kind} variant {variant!r} ships for sizes {variants[variant]}, got {size!r}")
    return ShippedModel(kind, size, variant, entry.digests[(size, variant)])


def shipped_models(kind: str | None = None) -> tuple[ShippedModel, ...]:
    """Every shipped model (of ``kind``, if given), by kind, variant (standard first) and size."""
    names = kinds() if kind is None else (model_kind(kind).name,)
    return tuple(shipped_model(name, size, variant)
                 for name in names for variant, sizes in _KINDS[name].variants().items() for size in sizes)


def shipped_sizes(kind: str, variant: str = STANDARD) -> tuple[int, ...]:
    """The map sizes the ``kind`` model ships for in ``variant`` (empty where none)."""
    return model_kind(kind).variants().get(variant, ())


_DIGESTS: dict[str, tuple[tuple[int, int, int, int], str]] = {}
_DIGEST_LOCK = threading.Lock()


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes, read once per state of the file (device, inode, size, mtime).

    Raises:
        FileNotFoundError, ValueError, PermissionError: not a readable regular file (:func:`check_model_file`).
    """
    p = check_model_file(path, "digested")
    st = p.stat()
    state, key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns), str(p.resolve())
    with _DIGEST_LOCK:
        known = _DIGESTS.get(key)
    if known is not None and known[0] == state:
        return known[1]
    digest = hashlib.sha256()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    with _DIGEST_LOCK:
        _DIGESTS[key] = (state, digest.hexdigest())
    return digest.hexdigest()


def recorded_digest(kind: str, size: int, variant: str = STANDARD) -> str | None:
    """The SHA-256 the registry records for the shipped ``kind`` file, or None where none is shipped."""
    return model_kind(kind).digests.get((size, variant))


# -- victims by name -----------------------------------------------------------------------------------------------
def _names(items: tuple[str, ...], tail: str = "") -> str:
    return ", ".join(repr(f"{item}{tail}") for item in items)


def parse_victim(name: str, *, bare_path: bool = False) -> tuple[str, str]:
    """``(kind, path)`` of a victim name; ``path`` is ``""`` for a shipped model.

    Names are ``"vin"``, ``"ppo"``, ``"dqn"`` (the shipped model) and ``"vin:PATH"``, ``"ppo:PATH"``, ``"a2c:PATH"``,
    ``"dqn:PATH"`` (the model in that file). With ``bare_path`` (``gridnav quality``'s checkpoints) a victim is
    always a file: ``"KIND:PATH"`` with a known kind, or anything else as the path of a VIN (``"C:/x.pt"``).

    Raises:
        ValueError: an unknown name, ``"a2c"`` without a file; with ``bare_path``, an empty or non-string name.
    """
    if bare_path:
        if not isinstance(name, str) or not name:
            raise ValueError(f"a victim must be a non-empty string PATH or KIND:PATH, got {name!r}")
        kind, sep, path = name.partition(":")
        return (kind, path) if sep and kind in VICTIM_KINDS else ("vin", name)
    kind, _, path = name.partition(":")
    if kind not in VICTIM_KINDS:
        raise ValueError(f"victim {name!r} is not a known name: expected 'shortest', {_names(SHIPPED_VICTIMS)} "
                         f"(shipped), or {_names(VICTIM_KINDS, ':PATH')} (a model file)")
    if not path and kind not in SHIPPED_VICTIMS:
        made_by = ("the zip SB3 saved" if model_kind(kind).suffix == ".zip"
                   else f"a checkpoint of `gridnav train {kind}`")
        raise ValueError(f"victim {name!r} needs a model file: no {kind.upper()} model is shipped; "
                         f"pass '{kind}:PATH' with {made_by}")
    return kind, path


def victim_name(kind: str, path: str | Path | None = None) -> str:
    """The victim name of the ``kind`` model in ``path`` (``"ppo:PATH"``), or of the shipped one (``"ppo"``)."""
    return f"{kind}:{path}" if path else kind


__all__ = [
    "STANDARD", "SHIPPED_VICTIMS", "VICTIM_KINDS", "VIN_VARIANTS", "ModelKind", "ShippedModel",
    "check_model_file", "checkpoint_name", "file_digest", "kinds", "model_kind", "model_path", "parse_victim",
    "recorded_digest", "register_kind", "shipped_model", "shipped_models", "shipped_sizes", "victim_name",
]
