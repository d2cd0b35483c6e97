"""A board without a real-time clock (wall clock 1970): the signing timestamp follows GPS time (RMC)."""

from __future__ import annotations

from datetime import UTC, datetime

from hilnav.daemon import Service
from hilnav.telemetry.signing import signing_timestamp
from sim.clock import VirtualClock

from .conftest import build_cfg


def test_signing_timestamp_follows_gps_time_when_the_wall_clock_is_1970() -> None:
    svc = Service(build_cfg({"mavlink": {"signing_passphrase": "board key"}}), sim=True)
    svc.open_virtual(VirtualClock())
    try:
        comp = svc.component
        assert comp is not None and comp.signing is not None
        comp._wall_clock = lambda: 0.0  # no RTC
        comp.signing.signing.timestamp = 0
        svc.advance_virtual(3.0)  # the simulated receiver's RMC (2026-06-01 12:00 UTC + t) has come in
        gps_unix = svc.gps.utc.unix_time_s(svc.clock.now())
        assert gps_unix is not None
        assert abs(gps_unix - datetime(2026, 6, 1, 12, 0, 3, tzinfo=UTC).timestamp()) < 1.5
        assert comp.signing.timestamp >= signing_timestamp(gps_unix - 1.5)
    finally:
        svc.close_virtual()
