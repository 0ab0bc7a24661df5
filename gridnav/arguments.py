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
import types
import typing
from typing import Any, Callable

from gridnav_env.generation import SUPPORTED_SIZES


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1, with a message that says what was given."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def map_size(text: str) -> int:
    """``argparse`` type: one of the supported map sizes."""
    value = positive_int(text)
    if value not in SUPPORTED_SIZES:
        raise argparse.ArgumentTypeError(f"size must be one of {', '.join(map(str, SUPPORTED_SIZES))}, got {value}")
    return value


def float_list(text: str) -> list[float]:
    """``argparse`` type: comma-separated numbers."""
    try:
        return [float(v) for v in text.split(",") if v]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _boolean(text: str) -> bool:
    lowered = text.lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _int_tuple(text: str) -> tuple[int, ...]:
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
    table = {bool: (_boolean, "BOOL"), int: (int, "INT"), float: (float, "FLOAT"), str: (str, "TEXT")}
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


__all__ = ["add_dataclass_options", "dataclass_from_options", "float_list", "map_size", "positive_int"]
