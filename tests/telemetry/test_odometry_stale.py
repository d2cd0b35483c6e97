"""An autopilot profile's ODOMETRY when the solutions stop (the sensors went): failed at once, no gap.

Before issue 28 nothing was sent between the last solution and the next 1 Hz health report (1.3 s
measured against ArduCopter SITL), long after ArduPilot's own 500 ms timeout. Now the stream goes out
with quality -1 once no solution followed the last valid one for STALE_ODOMETRY_PERIODS of its periods
while the sensors report errors, or for SILENT_STALE_S without (a late solution is not a failed one).
"""

from __future__ import annotations

import itertools
from typing import Any

import pytest

from hilnav.telemetry.config import MavlinkConfig
from hilnav.telemetry.streams import SILENT_STALE_S, STALE_LOOK_S, STALE_ODOMETRY_PERIODS


def _timed(r: Any, sol: Any, seconds: float, t_sol_s: float | None, solution_every_s: float = 0.005,
           skip: tuple[float, float] | None = None) -> list[tuple[float, Any]]:
    """Tick every 10 ms for ``seconds``; publish a solution every ``solution_every_s`` of the clock while
    ``t_sol_s`` is not None (none inside ``skip``); the ODOMETRY sent, with the clock at sending."""
    out: list[tuple[float, Any]] = []
    next_sol = r.now_s
    for _ in range(round(seconds / 0.01)):
        if t_sol_s is not None:
            while next_sol <= r.now_s + 0.01:
                if skip is None or not skip[0] <= next_sol < skip[1]:
                    r.comp.publish(sol(t_s=next_sol, alt_m=503.0, alt_std_m=0.4))
                next_sol += solution_every_s
        out.extend((r.now_s + 0.01, m) for m in r.tick(0.01) if m.get_type() == "ODOMETRY")
    return out


class Errors:
    """The service's I2C error count, as the builder hands it to the schedule."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self) -> int:
        return self.n


def test_stopped_solutions_turn_ardupilots_odometry_failed_within_100_ms_without_a_gap(rig: Any, sol: Any) -> None:
    r = rig(MavlinkConfig(profile="ardupilot"))
    errors = Errors()
    r.comp.schedule.sensor_errors = errors
    sent = _timed(r, sol, 2.0, t_sol_s=0.0)
    last_sol_s = r.now_s
    assert sent and all(m.quality > 0 for _, m in sent[5:])
    errors.n += 1  # the chips stopped answering (a NACK), and no solution comes any more
    sent += _timed(r, sol, 2.0, t_sol_s=None)
    t = [ts for ts, _ in sent]
    failed = [ts for ts, m in sent if m.quality == -1]
    assert failed, "no failed ODOMETRY after the solutions stopped"
    # the first failed one: 2.5 periods (83 ms at 30 Hz) after the last valid one (at the next 10 ms tick)
    last_valid_s = max(ts for ts, m in sent if m.quality > 0)
    assert last_valid_s <= last_sol_s + 1e-9
    assert failed[0] - last_valid_s <= STALE_ODOMETRY_PERIODS / 30.0 + 0.0101
    assert failed[0] - last_sol_s <= 0.1
    gaps = [b - a for a, b in itertools.pairwise(t)]
    assert max(gaps) <= 0.1, max(gaps)
    # and it keeps going at its rate, every one failed, until a solution comes again
    late = [m for ts, m in sent if ts > failed[0]]
    assert len(late) >= 55 and all(m.quality == -1 for m in late)
    again = _timed(r, sol, 0.5, t_sol_s=r.now_s)
    assert again and all(m.quality > 0 for _, m in again)
    assert again[0][0] - sent[-1][0] <= 0.1
    assert r.comp.schedule.stale_events == 1


def test_past_its_periods_without_a_solution_the_stream_is_looked_at_every_stale_look_s(rig: Any, sol: Any) -> None:
    """The solutions stopped but the error that says why comes late (the I2C worker's pass held up): from
    2.5 periods on, the next look is STALE_LOOK_S away, not a period, so that error fails the stream at once."""
    r = rig(MavlinkConfig(profile="ardupilot"))
    errors = Errors()
    r.comp.schedule.sensor_errors = errors
    _timed(r, sol, 1.0, t_sol_s=0.0)
    assert r.comp.next_stale_s() - r.now_s == pytest.approx(STALE_ODOMETRY_PERIODS / 30.0, abs=0.011)
    _timed(r, sol, 0.1, t_sol_s=None)  # past the 83 ms, no error yet: late, not failed
    assert not r.comp.odometry_stale()
    assert r.comp.next_stale_s() - r.now_s == pytest.approx(STALE_LOOK_S)
    errors.n += 1
    sent = _timed(r, sol, STALE_LOOK_S, t_sol_s=None)
    assert r.comp.odometry_stale() and [m.quality for _, m in sent] == [-1]


def test_late_solutions_without_sensor_errors_do_not_fail_the_stream(rig: Any, sol: Any) -> None:
    r = rig(MavlinkConfig(profile="ardupilot"))
    r.comp.schedule.sensor_errors = Errors()
    # a 60 ms hole in the solutions (a busy host) and a 200 ms one (a host that held the worker up): no
    # sensor error, so neither is a failure; the stream only waits
    sent = _timed(r, sol, 3.0, t_sol_s=0.0, skip=(1.0, 1.06))
    sent += _timed(r, sol, 2.0, t_sol_s=r.now_s, skip=(r.now_s + 1.0, r.now_s + 1.2))
    assert sent and all(m.quality > 0 for _, m in sent[5:])
    assert r.comp.schedule.stale_events == 0


def test_a_silent_stop_fails_the_stream_after_silent_stale_s(rig: Any, sol: Any) -> None:
    # a chip gone silent (no error) or a service without an error count: failed after 250 ms, half of
    # ArduPilot's own timeout
    for errors in (Errors(), None):
        r = rig(MavlinkConfig(profile="ardupilot"))
        r.comp.schedule.sensor_errors = errors
        sent = _timed(r, sol, 1.0, t_sol_s=0.0)
        sent += _timed(r, sol, 1.0, t_sol_s=None)
        last_valid_s = max(ts for ts, m in sent if m.quality > 0)
        first_failed_s = min(ts for ts, m in sent if m.quality == -1)
        assert SILENT_STALE_S <= first_failed_s - last_valid_s <= SILENT_STALE_S + 0.0101
        assert r.comp.schedule.stale_events == 1


def test_the_ground_station_profile_never_sends_failed_odometry(rig: Any, sol: Any) -> None:
    r = rig(MavlinkConfig(profile="gcs"))
    assert r.comp.next_stale_s() == float("inf")
    _timed(r, sol, 1.0, t_sol_s=0.0)
    _timed(r, sol, 1.0, t_sol_s=None)
    assert r.comp.next_stale_s() == float("inf") and r.comp.schedule.stale_events == 0
