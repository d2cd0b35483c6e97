"""The seams of the service: what delivers samples (a :class:`Source`), where they go (an
:class:`Inlet`) and what runs them (a :class:`Scheduler`).

A source of :class:`~hilnav.samples.ImuSample`, :class:`~hilnav.samples.BaroSample` and
:class:`~hilnav.samples.GpsFix` is anything with this shape; the builder
(:mod:`hilnav.service.builder`) picks which ones run. On a board they are :class:`hilnav.service.i2c_worker.I2cSource`
(MPU-6050 + MS5611 on one bus, a worker thread) and :class:`hilnav.service.devices.GpsSource` (the
serial receiver, an event-loop reader); a HIL source (sensors from HIL_SENSOR / HIL_GPS messages) is
one more: it hands what it decodes to ``inlet.push`` on the event loop, and names the sensors it
stands in for in ``sensors`` so that the health report covers them. The devices come from a
:class:`~hilnav.service.protocols.Platform`: the board, or the simulators of ``--sim``.

Threading contract: ``inlet.offer`` may be called from a source's own worker (any thread) and only
queues; ``inlet.push`` must be called on the event loop (the fusion step runs inside it). Samples of
one sensor must arrive in time order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from hilnav.samples import BaroSample, GpsFix, ImuSample

Sample = ImuSample | BaroSample | GpsFix


class Inlet(Protocol):
    """Where sources deliver samples (the fusion step)."""

    def offer(self, samples: Sequence[Sample], gap: bool = False) -> bool:
        """From a worker thread: queue ``samples`` for the event loop (``gap``: the IMU lost samples);
        True when this woke the loop to fuse them now."""

    def push(self, samples: Sequence[Sample]) -> None:
        """On the event loop: fuse ``samples`` now, after anything still queued by :meth:`offer`."""

    def next_output_s(self, after_s: float) -> float:
        """The first output instant after the sample time ``after_s``: a worker times its passes so that
        one reads the sample of each instant as soon as it is there."""

    def restart(self) -> None:
        """On the event loop: the sensors' world restarted (a HIL reset); what follows starts from scratch."""


class Scheduler(Protocol):
    """What runs sources: a real event loop with threads, or the virtual clock's single thread."""

    def start_worker(self, name: str, step: Callable[[], float], on_exit: Callable[[], None] | None = None) -> None:
        """Run ``step`` over and over on a worker of its own; it returns the service seconds to wait."""

    def watch(self, fd: int, callback: Callable[[], None]) -> None:
        """Call ``callback`` on the event loop when ``fd`` is readable."""

    def unwatch(self, fd: int, callback: Callable[[], None]) -> None:
        """Stop calling ``callback`` for ``fd`` (only that one: the number may belong to another port now)."""

    def every(self, name: str, period_s: float, fn: Callable[[], None]) -> None:
        """Call ``fn`` on the event loop every ``period_s`` service seconds."""

    def schedule(self, name: str, fn: Callable[[], float]) -> Callable[[], None]:
        """Call ``fn`` on the event loop, again after the service seconds it returns; the returned
        ``wake()`` (called on the loop) runs it sooner."""


class Source(Protocol):
    """A source of samples for the service."""

    @property
    def name(self) -> str: ...

    @property
    def sensors(self) -> tuple[str, ...]:
        """Which of "imu", "baro", "gps" it delivers."""

    def open(self) -> None:
        """Bring the devices up; raises :class:`hilnav.service.devices.StartupError` naming what and where."""

    def attach(self, sched: Scheduler, inlet: Inlet) -> None:
        """Start delivering to ``inlet`` (a worker, a reader, a message handler)."""

    def counters(self) -> dict[str, dict[str, int]]:
        """Lifetime counters, by device."""

    def error_count(self, sensor: str) -> int:
        """The errors of ``sensor`` so far (SYS_STATUS error counts)."""

    def close(self) -> None:
        """Release the devices (after the scheduler stopped the workers)."""


def rewatch(sched: Scheduler, old_fd: int | None, new_fd: int | None, on_readable: Callable[[], None]) -> int | None:
    """Move ``on_readable``'s watch from ``old_fd`` to ``new_fd`` (a reopened link has a new descriptor, a
    closed one none); returns the descriptor now watched."""
    if new_fd != old_fd:
        if old_fd is not None:
            sched.unwatch(old_fd, on_readable)
        if new_fd is not None:
            sched.watch(new_fd, on_readable)
    return new_fd


def worth_logging(n: int) -> bool:
    """For the n-th occurrence of a counted fault: log the 1st, 10th, 100th, 1000th and every 10000th,
    so that a fault that repeats at 200 Hz is visible in the log without flooding it (the count is exact)."""
    return n in (1, 10, 100, 1000) or (n > 0 and n % 10000 == 0)


__all__ = ["Inlet", "Sample", "Scheduler", "Source", "rewatch", "worth_logging"]
