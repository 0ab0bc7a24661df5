"""Argument checks shared by every package: integers that are not bools, finite numbers, bounds.

numpy is the only import, so that any module (the settings the command line reads among them) may use
these without loading scipy or torch. The messages follow the package's style::

    check_int("n", 0, minimum=1)             # ValueError: n must be a positive int, got 0
    check_int("seed", -1, minimum=0)         # ValueError: seed must be a non-negative int, got -1
    check_int("k", 0, minimum=1, allow_none=True)
                                             # ValueError: k must be a positive int or None, got 0
    check_number("lr", 0.0, above=0)         # ValueError: lr must be a finite number > 0, got 0.0

``note`` adds a parenthesis after the description (``a positive int (pixels per cell) or None``);
``expected`` replaces the whole description where a message says it otherwise.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import numpy as np


def is_int(value: object, *, numpy: bool = True) -> bool:
    """True if ``value`` is a real integer: an ``int`` (or, with ``numpy``, an ``np.integer``), never a bool.

    ``numpy=False`` keeps to Python ints, as the settings dataclasses do.
    """
    types = (int, np.integer) if numpy else int
    return isinstance(value, types) and not isinstance(value, (bool, np.bool_))


def is_number(value: object, *, finite: bool = True, numpy: bool = False) -> bool:
    """True if ``value`` is a number, never a bool: an ``int`` or ``float`` (``np.float64`` is a float), or
    with ``numpy`` any ``np.integer``/``np.floating``; and, with ``finite``, neither NaN nor infinite."""
    types = (int, float, np.integer, np.floating) if numpy else (int, float)
    if not isinstance(value, types) or isinstance(value, (bool, np.bool_)):
        return False
    return not finite or math.isfinite(value)


def _bound(value: float) -> str:
    return f"{value:g}" if isinstance(value, (float, np.floating)) else str(value)


def _int_description(minimum: int | None, maximum: int | None) -> str:
    if maximum is not None:
        return f"an int in [{minimum}, {maximum}]" if minimum is not None else f"an int <= {maximum}"
    if minimum == 1:
        return "a positive int"
    if minimum == 0:
        return "a non-negative int"
    if minimum is not None:
        return f"an int >= {minimum}"
    return "an int"


def _number_description(minimum: float | None, maximum: float | None, above: float | None, below: float | None,
                        finite: bool) -> str:
    low = minimum if minimum is not None else above
    high = maximum if maximum is not None else below
    if low is not None and high is not None:
        left = "[" if minimum is not None else "("
        right = "]" if maximum is not None else ")"
        return f"a number in {left}{_bound(low)}, {_bound(high)}{right}"
    number = "a finite number" if finite else "a number"
    if low is not None:
        return f"{number} {'>=' if minimum is not None else '>'} {_bound(low)}"
    if high is not None:
        return f"{number} {'<=' if maximum is not None else '<'} {_bound(high)}"
    return number


def _message(name: str, value: object, description: str, note: str | None, allow_none: bool,
             expected: str | None) -> str:
    if expected is None:
        expected = description + (f" ({note})" if note else "") + (" or None" if allow_none else "")
    return f"{name} must be {expected}, got {value!r}"


def check_int(name: str, value: object, *, minimum: int | None = None, maximum: int | None = None,
              allow_none: bool = False, numpy: bool = True, note: str | None = None,
              expected: str | None = None) -> int | None:
    """``value`` as an ``int`` if it is a real integer (:func:`is_int`) in ``[minimum, maximum]``.

    Otherwise ``ValueError``: ``f"{name} must be a positive int, got {value!r}"`` for ``minimum=1``,
    ``"a non-negative int"`` for 0, ``"an int >= m"``, ``"an int in [m, M]"``; ``note`` adds ``" (note)"``,
    ``allow_none`` accepts None (returned as is) and adds ``" or None"``; ``expected`` replaces the whole
    description. ``numpy=False`` refuses numpy integers.
    """
    if value is None and allow_none:
        return None
    if (not is_int(value, numpy=numpy) or (minimum is not None and value < minimum)
            or (maximum is not None and value > maximum)):
        raise ValueError(_message(name, value, _int_description(minimum, maximum), note, allow_none, expected))
    return int(value)


def check_number(name: str, value: object, *, minimum: float | None = None, maximum: float | None = None,
                 above: float | None = None, below: float | None = None, finite: bool = True,
                 allow_none: bool = False, numpy: bool = False, note: str | None = None,
                 expected: str | None = None) -> float | None:
    """``value`` as a ``float`` if it is a number (:func:`is_number`) within the bounds given.

    ``minimum``/``maximum`` are included, ``above``/``below`` excluded (give one of each side at most).
    Otherwise ``ValueError``: ``f"{name} must be a finite number > 0, got {value!r}"`` (one bound),
    ``"a number in [0, 1)"`` (two), ``"a finite number"`` (none); ``note``, ``allow_none`` and ``expected``
    as for :func:`check_int`. ``finite=False`` lets NaN and infinities through (as far as the bounds do).
    """
    if minimum is not None and above is not None or maximum is not None and below is not None:
        raise TypeError("give minimum or above, maximum or below, not both")
    if value is None and allow_none:
        return None
    ok = is_number(value, finite=finite, numpy=numpy) and not (
        (minimum is not None and not value >= minimum) or (above is not None and not value > above)
        or (maximum is not None and not value <= maximum) or (below is not None and not value < below))
    if not ok:
        description = _number_description(minimum, maximum, above, below, finite)
        raise ValueError(_message(name, value, description, note, allow_none, expected))
    return float(value)

#: What a path that is not a regular file is, by its ``stat`` mode.
_NOT_REGULAR = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def check_model_file(path: str | os.PathLike, what: str = "model", missing: str = "") -> Path:
    """``path``, if it is a regular file this process can read; else one line naming it and saying what it is.

    ``what`` names the file in the messages (``"PPO model"``, ``"VINPolicy checkpoint"``); ``missing``, if given,
    is the whole message for a path that does not exist.

    Raises:
        FileNotFoundError: nothing is there.
        ValueError: a directory, a FIFO, a device or a socket (``/dev/zero`` would be read forever).
        PermissionError: a regular file that cannot be read.
    """
    p = Path(path)
    where = repr(str(p))
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise FileNotFoundError(missing or f"{what} file {where} does not exist") from None
    except OSError as exc:  # a path through a file, a name too long, a loop of links
        raise FileNotFoundError(missing or f"{what} file {where} cannot be reached ({exc.strerror})") from None
    for test, name in _NOT_REGULAR:
        if test(mode):
            raise ValueError(f"{where} is {name}, not a {what} file")
    if not stat.S_ISREG(mode):
        raise ValueError(f"{where} is not a regular file, so not a {what} file")
    if not os.access(p, os.R_OK):
        raise PermissionError(f"{what} file {where} is not readable (permission denied)")
    return p


__all__ = ["check_int", "check_model_file", "check_number", "is_int", "is_number"]
