"""Fixtures of the driver tests (the test doubles are in fakes.py)."""

from __future__ import annotations

import pytest

from .fakes import ManualClock


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()
