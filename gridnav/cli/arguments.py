"""Argument types of the command lines (``gridnav``, the benchmarks), and dataclass settings as options.

:func:`add_dataclass_options` turns every field of a settings dataclass
(``PPOConfig``, ``DQNConfig``) into one ``--field-name`` option typed by the
field's annotation, so ``gridnav train ppo --learning-rate 1e-4`` sets
``PPOConfig.learning_rate``; :func:`dataclass_from_options` builds the
dataclass from the parsed options, keeping the defaults of fields not given.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import types
import typing
from typing import Any, Callable

from agents.threads import available_cores
from gridnav_env.checks import check_int, check_number, is_number
from gridnav_env.sizes import GENERATOR_VERSIONS, SUPPORTED_SIZES
from gridnav_env.storage import UnsafeOutputError, check_output_dir, check_output_file

from .settings import check_ray_address

#: The largest ``gridnav generate --n``: a million 28x28 maps take 0.8 GB as bool arrays.
MAX_GENERATED_MAPS = 1_000_000

#: The largest theta1/theta2/omega3 accepted on the command line: distances on these maps are at most
#: 40 cells, so any larger value acts like this one, and squaring it stays finite.
MAX_SCORER_VALUE = 1e6


def _ascii_number(text: str) -> str:
    """``text`` if it is ASCII; else an ``argparse`` error (``float()`` and ``int()`` read other scripts' digits:
    ``float("١٢")`` is 12.0)."""
    if not text.isascii():
        raise argparse.ArgumentTypeError(f"expected a number in ASCII digits, got {text!r}")
    return text


def _int_at_least(text: str, low: int, what: str) -> int:
    """``text`` as an integer >= ``low``, or an ``argparse`` error that says what was given."""
    if not text.isascii():  # int() reads other scripts' digits ("٣" is 3): a number here is ASCII
        raise argparse.ArgumentTypeError(f"expected {what} in ASCII digits, got {text!r}")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    try:
        check_int("value", value, minimum=low)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {value}") from None
    return value


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1, with a message that says what was given."""
    return _int_at_least(text, 1, "a positive integer")


def nonnegative_int(text: str) -> int:
    """``argparse`` type: an integer >= 0 (seeds)."""
    return _int_at_least(text, 0, "a non-negative integer")


#: The largest label part number: part ``p`` of the detector's map seed ``s`` is drawn with seed ``s * 1000 + p``.
MAX_PART = 999


def part_list(text: str) -> list[int]:
    """``argparse`` type: label part numbers, ``FIRST-LAST`` (both included) or a comma list, e.g. ``50-59`` or
    ``50,52``; distinct and non-negative."""
    parts: list[int] = []
    for piece in text.split(","):
        first, dash, last = piece.strip().partition("-")
        lo = _int_at_least(first, 0, "part numbers FIRST-LAST or a comma list of them")
        hi = _int_at_least(last, lo, f"a last part >= {lo}") if dash else lo
        if hi > MAX_PART:
            raise argparse.ArgumentTypeError(f"part numbers are 0..{MAX_PART} (part p of seed s is drawn with seed "
                                             f"s * 1000 + p), got {hi}")
        parts.extend(range(lo, hi + 1))
    if len(set(parts)) != len(parts):
        raise argparse.ArgumentTypeError(f"expected distinct part numbers, got {text!r}")
    return parts


def int_at_most(limit: int, why: str = "") -> Callable[[str], int]:
    """``argparse`` type: a positive integer at most ``limit`` (``why`` says where the limit comes from)."""
    def parse(text: str) -> int:
        value = positive_int(text)
        if value > limit:
            raise argparse.ArgumentTypeError(f"expected at most {limit:,}{why}, got {value:,}")
        return value

    parse.__name__ = "int_at_most"
    return parse


def thread_count(text: str) -> int:
    """``argparse`` type: a positive integer, lowered to the CPU cores this process may use
    (:func:`agents.threads.available_cores`) with a warning."""
    value = positive_int(text)
    cores = available_cores()
    if value > cores:
        print(f"gridnav: warning: --threads {value} is more than the {cores} CPU cores present; using {cores}",
              file=sys.stderr)
        return cores
    return value


def worker_count(text: str) -> int:
    """``argparse`` type of ``--workers``: a positive integer (worker processes of this machine)."""
    return _int_at_least(text, 1, "a positive integer (worker processes; 1: all work in this process)")


def ray_address(text: str) -> str:
    """``argparse`` type of ``--ray-address``: ``local``, ``auto`` or ``[ray://]HOST:PORT``."""
    try:
        return check_ray_address(text, "--ray-address")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: The attack sets of ``gridnav reproduce --attacks`` as typed (any order), and what each adds.
ATTACK_PARTS = ("table1", "all", "oracle2", "adversary")


def attack_set(text: str) -> str:
    """``argparse`` type of ``--attacks``: comma-separated among table1, all, oracle2, as ``ReproduceConfig.attacks``.

    ``table1`` (the paper's rows) is always run; ``all`` adds the rows of ``gridnav.studies.beyond``; ``oracle2`` the
    exhaustive two-obstacle oracle. The result is one of ``table1``, ``all``, ``table1,oracle2``, ``all,oracle2``.
    """
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts or any(p not in ATTACK_PARTS for p in parts):
        raise argparse.ArgumentTypeError(f"expected comma-separated attack sets among {', '.join(ATTACK_PARTS)}, "
                                         f"got {text!r}")
    base = "all" if "all" in parts else "table1"
    return ",".join([base, *(p for p in ("oracle2", "adversary") if p in parts)])


def count_or_all(text: str) -> int | None:
    """``argparse`` type: a positive integer, or ``all`` (None)."""
    if text.strip().lower() == "all":
        return None
    return _int_at_least(text, 1, "a positive integer or 'all'")


def finite_float(text: str) -> float:
    """``argparse`` type: a finite number."""
    try:
        value = float(_ascii_number(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not is_number(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _int_option(text: str) -> int:
    """A dataclass field's int: ``int``'s own error (argparse: "invalid int value"), and ASCII digits only
    (an optional sign: the field's own check says whether negatives are allowed)."""
    if not text.isascii():  # int() reads other scripts' digits ("١٢" is 12)
        raise argparse.ArgumentTypeError(f"expected an integer in ASCII digits, got {text!r}")
    return int(text)


_int_option.__name__ = "int"  # argparse names the type in its message: "invalid int value: 'many'"


def _float_option(text: str) -> float:
    """A dataclass field's float: ``float``'s own error (argparse: "invalid float value"), and finite."""
    value = float(_ascii_number(text))
    if not is_number(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


_float_option.__name__ = "float"  # argparse names the type in its message: "invalid float value: 'fast'"


def scorer_value(name: str, positive: bool = True) -> Callable[[str], float]:
    """``argparse`` type of ``name`` (theta1, theta2: > 0; omega3: >= 0).

    The value must be finite and at most :data:`MAX_SCORER_VALUE`.
    """
    bound = "> 0" if positive else ">= 0"

    def parse(text: str) -> float:
        try:
            value = float(_ascii_number(text))
        except ValueError:
            value = math.nan
        try:
            check_number(name, value, above=0 if positive else None, minimum=None if positive else 0,
                         maximum=MAX_SCORER_VALUE)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be a finite number {bound} and at most {MAX_SCORER_VALUE:g}, got {text!r}"
            ) from None
        return value

    parse.__name__ = name
    return parse


def scorer_list(name: str, positive: bool = True) -> Callable[[str], list[float]]:
    """``argparse`` type: comma-separated values of ``name``, at least one (see :func:`scorer_value`)."""
    one = scorer_value(name, positive)

    def parse(text: str) -> list[float]:
        values = float_list(text)
        if not values:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, at least one, got {text!r}")
        return [one(repr(v)) for v in values]

    parse.__name__ = f"{name}_list"
    return parse


def _checked_output(check: Callable[[str, str], Any], text: str) -> str:
    """``text`` if ``check`` (an output check of :mod:`gridnav_env.storage`) accepts it; else an ``argparse`` error."""
    try:
        check(text, "")
    except UnsafeOutputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def output_file(text: str) -> str:
    """``argparse`` type: a path that may be written as a regular file.

    See :func:`gridnav_env.storage.check_output_file`.
    """
    return _checked_output(check_output_file, text)


def output_file_of(*suffixes: str, kind: str | None = None) -> Callable[[str], str]:
    """``argparse`` type: :func:`output_file` that must end in one of ``suffixes``, and whose existing file must be
    a gridnav file of ``kind`` (see :func:`gridnav_env.storage.check_output_file`)."""
    def parse(text: str) -> str:
        return _checked_output(lambda t, label: check_output_file(t, label, suffixes=suffixes, kind=kind), text)

    parse.__name__ = f"output_file_{'_'.join(s.strip('.') for s in suffixes)}"
    return parse


def output_dir(text: str) -> str:
    """``argparse`` type: a directory, or a path where one can be made."""
    return _checked_output(check_output_dir, text)


def map_size(text: str) -> int:
    """``argparse`` type: one of the supported map sizes."""
    value = positive_int(text)
    if value not in SUPPORTED_SIZES:
        raise argparse.ArgumentTypeError(f"size must be one of {', '.join(map(str, SUPPORTED_SIZES))}, got {value}")
    return value


def spoken_list(values: typing.Iterable[Any]) -> str:
    """``8, 16 or 28``: the values as a sentence names them."""
    words = [str(v) for v in values]
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} or {words[-1]}"


#: The help of every ``--size`` option, from :data:`gridnav_env.sizes.SUPPORTED_SIZES`.
SIZE_HELP = f"map side: {spoken_list(SUPPORTED_SIZES)}"


def add_size_option(parser: argparse.ArgumentParser | Any, default: int = 28, help: str = SIZE_HELP) -> None:
    """The ``--size`` option of every command (and benchmark): one of :data:`gridnav_env.sizes.SUPPORTED_SIZES`.

    Its type is :func:`map_size` (whose message names the sizes), its choices and help the supported sizes.
    """
    parser.add_argument("--size", type=map_size, default=default, choices=SUPPORTED_SIZES, metavar="SIZE", help=help)


def size_list(text: str) -> tuple[int, ...]:
    """``argparse`` type: comma-separated map sizes, each one of the supported sizes."""
    sizes = tuple(map_size(part.strip()) for part in text.split(",") if part.strip())
    if not sizes:
        raise argparse.ArgumentTypeError(f"name at least one size of {', '.join(map(str, SUPPORTED_SIZES))}")
    return sizes


def generator_version(text: str) -> int:
    """``argparse`` type: one of the generator versions."""
    value = nonnegative_int(text)
    if value not in GENERATOR_VERSIONS:
        raise argparse.ArgumentTypeError(
            f"generator version must be one of {', '.join(map(str, GENERATOR_VERSIONS))}, got {value}")
    return value


def float_list(text: str) -> list[float]:
    """``argparse`` type: comma-separated finite numbers."""
    try:
        values = [float(v) for v in _ascii_number(text).split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not all(is_number(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated finite numbers, got {text!r}")
    return values


def _boolean(text: str) -> bool:
    lowered = text.lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _int_tuple(text: str) -> tuple[int, ...]:
    if not text.isascii():  # int() reads other scripts' digits
        raise argparse.ArgumentTypeError(f"expected comma-separated integers in ASCII digits, got {text!r}")
    try:
        return tuple(int(v) for v in text.split(",") if v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _optional(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse_or_none(text: str) -> Any:
        return None if text.lower() == "none" else parse(text)

    parse_or_none.__name__ = getattr(parse, "__name__", "value")
    return parse_or_none


def _parser_for(annotation: Any) -> tuple[Callable[[str], Any], str]:
    """The ``argparse`` type and metavar of a field annotation (int, float, str, bool, tuple[int, ...], X | None)."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = [a for a in args if a is not type(None)]
        parse, metavar = _parser_for(inner)
        return _optional(parse), f"{metavar}|none"
    if typing.get_origin(annotation) is tuple:
        return _int_tuple, "INT,INT,..."
    table = {bool: (_boolean, "BOOL"), int: (_int_option, "INT"), float: (_float_option, "FLOAT"), str: (str, "TEXT")}
    if annotation not in table:
        raise TypeError(f"no command-line type for a field annotated {annotation!r}")
    return table[annotation]


def add_dataclass_options(parser: argparse.ArgumentParser, config_cls: type, skip: tuple[str, ...] = ()) -> None:
    """One ``--field-name`` option per field of ``config_cls`` (but ``skip``), default: the field's default."""
    hints = typing.get_type_hints(config_cls)
    group = parser.add_argument_group(f"{config_cls.__name__} settings")
    for f in dataclasses.fields(config_cls):
        if f.name in skip:
            continue
        parse, metavar = _parser_for(hints[f.name])
        default = f.default
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        group.add_argument(
            f"--{f.name.replace('_', '-')}", dest=f.name, type=parse, default=argparse.SUPPRESS, metavar=metavar,
            help=f"(default {shown})",
        )


def dataclass_from_options(config_cls: type, args: argparse.Namespace, **values: Any) -> Any:
    """``config_cls(**values)`` updated by every field option that was given on the command line."""
    for f in dataclasses.fields(config_cls):
        if hasattr(args, f.name):  # options not given are absent (argparse.SUPPRESS)
            values[f.name] = getattr(args, f.name)
    return config_cls(**values)


__all__ = [
    "ATTACK_PARTS", "MAX_GENERATED_MAPS", "MAX_PART", "MAX_SCORER_VALUE", "SIZE_HELP", "add_dataclass_options",
    "add_size_option", "attack_set",
    "count_or_all", "dataclass_from_options", "finite_float", "float_list", "generator_version", "int_at_most",
    "map_size",
    "nonnegative_int", "output_dir", "output_file", "output_file_of", "positive_int", "ray_address", "scorer_list",
    "scorer_value",
    "size_list", "spoken_list", "thread_count", "worker_count",
]
