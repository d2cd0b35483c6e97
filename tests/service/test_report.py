"""The report: every counter gathered by source, from fake parts."""

from __future__ import annotations

import logging

import pytest

from hilnav.service.builder import Parts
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
