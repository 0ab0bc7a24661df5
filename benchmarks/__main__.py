"""Run every benchmark: ``python -m benchmarks [--only NAME ...] [--out-dir results]``.

Each ``benchmarks/*_speed.py`` module that defines ``main(argv) -> dict`` is
run with its default arguments (so each also writes its own JSON), in name
order, but the opt-in ones of :data:`OPT_IN`, which take minutes and run only
when ``--only`` names them. The results are gathered into ``<out-dir>/benchmarks.json`` (one entry
per module: its results, or the error that stopped it) and
``<out-dir>/benchmarks.md`` (one table of every number measured, then each
module's own table where it has a ``markdown_table(results)``), both written
atomically. The exit status is 1 if any benchmark failed.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import platform
import time
import traceback
from pathlib import Path
from typing import Any, Iterator

import benchmarks
from gridnav_env.storage import write_json_atomic, write_text_atomic

#: Keys that describe the run rather than measure it; left out of the combined table.
_CONTEXT_KEYS = {"machine", "versions", "benchmark"}


#: Benchmarks left out of a plain run, with why: ``--only NAME`` runs them.
OPT_IN = {
    "parallel_speed": "two runs of `gridnav reproduce --attacks all` (--workers 1 and 2): minutes",
    "planner_speed": "batched planning of the VIN, GPPN and FCN side by side on 512 maps: about a minute",
    "label_speed": "the one-obstacle oracle's labels of 200 generated 28x28 maps: about half a minute",
    "pair_speed": "the two-obstacle oracle, fast and exhaustive, on three 28x28 test maps: about two minutes",
    "script_speed": "fresh processes for PPO learn, forked vector envs and two cold/warm reproduce runs: minutes",
}


def discover() -> list[str]:
    """Names of the ``*_speed`` modules of the package that a plain run runs (all but :data:`OPT_IN`), sorted."""
    return sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__)
                  if m.name.endswith("_speed") and m.name not in OPT_IN)


def _leaves(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(path, value)`` of every number, bool or string in nested dicts and lists."""
    if isinstance(value, dict):
        for key in sorted(value, key=str):
            if not prefix and key in _CONTEXT_KEYS:
                continue
            yield from _leaves(value[key], f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            label = item.get("num_envs", item.get("env_id", i)) if isinstance(item, dict) else i
            yield from _leaves(item, f"{prefix}[{label}]")
    elif value is None or isinstance(value, (bool, int, float, str)):
        yield prefix, value


def _format(value: Any) -> str:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return str(value)
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    return f"{value:,}"


def combined_markdown(report: dict[str, Any], tables: dict[str, str]) -> str:
    lines = ["# Benchmarks", "", f"Run on {report['machine']['platform']}.", "",
             "| benchmark | measure | value |", "| --- | --- | ---: |"]
    for name, entry in report["benchmarks"].items():
        if "error" in entry:
            lines.append(f"| {name} | error | {entry['error'].splitlines()[-1].replace('|', '/')} |")
            continue
        for path, value in _leaves(entry["results"]):
            lines.append(f"| {name} | {path} | {_format(value).replace('|', '/')} |")
    for name, table in tables.items():
        lines += ["", f"## {name}", "", table]
    return "\n".join(lines) + "\n"


def run_benchmark(name: str, argv: list[str] | None = None) -> tuple[dict[str, Any], str | None]:
    """Run one module's ``main(argv)`` (default ``[]``: its own defaults).

    Return its report entry and markdown table.
    """
    start = time.perf_counter()
    try:
        module = importlib.import_module(f"benchmarks.{name}")
        main = getattr(module, "main", None)
        if not callable(main):
            return {"skipped": "no main(argv)"}, None
        results = main(list(argv or []))
    except (Exception, SystemExit):  # one broken benchmark (or a bad argument) must not lose the others' numbers
        return {"error": traceback.format_exc(), "seconds": time.perf_counter() - start}, None
    seconds = time.perf_counter() - start
    if not isinstance(results, dict):
        return {"error": f"main(argv) returned {type(results).__name__}, not a dict", "seconds": seconds}, None
    table = None
    if callable(getattr(module, "markdown_table", None)):
        try:
            table = module.markdown_table(results)
        except Exception:
            table = None
    return {"results": results, "seconds": seconds}, table


def main(argv: list[str] | None = None) -> int:
    available = discover()
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    parser.add_argument("--only", nargs="+", choices=available + sorted(OPT_IN),
                        help="run only these benchmarks (the opt-in ones: "
                             + "; ".join(f"{k}, {v}" for k, v in OPT_IN.items()) + ")")
    parser.add_argument("--out-dir", default="results", help="where benchmarks.json and .md go (default results)")
    args = parser.parse_args(argv)
    names = args.only or available
    report: dict[str, Any] = {"machine": {"platform": platform.platform(), "processor": platform.processor()},
                              "benchmarks": {}}
    tables: dict[str, str] = {}
    for name in names:
        print(f"== {name}", flush=True)
        entry, table = run_benchmark(name)
        if "skipped" in entry:
            print(f"   skipped: {entry['skipped']}")
            continue
        report["benchmarks"][name] = entry
        if table is not None:
            tables[name] = table
        if "error" in entry:
            print(f"   failed: {entry['error'].splitlines()[-1]}")
    out = Path(args.out_dir)
    write_json_atomic(out / "benchmarks.json", report)
    write_text_atomic(out / "benchmarks.md", combined_markdown(report, tables))
    print(f"\nwrote {out / 'benchmarks.json'} and {out / 'benchmarks.md'}")
    return 1 if any("error" in e for e in report["benchmarks"].values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
