"""``hilnav --hil-in URL``: the sensors from HIL_SENSOR / HIL_GPS on a MAVLink link, as a
:class:`~hilnav.service.sources.Source` in place of the I2C and GPS sources.

Decoding and the link are :mod:`hilnav.telemetry.hil` (pure, and checked like every link: signing, bounded
reads). This adapter runs it on the event loop: a reader on the link's socket pushes what it decoded to
the fusion step, in arrival order (a simulator sends in time order); a HIL_SENSOR with the reset bit
splits the batch and restarts the fusion step (``inlet.restart``) before the samples after it are fused.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from hilnav.service.devices import StartupError
from hilnav.service.protocols import Clock
from hilnav.service.sources import Inlet, Sample, Scheduler, rewatch
from hilnav.telemetry.hil import HilReset, HilSource

log = logging.getLogger("hilnav")

#: how often a link that could not be read (a reopened socket has a new fd) is looked at again
RECHECK_S = 1.0


class HilInput:
    """The HIL source; ``mav_factory`` is the MAVLink component's (identity and shared signing)."""

    name = "hil"
    sensors = ("imu", "baro", "gps")

    def __init__(self, url: str, mav_factory: Callable[[Any], Any], clock: Clock,
                 pressure_altitude_m: Callable[[float], float]) -> None:
        self.url = url
        self.clock = clock
        self.hil_counters: dict[str, int] = {}
        self.source = HilSource(url, mav_factory, self.hil_counters, pressure_altitude_m)
        self._sched: Scheduler | None = None
        self._inlet: Inlet | None = None
        self._fd: int | None = None

    def open(self) -> None:
        if not self.source.open(self.clock.now()):
            raise StartupError(f"HIL input {self.url} cannot be opened: {self.source.link.last_error}")

    def attach(self, sched: Scheduler, inlet: Inlet) -> None:
        self._sched, self._inlet = sched, inlet
        self._register()
        sched.every("hil-link", RECHECK_S, self._register)

    def _register(self) -> None:
        assert self._sched is not None
        self.source.open(self.clock.now())  # a link that failed is reopened with back-off
        self._fd = rewatch(self._sched, self._fd, self.source.fileno(), self._on_readable)

    def _on_readable(self) -> None:
        assert self._inlet is not None
        batch: list[Sample] = []
        for s in self.source.read(self.clock.now()):
            if isinstance(s, HilReset):
                if batch:
                    self._inlet.push(batch)
                batch = []
                log.info("HIL reset at t = %.3f s: the estimator restarts (aligning again)", s.t_s)
                self._inlet.restart()
                continue
            batch.append(s)
        if batch:
            self._inlet.push(batch)

    def progress(self) -> int:
        """Messages decoded so far (the watchdog's proof that the input lives)."""
        return self.hil_counters.get("hil_sensor", 0) + self.hil_counters.get("hil_gps", 0)

    def counters(self) -> dict[str, dict[str, int]]:
        return {"hil": dict(self.hil_counters)}

    def error_count(self, sensor: str) -> int:
        return self.hil_counters.get("hil_rejected", 0) if sensor == "imu" else 0

    def close(self) -> None:
        if self._sched is not None and self._fd is not None:
            self._sched.unwatch(self._fd, self._on_readable)
        self.source.close()


__all__ = ["HilInput"]
