"""The report: every counter gathered by source, from fake parts; what the service logs when navigation
starts."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest

from hilnav.nav import Estimator, NavConfig
from hilnav.service.builder import Parts
from hilnav.service.report import announce_aligned
from tests.service.fakes import FakeSource, report_of


def test_the_report_gathers_every_counter_by_source(caplog: pytest.LogCaptureFixture) -> None:
    parts = Parts(i2c=FakeSource())  # type: ignore[arg-type]
    report = report_of(parts)
    assert parts.error_count("imu") == 2 and parts.error_count("gps") == 0
    c = report.counters()
    # the I2C worker's own counters join the service's; a device's stay under its name
    assert c["service"]["i2c_loops"] == 7 and "i2c" not in c and c["mpu6050"] == {"samples": 3}
    assert c["service"]["estimator_faults"] == 0 and "estimator_backoffs" in c["service"]
    assert c["gate_entered"]["aligning"] == 0 and set(c["sensors_lost_events"]) == {"imu", "baro", "gps"}
    assert "mavlink" not in c and "recorder" not in c and "platform" not in c  # what is not there
    assert c["barrier_faults"] == {}  # the runtime's: nothing failed
    report.fusion.stats.latency_ms.extend([1.0, 2.0, 3.0])
    caplog.set_level(logging.INFO, "hilnav")
    report.log_summary()
    assert [r.getMessage() for r in caplog.records] == [
        "latency sample→MAVLink: median 2.00 ms, p99 2.00 ms (3)", f"counters: {report.counters()}"]


def test_the_aligned_line_says_how_navigation_started(caplog: pytest.LogCaptureFixture) -> None:
    """A vehicle that was never still (the simulator's armed-board vibration, a restart in flight) starts
    without a gyro bias and with a large 1σ: the log says so instead of implying a static alignment."""
    notes: list[tuple[str, ...]] = []
    notifier = SimpleNamespace(notify=lambda *a: notes.append(a))
    est = Estimator(NavConfig())
    caplog.set_level(logging.INFO, "hilnav")
    for how, words in (("static", "(static alignment, 10 s still: tilt and gyro bias from the means)"),
                       ("forced", "(no still 10 s in 60 s: tilt from the mean specific force, no gyro bias)"),
                       ("in flight", "(in-flight alignment, the vehicle not still: tilt from 2 s of specific "
                                     "force, 1σ ≥ 5 m to start, no gyro bias)"),
                       ("reinitialised", "(re-initialised from the aiding)")):
        est.aligned_by = how
        announce_aligned(notifier, est)
        assert words in caplog.records[-1].getMessage()
    assert len(notes) == 4 and notes[-1][0] == "READY=1"
