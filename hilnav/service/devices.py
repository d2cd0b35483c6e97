"""The device layer: the drivers built from the config, and the supervisors that keep them running.

* :func:`make_imu`, :func:`make_baro`, :func:`make_gps` build the drivers from the ``[devices]``
  settings (the service and ``hilnav probe`` use the same ones); constructors do no I/O, ``start()``
  brings a chip up.
* a :class:`ChipSupervisor` per I2C chip owns its driver, its fault state and the back-off of a failed
  re-initialisation, and is the chip's exception barrier: a :class:`~drivers.i2c.DeviceError` is a
  counted bus fault; anything else (a closed handle's TypeError, a driver bug) is counted, logged once
  and marks the chip failed, so that it is re-initialised after the back-off instead of killing the
  thread.
* the :class:`BusSupervisor` owns the bus handle; after an error storm it closes it, opens a new one and
  moves *every* driver to it — a chip that kept answering must not keep the closed handle.
* :class:`GpsSource` is the serial receiver as a :class:`~hilnav.service.sources.Source`: an event-loop
  reader on its descriptor, re-registered when the driver reopens the port.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import Any, Protocol

from drivers.gps import GpsError, GpsReceiver
from drivers.i2c import DeviceError, SMBusLike
from drivers.mpu6050 import MPU6050
from drivers.ms5611 import MS5611
from hilnav.config import DevicesConfig
from hilnav.service.sources import Inlet, Scheduler, worth_logging

log = logging.getLogger("hilnav")

#: a chip that fails its re-initialisation is retried after this back-off, doubled up to the maximum
REINIT_BACKOFF_MIN_S = 0.25
REINIT_BACKOFF_MAX_S = 1.0


class StartupError(RuntimeError):
    """A device or port that cannot be used at start-up; the message says what, where, what to check."""


class ImuSettings(Protocol):
    @property
    def mpu_address(self) -> int: ...

    @property
    def mpu_rate_hz(self) -> float: ...

    @property
    def mpu_dlpf_cfg(self) -> int: ...

    @property
    def mpu_accel_range_g(self) -> int: ...

    @property
    def mpu_gyro_range_dps(self) -> int: ...

    @property
    def mpu_orientation(self) -> Any: ...



class BaroSettings(Protocol):
    @property
    def baro_address(self) -> int: ...

    @property
    def baro_osr(self) -> int: ...

    @property
    def baro_check_crc(self) -> bool: ...

    @property
    def baro_d1_per_d2(self) -> int: ...



def make_imu(bus: SMBusLike, d: ImuSettings, *, bus_name: str, clock: Callable[[], float],
             sleep: Callable[[float], None]) -> MPU6050:
    """The MPU-6050 driver of ``[devices]`` (not started: :meth:`MPU6050.start` probes it)."""
    return MPU6050(bus, d.mpu_address, sample_rate_hz=d.mpu_rate_hz, dlpf_cfg=d.mpu_dlpf_cfg,
                   accel_range_g=d.mpu_accel_range_g, gyro_range_dps=d.mpu_gyro_range_dps,
                   orientation=d.mpu_orientation, bus_name=bus_name, clock=clock, sleep=sleep)


def make_baro(bus: SMBusLike, d: BaroSettings, *, bus_name: str, clock: Callable[[], float],
              sleep: Callable[[float], None]) -> MS5611:
    """The MS5611 driver of ``[devices]`` (not started: :meth:`MS5611.start` reads its PROM)."""
    return MS5611(bus, d.baro_address, osr=d.baro_osr, check_crc=d.baro_check_crc, d1_per_d2=d.baro_d1_per_d2,
                  bus_name=bus_name, clock=clock, sleep=sleep)


def make_gps(d: DevicesConfig, *, clock: Callable[[], float], sleep: Callable[[float], None]) -> GpsReceiver:
    """The receiver of ``[devices]`` on ``d.gps_port`` (not started: :meth:`GpsReceiver.start` opens it)."""
    return GpsReceiver(d.gps_port, baudrate=d.gps_baud, protocol=d.gps_protocol, mtk_setup=d.gps_mtk_setup,
                       target_baud=d.gps_target_baud or None, rate_hz=d.gps_rate_hz or None,
                       latency_s=d.gps_latency_s, clock=clock, sleep=sleep)


class ChipSupervisor:
    """One I2C chip in the worker: its driver, fault state and back-off (owned by the worker thread)."""

    def __init__(self, name: str, driver: MPU6050 | MS5611, clock: Callable[[], float]) -> None:
        self.name = name
        self.driver = driver
        self._clock = clock
        self.failed = False
        self.retry_at_s = 0.0
        self.backoff_s = REINIT_BACKOFF_MIN_S
        self.attempts = 0
        self.errors = 0  # passes that failed with a DeviceError
        self.consecutive = 0  # failed passes since its last good one
        self.faults = 0  # exceptions other than DeviceError (a closed handle, a driver bug)
        self.reinits = 0
        self.reinit_failures = 0
        self.last_error = ""

    def run(self, fn: Callable[..., Any], *args: Any) -> bool:
        """``fn(*args)`` behind the barrier: True when it worked. Never raises an Exception."""
        try:
            fn(*args)
        except DeviceError as exc:
            self.errors += 1
            self.consecutive += 1
            self.last_error = str(exc)
            return False
        except Exception as exc:  # not a bus fault: a closed handle (TypeError) or a bug; never fatal
            self.faults += 1
            self.consecutive += 1
            if worth_logging(self.faults):
                log.exception("%s: unexpected %s in the I2C worker (%d so far); re-initialising the chip",
                              self.name.upper(), type(exc).__name__, self.faults)
            self.failed_now(f"{type(exc).__name__}: {exc}")
            return False
        self.consecutive = 0
        return True

    def failed_now(self, problem: str) -> None:
        if not self.failed:
            log.error("%s does not answer; retrying with back-off: %s", self.name.upper(), problem)
        self.failed = True
        self.attempts += 1
        self.last_error = problem
        self.retry_at_s = self._clock() + self.backoff_s
        self.backoff_s = min(REINIT_BACKOFF_MAX_S, 2.0 * self.backoff_s)

    def retry_due(self, now_s: float) -> bool:
        return self.failed and now_s >= self.retry_at_s

    def reinitialise(self, bus: SMBusLike | None = None) -> bool:
        """Probe, reset and configure the chip again (on ``bus`` if given); the driver's counters run on."""
        try:
            self.driver.reinitialise(bus)
        except Exception as exc:  # DeviceError, or a handle that is still closed: retried after the back-off
            self.reinit_failures += 1
            self.failed_now(str(exc))
            return False
        if self.failed:
            log.info("%s answers again: re-initialised after %d failed attempts", self.name.upper(), self.attempts)
        self.failed = False
        self.attempts = 0
        self.consecutive = 0
        self.backoff_s = REINIT_BACKOFF_MIN_S
        self.reinits += 1
        return True


class BusSupervisor:
    """The I2C bus handle and every chip on it (owned by the worker thread after start-up)."""

    def __init__(self, opener: Callable[[], SMBusLike], bus_name: str, storm_errors: int) -> None:
        self.opener = opener
        self.bus_name = bus_name
        self.storm_errors = storm_errors
        self.handle: SMBusLike | None = None
        self.chips: list[ChipSupervisor] = []
        self.consecutive_errors = 0
        self.reopens = 0
        self.reopen_failures = 0

    def open(self) -> SMBusLike:
        """The first handle; StartupError with the fix when the bus cannot be opened."""
        try:
            self.handle = self.opener()
        except OSError as exc:
            raise StartupError(f"cannot open I2C bus {self.bus_name}: {exc}. Check that I2C is enabled "
                               "(raspi-config → Interface Options → I2C) and the user is in the i2c group.") from None
        return self.handle

    def note_pass(self, errors: int) -> None:
        """The errors of one worker pass; ``storm_errors`` in a row reopen the bus."""
        if not errors:
            self.consecutive_errors = 0
            return
        self.consecutive_errors += errors
        if self.consecutive_errors >= self.storm_errors:
            self.consecutive_errors = 0
            self.reopen()

    def reopen(self) -> None:
        """Close the handle, open a new one and move every chip to it: those that took part in the storm
        (or had failed) are re-initialised, the others only rebound (a reopened /dev/i2c-N does not reset
        a chip; the IMU's configuration is read back all the same)."""
        self.reopens += 1
        if worth_logging(self.reopens):
            log.warning("I2C error storm on %s: reopening the bus and re-initialising the sensors (%d times so far)",
                        self.bus_name, self.reopens)
        self.close()
        try:
            new = self.opener()
        except Exception as exc:  # OSError on a board; the chips retry with back-off and reopen it then
            self.reopen_failures += 1
            for chip in self.chips:
                chip.failed_now(f"bus reopen failed: {exc}")
            return
        self.handle = new
        for chip in self.chips:
            chip.driver.rebind(new)
            if chip.failed or chip.consecutive > 0:
                chip.reinitialise()
            elif isinstance(chip.driver, MPU6050):
                chip.run(chip.driver.check_config)

    def ensure_open(self) -> bool:
        """Before a chip's retry: a handle whose reopen failed is opened again first."""
        if self.handle is None:
            self.reopen()
        return self.handle is not None

    def close(self) -> None:
        if self.handle is not None:
            with contextlib.suppress(Exception):
                self.handle.close()  # type: ignore[attr-defined]
        self.handle = None


class GpsSource:
    """The serial receiver as a source: an event-loop reader on its descriptor (see :mod:`.sources`)."""

    name = "gps"
    sensors = ("gps",)

    def __init__(self, make: Callable[[], GpsReceiver]) -> None:
        self._make = make
        self.receiver: GpsReceiver | None = None
        self._sched: Scheduler | None = None
        self._inlet: Inlet | None = None
        self._fd: int | None = None
        self.registrations = 0

    def open(self) -> None:
        """Open the port and set the receiver up; StartupError with the fix when the port cannot be opened."""
        self.receiver = self._make()
        try:
            self.receiver.start()
        except GpsError as exc:
            raise StartupError(str(exc)) from None

    def attach(self, sched: Scheduler, inlet: Inlet) -> None:
        self._sched, self._inlet = sched, inlet
        self._register()
        # a port that is gone has no descriptor to wake the loop: let the driver retry its reopen
        sched.every("gps-port", 1.0, self._check_port)

    def _register(self) -> None:
        rx, sched = self.receiver, self._sched
        assert rx is not None and sched is not None
        fd = rx.fileno() if rx.is_open else None
        if fd == self._fd:
            return
        if self._fd is not None:
            sched.unwatch(self._fd, self._on_readable)
        self._fd = None
        if fd is not None and fd >= 0:
            sched.watch(fd, self._on_readable)
            self._fd = fd
            self.registrations += 1

    def _on_readable(self) -> None:
        rx = self.receiver
        assert rx is not None and self._inlet is not None
        fixes = rx.read_available()
        if fixes:
            self._inlet.push(fixes)
        if not rx.is_open or rx.fileno() != self._fd:
            self._register()

    def _check_port(self) -> None:
        self._register()
        if self._fd is None:
            self._on_readable()

    def detach(self) -> None:
        if self._fd is not None and self._sched is not None:
            self._sched.unwatch(self._fd, self._on_readable)
        self._fd = None

    def counters(self) -> dict[str, dict[str, int]]:
        if self.receiver is None:
            return {}
        return {"gps": {**self.receiver.counters(), "reader_registrations": self.registrations}}

    def error_count(self, sensor: str) -> int:
        if sensor != "gps" or self.receiver is None:
            return 0
        c = self.receiver.counters()
        return c["checksum_errors"] + c["malformed"] + c["port_errors"]

    def close(self) -> None:
        self.detach()
        if self.receiver is not None:
            with contextlib.suppress(Exception):
                self.receiver.close()


__all__ = ["BusSupervisor", "ChipSupervisor", "GpsSource", "StartupError", "make_baro", "make_gps", "make_imu"]
