"""What the benchmark scripts share: their parser, the machine and library versions they report, and their end.

Each ``benchmarks/*_speed.py`` builds its parser with :func:`benchmark_parser` (``python -m benchmarks.NAME``, the
first line of its docstring), reads ``--size`` through :func:`gridnav.cli.arguments.add_size_option` as the
``gridnav`` command line does, and ends with :func:`finish`: print its markdown table, write its JSON atomically
and return the results (what :mod:`benchmarks.__main__` gathers).
"""

from __future__ import annotations

import argparse
import platform
import sys
from typing import Any, Callable

import gymnasium as gym
import numpy as np

import gridnav_env
from gridnav.cli.arguments import add_size_option
from gridnav_env.storage import write_json_atomic


def benchmark_parser(name: str, doc: str | None, *, defaults: bool = True, size: int | None = None,
                     ) -> argparse.ArgumentParser:
    """The parser of ``python -m benchmarks.NAME``, described by the first line of ``doc``.

    ``defaults``: every option's help shows its default; ``size``: add ``--size`` with this default.
    """
    kwargs = {"formatter_class": argparse.ArgumentDefaultsHelpFormatter} if defaults else {}
    parser = argparse.ArgumentParser(prog=f"python -m benchmarks.{name}", description=(doc or "").split("\n")[0],
                                     **kwargs)
    if size is not None:
        add_size_option(parser, size, help="map size")
    return parser


def add_out(parser: argparse.ArgumentParser, default: str, help: str = "JSON output") -> None:
    """``--out``: where the results' JSON is written."""
    parser.add_argument("--out", default=default, help=help)


def machine(**extra: Any) -> dict[str, Any]:
    """The machine a benchmark ran on: its platform, then ``extra`` (threads, CPUs, load)."""
    return {"platform": platform.platform(), **extra}


def versions(**extra: str) -> dict[str, str]:
    """The versions of Python, numpy, Gymnasium and gridnav_env, then ``extra``."""
    return {"python": sys.version.split()[0], "numpy": np.__version__, "gymnasium": gym.__version__,
            "gridnav_env": gridnav_env.__version__, **extra}


def finish(results: dict[str, Any], table: Callable[[dict[str, Any]], str], out: str,
           announce: bool = False) -> dict[str, Any]:
    """Print ``table(results)``, write ``results`` to ``out`` as JSON (atomically; ``announce``: say so); return
    them."""
    print(table(results))
    write_json_atomic(out, results)
    if announce:
        print(f"\nwrote {out}")
    return results


def benchmark_main(name: str, doc: str | None, argv: list[str] | None, run: Callable[[argparse.Namespace], dict],
                   table: Callable[[dict[str, Any]], str], out: str, options: dict[str, dict[str, Any]],
                   size: int | None = 28, defaults: bool = True, out_help: str = "JSON output",
                   announce: bool = False) -> dict[str, Any]:
    """The ``main(argv)`` of a benchmark whose options are ``--size`` (default ``size``; None: none), ``options``
    (each flag's ``add_argument`` keywords) and ``--out`` (default ``out``): parse ``argv``, ``run(args)``, then
    :func:`finish` (``defaults``, ``announce``: as there and in :func:`benchmark_parser`)."""
    parser = benchmark_parser(name, doc, size=size, defaults=defaults)
    for flag, keywords in options.items():
        parser.add_argument(flag, **keywords)
    add_out(parser, out, out_help)
    args = parser.parse_args(argv)
    return finish(run(args), table, args.out, announce)


def described(name: str, results: dict[str, Any], **library_versions: str) -> dict[str, Any]:
    """``results`` as a benchmark reports them: its name first, then the machine (platform and processor) and the
    versions of the libraries (:func:`versions`, with ``library_versions``)."""
    return {"benchmark": name, **results, "machine": machine(processor=platform.processor()),
            "versions": versions(**library_versions)}


def table_head(title: str, columns: list[str], aligns: str) -> list[str]:
    """The first lines of a markdown table: ``title``, the header row of ``columns`` and its alignment row
    (``aligns``: one letter a column, ``l`` left, ``r`` right)."""
    return [title, "| " + " | ".join(columns) + " |", "| " + " | ".join("---:" if a == "r" else "---" for a in aligns)
            + " |"]
