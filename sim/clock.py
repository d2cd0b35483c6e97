"""Clocks for the simulators: a virtual one for tests, a scaled real one for ``hilnav --sim --speed N``.

Constructors (the contract other packages build against)::

    VirtualClock(t0=0.0)      # now() -> float; sleep(dt) and advance(dt) move time on, never block
    ScaledClock(speed=1.0)    # now() = speed x real monotonic seconds since construction;
                              # sleep(dt) really sleeps dt / speed

Every simulated device takes a ``clock`` object and only ever calls ``clock.now()`` on it, so any
object with a ``now() -> float`` method (seconds, monotonic) will do (:class:`Clock`).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol


class Clock(Protocol):
    """What a simulated device needs of a clock: monotonic seconds."""

    def now(self) -> float: ...


def _check_dt(dt: float, what: str) -> float:
    dt = float(dt)
    if not math.isfinite(dt) or dt < 0.0:
        raise ValueError(f"{what}: dt must be a finite number of seconds >= 0, got {dt!r}")
    return dt


class VirtualClock:
    """A clock that moves only when told to; ``sleep`` advances it instead of blocking.

    Code under test that sleeps (a driver waiting for an MS5611 conversion, a scheduler waiting for
    the next IMU tick) therefore runs as fast as the CPU allows and the same way every time.
    """

    def __init__(self, t0: float = 0.0) -> None:
        t0 = float(t0)
        if not math.isfinite(t0):
            raise ValueError(f"VirtualClock: t0 must be finite, got {t0!r}")
        self._t_s = t0

    def now(self) -> float:
        return self._t_s

    # the name time.monotonic has, for code that takes a ``monotonic`` callable
    monotonic = now

    def advance(self, dt: float) -> float:
        """Move time on by ``dt`` seconds; returns the new time."""
        self._t_s += _check_dt(dt, "VirtualClock.advance")
        return self._t_s

    def sleep(self, dt: float) -> None:
        """Like time.sleep, but instant: the clock advances by ``dt``."""
        self._t_s += _check_dt(dt, "VirtualClock.sleep")

    def __repr__(self) -> str:
        return f"VirtualClock(t={self._t_s:.6f})"


class ScaledClock:
    """Real time, sped up: ``now()`` runs ``speed`` times faster than the wall's monotonic clock.

    Used by ``hilnav --sim --speed N`` so the whole service runs N times faster than real time
    against the simulators. ``now()`` starts at ``t0`` (default 0) at construction: a simulation started
part-way through its profile (``hilnav --sim --sim-start S``).

    ``max_step_s`` (real seconds, optional): when the host stalls the whole process for longer than this
    between two readings of the clock (a virtual machine descheduled for 50-100 ms is common), the
    simulated world pauses for the excess instead of running ahead of the simulators. A simulation
    at 20x would otherwise turn a 100 ms stall of the host into 2 s of a FIFO nobody read — a fault of
    the host, not of the system under test. ``None`` (the default) keeps the clock strictly scaled.

    ``max_lead_s`` (simulated seconds, optional, with ``max_step_s``): how far the world may run ahead of
    the last :meth:`checkpoint`, for a stall of one thread while the others keep reading the clock.
    """

    def __init__(self, speed: float = 1.0, max_step_s: float | None = None,
                 max_lead_s: float | None = None, t0: float = 0.0) -> None:
        speed = float(speed)
        if not math.isfinite(t0) or t0 < 0.0:
            raise ValueError(f"ScaledClock: t0 must be a finite number >= 0, got {t0!r}")
        if not math.isfinite(speed) or speed <= 0.0:
            raise ValueError(f"ScaledClock: speed must be a finite number > 0, got {speed!r}")
        if max_step_s is not None and not max_step_s > 0.0:
            raise ValueError(f"ScaledClock: max_step_s must be > 0 or None, got {max_step_s!r}")
        if max_lead_s is not None and (max_step_s is None or not max_lead_s > 0.0):
            raise ValueError(f"ScaledClock: max_lead_s must be > 0 and needs max_step_s, got {max_lead_s!r}")
        self.speed = speed
        self.max_step_s = max_step_s
        self._start = time.monotonic()
        self._last_real = self._start
        self._t0 = float(t0)
        self._sim = self._t0
        self.paused_s = 0.0  # real seconds of host stalls that the simulated world sat out
        self.max_lead_s = max_lead_s
        self._lead_limit = math.inf
        self._lock = threading.Lock()

    def now(self) -> float:
        if self.max_step_s is None:
            return self._t0 + self.speed * (time.monotonic() - self._start)
        with self._lock:  # read from several threads: one shared, monotonic simulated time
            real = time.monotonic()
            step = real - self._last_real
            self._last_real = real
            if step > self.max_step_s:
                self.paused_s += step - self.max_step_s
                step = self.max_step_s
            sim = self._sim + self.speed * step
            if sim > self._lead_limit:  # the reader has not kept up: the world waits for it
                self.paused_s += (sim - self._lead_limit) / self.speed
                sim = self._lead_limit
            self._sim = sim
            return sim

    monotonic = now

    def checkpoint(self, active: bool = True) -> None:
        """With ``max_lead_s``: the simulated world may run at most ``max_lead_s`` beyond the clock's
        reading at this call. The thread that must keep up with the world (the I2C worker, whose FIFO
        holds a few hundred milliseconds) calls it each pass; when the host or the interpreter holds
        that thread up for longer, the other threads see time stand still until it runs again. A
        fast simulation then tests the service, not the host's scheduling. ``active=False`` lifts the
        limit (the worker stops)."""
        if self.max_lead_s is None:
            return
        with self._lock:
            self._lead_limit = self._sim + self.max_lead_s if active else math.inf

    def sleep(self, dt: float) -> None:
        """Sleep ``dt`` simulated seconds, i.e. ``dt / speed`` real seconds."""
        time.sleep(_check_dt(dt, "ScaledClock.sleep") / self.speed)

    def __repr__(self) -> str:
        return f"ScaledClock(speed={self.speed:g}, t={self.now():.3f})"
