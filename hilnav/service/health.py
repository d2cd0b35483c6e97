"""Sensor freshness and health, with timeouts derived once from the devices config.

A sensor is healthy when it is fitted, fresh and changing (ArduPilot's healthy = fresh and changing).
The timeouts: ``service.sensor_timeout_s`` for the IMU and the baro; for the GPS the longer of that and
three fix periods at ``devices.gps_rate_hz`` — or, when the receiver's rate is left alone
(``gps_rate_hz = 0``), at the rate its source promises (1 Hz, the NMEA default, for a receiver on a
serial port; the simulator's rate with ``--sim``). A clock faster than real time multiplies the host's
scheduling jitter by its speed, so 50 ms of it (in real time) is allowed on top.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hilnav.config import DevicesConfig, ServiceConfig
from hilnav.telemetry.health import Health, SensorHealth

log = logging.getLogger("hilnav")

SENSORS = ("imu", "baro", "gps")
#: a receiver whose rate is left alone sends NMEA at 1 Hz (its factory default)
DEFAULT_GPS_RATE_HZ = 1.0
#: fix periods without a fix before the GPS is lost
GPS_PERIODS_LOST = 3.0
#: real seconds of host scheduling jitter allowed for on a clock faster than real time
HOST_JITTER_S = 0.05


@dataclass(frozen=True)
class HealthTimeouts:
    imu_s: float
    baro_s: float
    gps_s: float
    stale_samples: int

    @classmethod
    def from_config(cls, service: ServiceConfig, devices: DevicesConfig, *, speed: float = 1.0,
                    source_gps_rate_hz: float = DEFAULT_GPS_RATE_HZ) -> HealthTimeouts:
        timeout = service.sensor_timeout_s
        if speed > 1.0:
            timeout += HOST_JITTER_S * speed
        rate_hz = devices.gps_rate_hz or source_gps_rate_hz
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"the GPS source's rate must be a positive number of Hz, got {rate_hz}")
        return cls(imu_s=timeout, baro_s=timeout, gps_s=max(timeout, GPS_PERIODS_LOST / rate_hz),
                   stale_samples=service.stale_samples)

    def for_sensor(self, name: str) -> float:
        return {"imu": self.imu_s, "baro": self.baro_s, "gps": self.gps_s}[name]


@dataclass
class SensorState:
    """Freshness and 'changing' of one sensor, written by the fusion step (event loop)."""

    name: str
    present: bool = False
    last_t: float = -math.inf
    last_value: Any = None
    same_count: int = 0
    samples: int = 0
    errors: int = 0
    lost_events: int = 0
    healthy: bool = False

    def seen(self, t_now: float, value: Any) -> None:
        self.samples += 1
        self.last_t = t_now
        if value == self.last_value:
            self.same_count += 1
        else:
            self.same_count = 0
            self.last_value = value


class HealthMonitor:
    """Turns freshness and driver error counts into :class:`Health` (owned by the event loop)."""

    def __init__(self, timeouts: HealthTimeouts, error_count: Callable[[str], int]) -> None:
        self.timeouts = timeouts
        self.error_count = error_count
        self.sensors = {n: SensorState(n) for n in SENSORS}

    def sensor_health(self, now: float) -> dict[str, SensorHealth]:
        out: dict[str, SensorHealth] = {}
        t = self.timeouts
        for name, st in self.sensors.items():
            fresh = (now - st.last_t) <= t.for_sensor(name)
            changing = st.same_count < t.stale_samples
            healthy = st.present and fresh and changing
            if st.healthy and not healthy and st.samples:
                st.lost_events += 1
                log.warning("%s lost: %s", name.upper(), "no fresh samples" if not fresh else "values stuck")
            elif healthy and not st.healthy and st.samples and st.lost_events:
                log.info("%s back", name.upper())
            st.healthy = healthy
            st.errors = self.error_count(name)
            out[name] = SensorHealth(present=st.present, enabled=st.present, healthy=healthy, error_count=st.errors)
        return out

    @staticmethod
    def report(sensors: dict[str, SensorHealth], *, navigating: bool, booting: bool, reason: str) -> Health:
        return Health(imu=sensors["imu"], baro=sensors["baro"], gps=sensors["gps"], navigating=navigating,
                      booting=booting, nav_lost_reason=reason)

    def lost_events(self) -> dict[str, int]:
        return {n: s.lost_events for n, s in self.sensors.items()}





class Watchdog:
    """systemd's watchdog, petted only on proof: :meth:`prove` is called by the fusion step when a
    solution went out, or when the state that withholds it is the one HEARTBEAT reports; and the I2C
    worker (``progress``: its pass count) must have moved since the previous pet. A dead worker, a fusion
    step that stopped, or a solution withheld without saying so, and systemd restarts the service."""

    def __init__(self, notifier: Any, monotonic: Callable[[], float],
                 progress: Callable[[], int] | None = None) -> None:
        self.notifier = notifier
        self.monotonic = monotonic
        self.progress = progress
        self._last_pet = -math.inf
        self._last_progress = -1
        self.pets = 0
        self.refused = 0  # due, but the worker had not moved

    def prove(self) -> None:
        iv = self.notifier.watchdog_interval_s
        if iv is None:
            return
        t = self.monotonic()
        if t - self._last_pet < iv:
            return
        if self.progress is not None:
            p = self.progress()
            if p == self._last_progress:
                self.refused += 1
                return
            self._last_progress = p
        self._last_pet = t
        self.pets += 1
        self.notifier.notify("WATCHDOG=1")

__all__ = ["HealthMonitor", "HealthTimeouts", "SensorState", "Watchdog"]
