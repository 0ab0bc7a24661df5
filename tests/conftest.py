"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.policy import VINPolicy
from gridnav.cli import main
from gridnav_env.datasets import generate_maps

#: The 8x8 VIN shipped before the current one (99.5% on the authors' test set; the current one 99.8%). One
#: obstacle fools it on a few maps in a hundred, the current one almost never, so the tests that need a VIN
#: that attacks do fool (galleries, brute-force checks of the oracles, pinned attack numbers) use this one.
PREVIOUS_VIN8 = Path(__file__).parent / "data" / "vin_8x8_previous.pt"


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    """``gridnav`` ``main(argv)``'s exit status (argparse's ``SystemExit`` code included) and its stderr, which must
    hold no traceback. The tests of the command line's refusals read the one line they expect from it."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


@pytest.fixture(scope="session")
def previous_vin8() -> VINPolicy:
    return VINPolicy.load(PREVIOUS_VIN8, size=8)


@pytest.fixture(scope="session")
def previous_vin8_path() -> str:
    return str(PREVIOUS_VIN8)


@pytest.fixture
def interrupt_on(monkeypatch):
    """``interrupt_on(module, name, call)``: ``module.name`` raises ``KeyboardInterrupt`` at its ``call``-th call
    and runs as it does before that (a run stopped part-way, as Ctrl-C stops it); returns the real function."""

    def patch(module, name: str, call: int):
        real, calls = getattr(module, name), []

        def interrupted(*args, **kwargs):
            calls.append(1)
            if len(calls) == call:
                raise KeyboardInterrupt
            return real(*args, **kwargs)

        monkeypatch.setattr(module, name, interrupted)
        return real

    return patch


@pytest.fixture(scope="session")
def vin8() -> VINPolicy:
    """The shipped 8x8 VIN (a file's own ``vin8`` fixture takes precedence)."""
    return VINPolicy.pretrained(8)


@pytest.fixture(scope="session")
def defence_maps8():
    """1,500 fresh 8x8 maps of their own seed: the adversarial-training and defence tests' maps."""
    return generate_maps(1500, 8, seed=4242)
