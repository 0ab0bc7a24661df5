"""A fuzz test of the command line (issue 31): random option sets over every subcommand end in a result or in one
error line with exit status 2 (``gridnav: error: ...``, or argparse's usage and its error line), never in a
traceback.

Every generated command line ends with options that send its outputs where nothing can be written
(``/dev/null/...``) and its inputs to files that do not exist, so that a command line the checks accept stops at
the output check instead of running a study: what is fuzzed is everything before the work.
"""

from __future__ import annotations

import argparse

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.cli import build_parser, main

#: Where a command that passes every check would write: a path under a character device, refused by the output
#: checks before any work.
NOWHERE = "/dev/null/gridnav-fuzz"

#: Values that have broken option parsers: signs, limits, non-finite numbers, other scripts' digits, empty and
#: long strings, separators, paths of special files.
TRICKY = ["0", "1", "-1", "2", "8", "28", "3.5", "-0.2", "1e308", "-1e308", "nan", "inf", "10000000000", "", " ",
          "١٢", "٣", "１", "a", "x,y", "1,1", "1,,2", ",", "1-3", "0-99999999", "vin", "ppo:", "vin:", "=", "a=b",
          "gppn:/nonexistent.pt", "/dev/zero", "/proc/self/mem", "-", "--", "\x00", "é" * 300, "../../etc/passwd"]


def _subcommands() -> dict[tuple[str, ...], argparse.ArgumentParser]:
    """Every leaf subcommand (``("train", "vin")``, ``("reproduce",)``, ...) and its parser."""
    out: dict[tuple[str, ...], argparse.ArgumentParser] = {}

    def walk(parser: argparse.ArgumentParser, prefix: tuple[str, ...]) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            out[prefix] = parser
            return
        for name, sub in subs[0].choices.items():
            walk(sub, (*prefix, name))

    walk(build_parser(), ())
    return out


SUBCOMMANDS = _subcommands()


def _safety(command: tuple[str, ...], parser: argparse.ArgumentParser) -> list[str]:
    """The options appended last (argparse keeps the last value): outputs nowhere, inputs missing."""
    options = {s for a in parser._actions for s in a.option_strings}
    tail = []
    for name, value in (("--out", f"{NOWHERE}/out"), ("--labels", f"{NOWHERE}/labels"),
                        ("--maps", f"{NOWHERE}/maps.npz")):
        if name in options and not (name == "--maps" and command[0] in ("generate", "train", "reproduce",
                                                                         "robustness", "leaderboard", "sweep")):
            tail += [name, value]
    if "--ray-address" in options:
        tail += ["--workers", "1"]
    return tail


def _positionals(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if not a.option_strings and not isinstance(a, argparse._SubParsersAction)]


@st.composite
def command_lines(draw, command: tuple[str, ...]) -> list[str]:
    parser = SUBCOMMANDS[command]
    actions = [a for a in parser._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]
    chosen = draw(st.lists(st.sampled_from(actions), max_size=6, unique=True)) if actions else []
    value = st.one_of(st.sampled_from(TRICKY), st.integers(-10**12, 10**12).map(str),
                      st.text(max_size=6))
    argv = list(command)
    for action in _positionals(parser):
        if action.nargs in ("?", "*") and draw(st.booleans()):
            continue
        argv.append(draw(value) if draw(st.booleans()) else f"{NOWHERE}/positional.pt")
    for action in chosen:
        argv.append(action.option_strings[-1])
        if action.nargs != 0:  # store_true flags take no value
            count = 2 if action.nargs in ("+", "*") and draw(st.booleans()) else 1
            argv += [draw(value) for _ in range(count)]
    if command == ("explore",):
        argv += ["--maps", f"{NOWHERE}/maps.npz"]  # it loads the maps before it binds a port
    return argv + _safety(command, parser)


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS), ids=" ".join)
def test_random_command_lines_end_in_one_line_or_a_result(command, capsys):
    @settings(max_examples=12, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(argv=command_lines(command))
    def check(argv: list[str]) -> None:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own errors (and --help)
            code = exc.code
        err = capsys.readouterr().err
        assert "Traceback" not in err, (argv, err)
        assert code in (0, 2), (argv, code, err)
        if code == 2:
            lines = [line for line in err.strip().splitlines() if not line.startswith("gridnav: warning: ")]
            if lines[0].startswith("usage:"):  # argparse's refusal: its usage, then one error line
                assert ": error: " in lines[-1] and not any(": error: " in line for line in lines[:-1]), (argv, err)
            else:  # the checks' refusal: one line
                assert len(lines) == 1 and lines[0].startswith("gridnav: error: "), (argv, err)

    check()
