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


class _Wall:
    """A hand-driven stand-in for time.monotonic (the scaled clock's only source of time)."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_scaled_clock_pauses_through_stalls_and_waits_for_a_lagging_reader(monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.clock

    wall = _Wall()
    monkeypatch.setattr(sim.clock.time, "monotonic", wall)
    c = ScaledClock(20.0, max_step_s=0.005, max_lead_s=0.18)
    wall.t += 0.004
    assert c.now() == pytest.approx(0.08)  # 4 ms of wall at 20x
    wall.t += 0.100  # the whole process stalled: only max_step_s of it counts
    assert c.now() == pytest.approx(0.08 + 0.1)
    assert c.paused_s == pytest.approx(0.095)
    c.checkpoint()  # the worker passes at 0.18 s: the world may run to 0.36 s without it
    for _ in range(20):  # other threads keep reading every 4 ms of wall (80 ms simulated)
        wall.t += 0.004
        t = c.now()
    assert t == pytest.approx(0.36)  # stopped at the lead limit, not 0.18 + 1.6
    c.checkpoint()  # the worker runs again: time goes on from there
    wall.t += 0.004
    assert c.now() == pytest.approx(0.44)
    c.checkpoint(False)  # the worker stopped: no limit
    for _ in range(10):
        wall.t += 0.004
        t = c.now()
    assert t == pytest.approx(0.44 + 0.8)
    with pytest.raises(ValueError, match="max_lead_s"):
        ScaledClock(20.0, max_lead_s=0.1)  # needs max_step_s
    ScaledClock(20.0).checkpoint()  # without a lead limit: nothing to do
