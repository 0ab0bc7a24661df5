"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.policy import VINPolicy

#: The 8x8 VIN shipped before the current one (99.5% on the authors' test set; the current one 99.8%). One
#: obstacle fools it on a few maps in a hundred, the current one almost never, so the tests that need a VIN
#: that attacks do fool (galleries, brute-force checks of the oracles, pinned attack numbers) use this one.
PREVIOUS_VIN8 = Path(__file__).parent / "data" / "vin_8x8_previous.pt"


@pytest.fixture(scope="session")
def previous_vin8() -> VINPolicy:
    return VINPolicy.load(PREVIOUS_VIN8, size=8)


@pytest.fixture(scope="session")
def previous_vin8_path() -> str:
    return str(PREVIOUS_VIN8)
