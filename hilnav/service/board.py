"""The real board as the service's :class:`~hilnav.service.sources.Platform`: what
:class:`hilnav.service.simrig.SimRig` stands in for with ``--sim``.

Why a module of its own: the builder (:mod:`hilnav.service.builder`) takes its clock, bus opener,
receiver config from a platform, so that it has no ``if sim``; the board's half is this — the
monotonic clock, ``/dev/i2c-N`` through :mod:`drivers.bus`, the config's serial port as it is — and
nothing here does I/O until the builder opens the bus.
"""

from __future__ import annotations

import time
from typing import Any

from drivers.bus import bus_path, open_bus
from hilnav.config import DevicesConfig, HilnavConfig
from hilnav.service.health import DEFAULT_GPS_RATE_HZ
from hilnav.service.protocols import Runtime, Sink


class RealClock:
    """The service clock on a vehicle: monotonic seconds (sample times come from it)."""

    speed = 1.0

    @staticmethod
    def now() -> float:
        return time.monotonic()

    @staticmethod
    def sleep(dt: float) -> None:
        if dt > 0:
            time.sleep(dt)


class Board:
    """The devices of ``cfg.devices`` on this computer (see the module docstring)."""

    fast = False  # at real time the solution is taken at the newest sample (lowest latency)
    speed = 1.0

    def __init__(self, cfg: HilnavConfig) -> None:
        self.cfg = cfg
        self.clock = RealClock()
        self.bus_name = bus_path(cfg.devices.i2c_bus)
        self.gps_rate_hz = DEFAULT_GPS_RATE_HZ  # NMEA's factory 1 Hz, unless devices.gps_rate_hz sets it

    def open_bus(self) -> Any:
        return open_bus(self.cfg.devices.i2c_bus)

    @staticmethod
    def devices(d: DevicesConfig) -> DevicesConfig:
        return d

    @staticmethod
    def injected() -> dict[str, int]:
        return {}

    @staticmethod
    def sinks() -> list[Sink]:
        return []  # a board's devices run by themselves

    def attach(self, rt: Runtime) -> None:
        pass  # a board's devices run by themselves

    def component_opened(self, component: Any) -> None:
        pass  # nothing of a board's reads the links

    @staticmethod
    def counters() -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass  # the sources own the bus and the port


__all__ = ["Board", "RealClock"]
