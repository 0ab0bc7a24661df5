"""gridnav_env.checks: the shared argument checks and their messages."""

import math
import subprocess
import sys

import numpy as np
import pytest

from gridnav_env.checks import check_int, check_number, is_int, is_number


@pytest.mark.parametrize("value", [0, 1, -3, 10**20, np.int64(2), np.int8(-1), np.uint32(7)])
def test_is_int_accepts_ints_and_numpy_ints(value):
    assert is_int(value)


@pytest.mark.parametrize("value", [True, False, np.bool_(True), 1.0, np.float64(1.0), "1", None, [1], 1 + 0j])
def test_is_int_refuses_bools_and_non_ints(value):
    assert not is_int(value)


def test_is_int_numpy_false_keeps_to_python_ints():
    assert is_int(3, numpy=False)
    assert not is_int(np.int64(3), numpy=False)
    assert not is_int(True, numpy=False)


@pytest.mark.parametrize("value", [0, -1.5, 2, 1e300, np.float64(0.5)])
def test_is_number_accepts_finite_numbers(value):
    assert is_number(value)


@pytest.mark.parametrize("value", [True, np.bool_(False), math.nan, math.inf, -math.inf, "1", None, np.float32(1)])
def test_is_number_refuses_bools_non_finite_and_others(value):
    assert not is_number(value)


def test_is_number_options():
    assert is_number(math.inf, finite=False)
    assert is_number(math.nan, finite=False)
    assert not is_number(np.int64(1))
    assert is_number(np.int64(1), numpy=True)
    assert is_number(np.float32(1), numpy=True)
    assert not is_number(np.float32(np.inf), numpy=True)
    assert not is_number(True, numpy=True)


def test_check_int_returns_a_python_int():
    value = check_int("n", np.int64(3), minimum=1)
    assert value == 3 and type(value) is int
    assert check_int("n", -5) == -5


@pytest.mark.parametrize(("kwargs", "value", "message"), [
    ({"minimum": 1}, 0, "n must be a positive int, got 0"),
    ({"minimum": 1}, True, "n must be a positive int, got True"),
    ({"minimum": 1}, 1.0, "n must be a positive int, got 1.0"),
    ({"minimum": 1}, "2", "n must be a positive int, got '2'"),
    ({"minimum": 1}, None, "n must be a positive int, got None"),
    ({"minimum": 0}, -1, "n must be a non-negative int, got -1"),
    ({"minimum": 0}, False, "n must be a non-negative int, got False"),
    ({"minimum": 2}, 1, "n must be an int >= 2, got 1"),
    ({"minimum": 1, "maximum": 5}, 6, "n must be an int in [1, 5], got 6"),
    ({"maximum": 5}, 6, "n must be an int <= 5, got 6"),
    ({}, 1.5, "n must be an int, got 1.5"),
    ({"minimum": 1, "allow_none": True}, 0, "n must be a positive int or None, got 0"),
    ({"minimum": 1, "allow_none": True, "note": "pixels per cell"}, 0,
     "n must be a positive int (pixels per cell) or None, got 0"),
    ({"minimum": 0, "note": "0: off"}, -1, "n must be a non-negative int (0: off), got -1"),
    ({"minimum": 1, "allow_none": True, "expected": "None or a positive int"}, 0,
     "n must be None or a positive int, got 0"),
    ({"minimum": 1, "numpy": False}, np.int64(2), f"n must be a positive int, got {np.int64(2)!r}"),
])
def test_check_int_messages(kwargs, value, message):
    with pytest.raises(ValueError) as info:
        check_int("n", value, **kwargs)
    assert str(info.value) == message


def test_check_int_bounds_are_inclusive_and_none():
    assert check_int("n", 1, minimum=1, maximum=1) == 1
    assert check_int("n", 0, minimum=0) == 0
    assert check_int("n", None, minimum=1, allow_none=True) is None


def test_check_number_returns_a_float():
    value = check_number("x", 2, above=0)
    assert value == 2.0 and type(value) is float
    assert check_number("x", np.int64(2), numpy=True) == 2.0
    assert check_number("x", None, allow_none=True) is None
    assert check_number("x", 0, minimum=0, below=1) == 0.0
    assert check_number("x", 1, minimum=0, maximum=1) == 1.0
    assert check_number("x", math.inf, finite=False) == math.inf


@pytest.mark.parametrize(("kwargs", "value", "message"), [
    ({"above": 0}, 0, "x must be a finite number > 0, got 0"),
    ({"minimum": 0}, -0.5, "x must be a finite number >= 0, got -0.5"),
    ({"minimum": 0}, math.nan, "x must be a finite number >= 0, got nan"),
    ({"minimum": 0}, True, "x must be a finite number >= 0, got True"),
    ({"maximum": 1}, 2, "x must be a finite number <= 1, got 2"),
    ({"below": 1}, 1, "x must be a finite number < 1, got 1"),
    ({"minimum": 0, "below": 1}, 1, "x must be a number in [0, 1), got 1"),
    ({"minimum": 0, "maximum": 1}, 1.5, "x must be a number in [0, 1], got 1.5"),
    ({"above": 0, "maximum": 0.5}, 0, "x must be a number in (0, 0.5], got 0"),
    ({"minimum": 0, "below": 1, "note": "0: off"}, 1, "x must be a number in [0, 1) (0: off), got 1"),
    ({}, math.inf, "x must be a finite number, got inf"),
    ({"finite": False, "above": 0}, "a", "x must be a number > 0, got 'a'"),
    ({"above": 0, "allow_none": True}, 0, "x must be a finite number > 0 or None, got 0"),
    ({"above": 0, "expected": "positive finite numbers"}, -1, "x must be positive finite numbers, got -1"),
    ({}, np.int64(1), f"x must be a finite number, got {np.int64(1)!r}"),
])
def test_check_number_messages(kwargs, value, message):
    with pytest.raises(ValueError) as info:
        check_number("x", value, **kwargs)
    assert str(info.value) == message


def test_check_number_refuses_two_bounds_on_one_side():
    with pytest.raises(TypeError):
        check_number("x", 1, minimum=0, above=0)
    with pytest.raises(TypeError):
        check_number("x", 1, maximum=2, below=2)


def test_checks_module_imports_neither_torch_nor_scipy():
    code = ("import sys, gridnav_env.checks; "
            "print(any(m in sys.modules for m in ('torch', 'scipy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
