"""sim.clock: the virtual clock never blocks, the scaled clock runs N times faster than the wall."""

from __future__ import annotations

import time

import pytest

from sim.clock import ScaledClock, VirtualClock


def test_virtual_clock_advances_only_when_told() -> None:
    c = VirtualClock(5.0)
    assert c.now() == 5.0
    t_wall = time.monotonic()
    c.sleep(3600.0)  # an hour of simulated sleep
    assert time.monotonic() - t_wall < 0.5
    assert c.now() == 3605.0
    assert c.advance(0.25) == 3605.25
    assert c.monotonic() == c.now()


@pytest.mark.parametrize("bad", [-1e-3, float("nan"), float("inf")])
def test_virtual_clock_refuses_bad_steps(bad: float) -> None:
    c = VirtualClock()
    with pytest.raises(ValueError, match="dt must be"):
        c.sleep(bad)
    with pytest.raises(ValueError, match="dt must be"):
        c.advance(bad)
    assert c.now() == 0.0


def test_scaled_clock_runs_faster_than_real_time() -> None:
    c = ScaledClock(50.0)
    t_wall = time.monotonic()
    c.sleep(1.0)  # one simulated second = 20 ms of wall time
    wall = time.monotonic() - t_wall
    assert 0.015 <= wall < 0.5
    assert c.now() >= 1.0 * 0.95
    with pytest.raises(ValueError, match="speed"):
        ScaledClock(0.0)
