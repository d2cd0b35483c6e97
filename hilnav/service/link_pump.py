"""The MAVLink link pump, on the event loop: the component's ticks between the fusion step's, and its
links' input.

The position streams go out from the fusion step (:mod:`hilnav.service.fusion`), at each output
instant. Everything else the component sends — HEARTBEAT, the status streams, queued PARAM_VALUEs, a
link to reopen — is due on its own schedule, and a ground station talks back on the links. Why a class
of its own: it is the only code that watches the links' file descriptors, which change whenever a link
reopens, and it keeps the signing timestamp from falling behind GPS time; both are tested on the
virtual runtime with a fake component (tests/service/test_link_pump.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hilnav.service.protocols import Clock
from hilnav.service.sinks import MavlinkSink
from hilnav.service.sources import Scheduler

#: the longest the pump sleeps when nothing is due (a reopened link is looked at within this)
MAX_SLEEP_S = 1.0
#: the fusion step ticked the component this recently: its ticks (one per output instant) send what
#: falls due, and the pump sleeps up to MAX_SLEEP_S (each wake-up of the loop costs more than a tick)
FUSION_TICKING_S = 0.2


class LinkPump:
    """``sink`` is the fusion step's :class:`~hilnav.service.sinks.MavlinkSink` (its component, and when a
    solution last ticked it: the due streams are left to those ticks); ``gps()`` the serial receiver or
    None (its UTC time lifts the signing timestamp: the board has no RTC)."""

    def __init__(self, sink: MavlinkSink, clock: Clock, gps: Callable[[], Any]) -> None:
        self.sink = sink
        self.component = sink.component
        self.clock = clock
        self.gps = gps
        self.fds: set[int] = set()
        self._sched: Scheduler | None = None
        self._wake: Callable[[], None] = lambda: None

    def attach(self, sched: Scheduler) -> None:
        self._sched = sched
        self._wake = sched.schedule("mavlink", self.tick)

    def tick(self) -> float:
        """Tick the component; watch the links' current descriptors; the service seconds until the next
        thing is due."""
        comp, now = self.component, self.clock.now()
        gps = self.gps()
        if gps is not None and (unix_s := gps.utc.unix_time_s(now)) is not None:
            comp.note_unix_time(unix_s)  # the signing timestamp never falls behind GPS time
        comp.tick(now)
        fds = set(comp.filenos())  # a ground station talks back; a reopened link has a new fd
        sched = self._sched
        assert sched is not None
        for fd in self.fds - fds:
            sched.unwatch(fd, self.on_readable)
        for fd in fds - self.fds:
            sched.watch(fd, self.on_readable)
        self.fds = fds
        if now - self.sink.ticked_s < FUSION_TICKING_S and not comp.odometry_stale():
            # solutions are flowing: their ticks send the time-paced streams and queued PARAM_VALUEs;
            # this one wakes for a link to reopen (they do not), at a health report (wake()), when
            # an autopilot's ODOMETRY turns stale (the solutions stopped: it goes out failed at once),
            # or within MAX_SLEEP_S of the solutions stopping. Once it is stale no solution ticks the
            # component any more: its own schedule paces the failed ODOMETRY (and everything else)
            return min(comp.next_reopen_s() - now, comp.next_stale_s() - now, MAX_SLEEP_S)
        return min(comp.next_due_s(now) - now, MAX_SLEEP_S)

    def wake(self) -> None:
        """Tick now (on the loop): after a health report, so that a change of state goes out at once."""
        self._wake()

    def on_readable(self) -> None:
        self.component.poll(self.clock.now())
        self._wake()  # a PARAM_REQUEST_LIST queues values: the tick sends them now, not at the next due


__all__ = ["MAX_SLEEP_S", "LinkPump"]
