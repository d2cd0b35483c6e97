"""The link pump on the virtual runtime with a fake component: ticks when due, watches the links, polls what arrives."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from typing import Any

import pytest

from hilnav.service.link_pump import MAX_SLEEP_S, LinkPump
from hilnav.service.runtime import VirtualRuntime
from hilnav.service.sinks import MavlinkSink
from sim.clock import VirtualClock

PERIOD_S = 0.01


class FakeComponent:
    """The MavlinkComponent calls the link pump makes, recorded; its links' descriptors set by the test."""

    def __init__(self, link: socket.socket) -> None:
        self.link = link
        self.fds: list[int] = []
        self.ticks: list[float] = []
        self.polls: list[float] = []
        self.unix_s: list[float] = []
        self.due_in_s = 5.0
        self.stale = False  # an autopilot's ODOMETRY that turned stale (the solutions stopped)

    def note_unix_time(self, unix_s: float) -> None:
        self.unix_s.append(unix_s)

    def tick(self, now: float) -> None:
        self.ticks.append(now)

    def filenos(self) -> list[int]:
        return list(self.fds)

    def next_due_s(self, now: float) -> float:
        return now + self.due_in_s

    @staticmethod
    def next_stale_s() -> float:
        return float("inf")  # no autopilot profile: nothing turns stale

    def odometry_stale(self) -> bool:
        return self.stale

    def poll(self, now: float) -> None:
        self.polls.append(now)
        self.link.recv(64)  # drained, as the component reads what arrived


class FakeUtc:
    @staticmethod
    def unix_time_s(now: float) -> float | None:
        return 1.7e9 + now


class FakeGps:
    utc = FakeUtc()


@pytest.fixture
def pump_rig() -> Iterator[tuple[socket.socket, socket.socket, VirtualClock, VirtualRuntime, FakeComponent]]:
    """A socket pair (the component's link, the ground station's end), a virtual runtime and the fake."""
    a, b = socket.socketpair()
    clock = VirtualClock()
    try:
        yield a, b, clock, VirtualRuntime(clock, PERIOD_S), FakeComponent(a)
    finally:
        a.close()
        b.close()


def test_the_link_pump_ticks_when_due_watches_the_links_and_polls_what_arrives(pump_rig: Any) -> None:
    a, b, clock, rt, comp = pump_rig
    gps: list[Any] = [None]
    pump = LinkPump(MavlinkSink(comp), clock, lambda: gps[0])  # type: ignore[arg-type]
    pump.attach(rt)
    rt.advance(PERIOD_S)
    assert len(comp.ticks) == 1 and not comp.unix_s  # no receiver: the signing time is left alone
    rt.advance(MAX_SLEEP_S / 2)
    assert len(comp.ticks) == 1  # nothing due for 5 s: it sleeps, at most MAX_SLEEP_S
    comp.fds = [a.fileno()]
    gps[0] = FakeGps()
    rt.advance(MAX_SLEEP_S / 2 + PERIOD_S)
    assert len(comp.ticks) == 2 and pump.fds == {a.fileno()}
    assert comp.unix_s == [pytest.approx(1.7e9 + comp.ticks[-1])]  # lifted by GPS time
    b.send(b"PARAM_REQUEST_LIST")  # a ground station talks back
    rt.advance(PERIOD_S)
    assert len(comp.polls) == 1
    assert len(comp.ticks) == 3 and comp.ticks[-1] == comp.polls[0]  # woken at once: queued replies go out
    comp.fds = []  # the link closed (to be reopened): its descriptor is no longer watched
    rt.advance(MAX_SLEEP_S + PERIOD_S)  # at the next tick, at most MAX_SLEEP_S later
    assert pump.fds == set() and len(comp.ticks) == 4
    b.send(b"x")
    rt.advance(PERIOD_S)
    assert len(comp.polls) == 1


def test_the_link_pump_leaves_due_streams_to_the_fusion_steps_ticks_while_they_come(pump_rig: Any) -> None:
    _, _, clock, rt, comp = pump_rig
    comp.due_in_s = 0.1
    comp.next_reopen_s = lambda: clock.now() + 0.3  # type: ignore[attr-defined]
    sink = MavlinkSink(comp)  # type: ignore[arg-type]
    pump = LinkPump(sink, clock, lambda: None)
    pump.attach(rt)
    rt.advance(PERIOD_S)
    assert pump.tick() == pytest.approx(0.1)  # nobody else ticks: its own schedule
    sink.ticked_s = clock.now()  # a solution ticked the component
    assert pump.tick() == pytest.approx(0.3)  # solutions flowing: only a link to reopen wakes it
    comp.next_reopen_s = lambda: float("inf")  # type: ignore[attr-defined]
    assert pump.tick() == MAX_SLEEP_S  # ... or the backstop
    rt.advance(0.25)
    assert pump.tick() == pytest.approx(0.1)  # they stopped: its own schedule again
    n = len(comp.ticks)
    pump.wake()  # the health report's cue
    rt.advance(PERIOD_S)
    assert len(comp.ticks) == n + 1


def test_the_link_pump_paces_a_stale_odometry_itself_though_solutions_ticked_just_before(pump_rig: Any) -> None:
    """The solutions stopped and ODOMETRY went out failed: nothing ticks the component but this pump, so
    its own schedule (the failed stream's next message) sets the next tick, not the solutions' shortcut."""
    _, _, clock, rt, comp = pump_rig
    comp.due_in_s = 1.0 / 30.0
    comp.next_reopen_s = lambda: float("inf")  # type: ignore[attr-defined]
    sink = MavlinkSink(comp)  # type: ignore[arg-type]
    pump = LinkPump(sink, clock, lambda: None)
    pump.attach(rt)
    rt.advance(PERIOD_S)
    sink.ticked_s = clock.now()  # the last solution, just now
    assert pump.tick() == MAX_SLEEP_S  # solutions flowing: their ticks send the streams
    comp.stale = True  # none followed in time: ODOMETRY is failed, paced by the clock
    assert pump.tick() == pytest.approx(1.0 / 30.0)
