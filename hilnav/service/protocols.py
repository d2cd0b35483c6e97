"""The service's typed seams beside :mod:`hilnav.service.sources`: the :class:`Platform` the devices are
on, the :class:`Clock` everything reads, the :class:`Runtime` that runs it (a
:class:`~hilnav.service.sources.Scheduler` that also takes work from other threads and runs jobs off the
event loop), and the :class:`Sink` the fusion step feeds.

Why a module of its own: these are what the builder hands from one part to the next; typing them here
(instead of ``Any``) lets mypy check every construction in :mod:`hilnav.service.builder` and the
composition root, and nothing here imports a concrete part.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

from hilnav.config import DevicesConfig
from hilnav.samples import NavSolution
from hilnav.service.sources import Sample, Scheduler
from hilnav.telemetry.health import Health

T = TypeVar("T")


class Clock(Protocol):
    """Service seconds: the board's monotonic clock, the simulator's scaled one, or a test's virtual one."""

    def now(self) -> float: ...

    def sleep(self, dt: float) -> None: ...


class SteppedClock(Clock, Protocol):
    """A virtual clock, moved on by hand (:class:`~hilnav.service.runtime.VirtualRuntime`)."""

    def advance(self, dt: float) -> float: ...


class Runtime(Scheduler, Protocol):
    """What the service runs on: :class:`~hilnav.service.runtime.AsyncRuntime` (asyncio and threads) or
    :class:`~hilnav.service.runtime.VirtualRuntime` (one thread on a virtual clock)."""

    def start_worker(self, name: str, step: Callable[[], float], on_exit: Callable[[], None] | None = None,
                     wake: threading.Event | None = None) -> None:
        """As :meth:`Scheduler.start_worker`; ``wake`` set from another thread ends the worker's wait early."""

    def call_soon_threadsafe(self, fn: Callable[[], None]) -> None:
        """From any thread: run ``fn`` on the event loop soon (behind the runtime's barrier)."""

    def call_soon(self, fn: Callable[[], None]) -> None:
        """On the loop: run ``fn`` after the callbacks already due, in the same wake-up (the threadsafe
        form wakes the loop once more through its self-pipe)."""

    def run_job(self, name: str, job: Callable[[], T], done: Callable[[T], None]) -> None:
        """Run ``job`` off the event loop (a thread of the runtime's executor) and then ``done(result)`` on
        the loop; the virtual runtime runs both at once, inline, so that a test stays deterministic. An
        exception of either is counted by the barrier under ``name`` and ``done`` is then not called."""

    def fault_counts(self) -> dict[str, int]:
        """The barrier's count of exceptions, by callback name."""


class Sink(Protocol):
    """Where the fusion step's output goes (the recorder, HIL-out, the MAVLink component), on the loop:
    every call must return promptly (a sink with slow I/O queues and writes from its own worker)."""

    name: str

    def sample(self, s: Sample, now_s: float) -> None:
        """Every sample the fusion step takes, in the order the estimator is fed them."""

    def solution(self, sol: NavSolution, now_s: float) -> bool:
        """A solution the publish gate lets out (at an output instant); True when it went out on a link
        now (the fusion step's sample-to-datagram latency is measured on those)."""

    def health(self, h: Health) -> None:
        """The health report (1 Hz and at every gate transition)."""

    def restarted(self) -> None:
        """The sensors' world restarted (a HIL reset): a new estimate starts from scratch."""


class Platform(Protocol):
    """Where the sources' devices are: the board (:class:`hilnav.service.board.Board`) or the simulators
    (:class:`hilnav.service.simrig.SimRig`). The builder takes the same sources from either: a simulator
    advances itself behind its bus and its port, so that nothing of the production path calls it."""

    @property
    def clock(self) -> Clock: ...

    @property
    def speed(self) -> float:
        """The clock's service seconds per real second: 1 on a board, ``[sim] speed`` for a scaled simulation."""

    @property
    def bus_name(self) -> str: ...

    @property
    def gps_rate_hz(self) -> float:
        """The fix rate the GPS source promises when ``devices.gps_rate_hz`` leaves the receiver alone."""

    @property
    def fast(self) -> bool:
        """Solutions taken at the output instants themselves (a fast simulation reads long bursts)."""

    def open_bus(self) -> Any:
        """A new handle on the I2C bus, smbus2's or a simulated one (called again for every bus reopen)."""

    def devices(self, d: DevicesConfig) -> DevicesConfig:
        """The devices config the GPS receiver is opened with."""

    def injected(self) -> dict[str, int]:
        """Faults injected so far (empty on a board)."""

    def sinks(self) -> list[Sink]:
        """Sinks of the platform's own after the service's (a simulator paced by the samples; none on a board)."""

    def attach(self, rt: Runtime) -> None:
        """The runtime the service runs on, once it runs (a simulator's own work runs on it: its receiver's
        epochs, its worker)."""

    def component_opened(self, component: Any) -> None:
        """The MAVLink component is open (``--sim-truth`` on one of its links reads through it)."""

    def counters(self) -> dict[str, int]:
        """The platform's own counts for the report (``--sim-truth``'s; empty on a board)."""

    def close(self) -> None:
        """Release what the platform holds (after the sources closed)."""


__all__ = ["Clock", "Platform", "Runtime", "Sink", "SteppedClock"]
