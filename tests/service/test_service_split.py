"""The pieces the composition root wires, each on its own: the link pump on the virtual runtime with a
fake component, the report's counters from fake parts, the parts' close order, and the builder on a
board that has no I2C bus."""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest

from hilnav import config as hconfig
from hilnav.nav import Estimator, NavConfig
from hilnav.service.board import Board
from hilnav.service.builder import Parts, build, build_core
from hilnav.service.devices import StartupError
from hilnav.service.link_pump import MAX_SLEEP_S, LinkPump
from hilnav.service.report import Report
from hilnav.service.runtime import AsyncRuntime, VirtualRuntime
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
    pump = LinkPump(comp, clock, lambda: gps[0])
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
    fusion = type("FakeFusion", (), {"component_ticked_s": -float("inf")})()
    pump = LinkPump(comp, clock, lambda: None, fusion)
    pump.attach(rt)
    rt.advance(PERIOD_S)
    assert pump.tick() == pytest.approx(0.1)  # nobody else ticks: its own schedule
    fusion.component_ticked_s = clock.now()
    assert pump.tick() == pytest.approx(0.3)  # solutions flowing: only a link to reopen wakes it
    comp.next_reopen_s = lambda: float("inf")  # type: ignore[attr-defined]
    assert pump.tick() == MAX_SLEEP_S  # ... or the backstop
    rt.advance(0.25)
    assert pump.tick() == pytest.approx(0.1)  # they stopped: its own schedule again
    n = len(comp.ticks)
    pump.wake()  # the health report's cue
    rt.advance(PERIOD_S)
    assert len(comp.ticks) == n + 1


def test_both_runtimes_stop_watching_a_bound_method() -> None:
    # sources pass ``self._on_readable``: a new bound-method object at each access, equal but not identical
    a, b = socket.socketpair()
    calls: list[int] = []

    class Reader:
        def on_readable(self) -> None:
            calls.append(len(a.recv(64)))

    reader = Reader()
    try:
        rt = VirtualRuntime(VirtualClock(), PERIOD_S)
        rt.watch(a.fileno(), reader.on_readable)
        b.send(b"x")
        rt.advance(PERIOD_S)
        rt.unwatch(a.fileno(), reader.on_readable)
        b.send(b"y")
        rt.advance(PERIOD_S)
        assert calls == [1]

        async def on_asyncio() -> bool:
            art = AsyncRuntime(VirtualClock())
            art.bind()
            art.watch(a.fileno(), reader.on_readable)
            art.unwatch(a.fileno(), reader.on_readable)
            removed = asyncio.get_running_loop().remove_reader(a.fileno())  # False: already removed
            art.restore()
            return removed

        assert asyncio.run(on_asyncio()) is False
    finally:
        a.close()
        b.close()


class FakeSource:
    name = "fake"
    sensors = ("imu",)

    def __init__(self) -> None:
        self.closed = False

    def counters(self) -> dict[str, dict[str, int]]:
        return {"i2c": {"i2c_loops": 7}, "mpu6050": {"samples": 3}}

    def error_count(self, sensor: str) -> int:
        return 2 if sensor == "imu" else 0

    def close(self) -> None:
        self.closed = True


class Failing(FakeSource):
    def close(self) -> None:
        raise OSError("EIO")


def _report(parts: Parts) -> Report:
    cfg = hconfig.from_dict({}, "test")
    health, watchdog, fusion = build_core(cfg, parts, None, lambda fn: None)
    return Report(cfg, fusion, parts, health, watchdog, None)


def test_the_report_gathers_every_counter_by_source(caplog: pytest.LogCaptureFixture) -> None:
    parts = Parts(i2c=FakeSource())  # type: ignore[arg-type]
    report = _report(parts)
    assert parts.error_count("imu") == 2 and parts.error_count("gps") == 0
    c = report.counters()
    # the I2C worker's own counters join the service's; a device's stay under its name
    assert c["service"]["i2c_loops"] == 7 and "i2c" not in c and c["mpu6050"] == {"samples": 3}
    assert c["service"]["estimator_faults"] == 0 and "estimator_backoffs" in c["service"]
    assert c["gate_entered"]["aligning"] == 0 and set(c["sensors_lost_events"]) == {"imu", "baro", "gps"}
    assert "mavlink" not in c and "recorder" not in c and "barrier_faults" not in c  # what is not there
    report.fusion.stats.latency_ms.extend([1.0, 2.0, 3.0])
    caplog.set_level(logging.INFO, "hilnav")
    report.log_summary()
    assert [r.getMessage() for r in caplog.records] == [
        "latency sample→MAVLink: median 2.00 ms, p99 2.00 ms (3)", f"counters: {report.counters()}"]


def test_parts_close_everything_even_when_one_fails(caplog: pytest.LogCaptureFixture) -> None:
    first, last = FakeSource(), FakeSource()
    parts = Parts(platform=last, hil=Failing(), i2c=first)  # type: ignore[arg-type]
    parts.close()
    assert first.closed and last.closed  # the platform last, after a part that failed to close
    assert any("closing Failing failed" in r.getMessage() for r in caplog.records)


def test_a_board_without_its_bus_fails_naming_it_and_leaves_nothing_open() -> None:
    cfg = hconfig.from_dict({"devices": {"i2c_bus": 250}}, "test")
    parts = Parts(platform=Board(cfg))  # the board's constructor does no I/O
    health, watchdog, fusion = build_core(cfg, parts, None, lambda fn: None)
    with pytest.raises(StartupError, match="/dev/i2c-250"):
        build(parts, cfg, fusion, health, watchdog)
    assert parts.component is None  # the devices first: no link was opened for a service that cannot run
    parts.close()


def test_the_i2c_worker_runs_woke_right_after_a_pass_that_woke_the_loop_and_idle_otherwise() -> None:
    from hilnav.service.i2c_worker import I2cSource
    from hilnav.service.simrig import SimRig

    cfg = hconfig.from_dict({}, "test")
    rig = SimRig(cfg, clock=VirtualClock())
    calls: list[str] = []

    class EveryOtherWakes:
        n = 0

        def offer(self, samples: Any, gap: bool = False) -> bool:
            self.n += 1
            calls.append("offer")
            return self.n % 2 == 1

        def push(self, samples: Any) -> None:
            pass

        @staticmethod
        def next_output_s(after_s: float) -> float:
            return -float("inf")

    class OneWorker:
        step: Any = None

        def start_worker(self, name: str, step: Any, on_exit: Any = None) -> None:
            self.step = step

    src = I2cSource(cfg, rig.open_bus, bus_name="sim", clock=rig.clock,
                    idle=lambda: calls.append("idle"), woke=lambda: calls.append("woke"))
    try:
        src.open()
        sched = OneWorker()
        src.attach(sched, EveryOtherWakes())  # type: ignore[arg-type]
        for _ in range(4):
            rig.clock.advance(0.025)
            sched.step()
    finally:
        src.close()
        rig.close()
    assert calls == ["offer", "woke", "offer", "idle"] * 2


def test_the_i2c_passes_read_the_fifo_at_each_output_instant_and_the_baro_between() -> None:
    from hilnav.service.i2c_worker import I2C_PHASE_MARGIN_S, I2cSource
    from hilnav.service.simrig import SimRig
    from hilnav.telemetry.streams import next_output_instant_s

    cfg = hconfig.from_dict({"service": {"i2c_period_s": 0.025}}, "test")
    rig = SimRig(cfg, clock=VirtualClock())
    grid_s = 0.05
    batches: list[tuple[float, list[Any]]] = []

    class Grid:
        def offer(self, samples: Any, gap: bool = False) -> bool:
            batches.append((rig.clock.now(), list(samples)))
            return True

        def push(self, samples: Any) -> None:
            pass

        @staticmethod
        def next_output_s(after_s: float) -> float:
            return next_output_instant_s(after_s, grid_s)

    class OneWorker:
        step: Any = None

        def start_worker(self, name: str, step: Any, on_exit: Any = None) -> None:
            self.step = step

    src = I2cSource(cfg, rig.open_bus, bus_name="sim", clock=rig.clock)
    try:
        src.open()
        sched = OneWorker()
        src.attach(sched, Grid())  # type: ignore[arg-type]
        wait = 0.0
        passes = 0
        while rig.clock.now() < 3.0:
            rig.clock.advance(wait)
            wait = sched.step()
            passes += rig.clock.now() >= 1.0
    finally:
        src.close()
        rig.close()
    imu_reads = [(t, [s for s in b if type(s).__name__ == "ImuSample"]) for t, b in batches if t >= 1.0]
    with_imu = [(t, imu) for t, imu in imu_reads if imu]
    assert len(with_imu) == pytest.approx(2.0 / grid_s, abs=1)  # one FIFO read an output instant ...
    assert passes == pytest.approx(2 * len(with_imu), abs=2)  # ... and a baro pass between two
    for t, imu in with_imu:
        # read within a sample period of each output instant (the first sample at or after it, and the
        # phase margin), the instant's sample then in the FIFO
        instant = next_output_instant_s(t, grid_s) - grid_s
        assert instant + I2C_PHASE_MARGIN_S <= t + 1e-9 <= instant + 0.0051 + I2C_PHASE_MARGIN_S
        assert 9 <= len(imu) <= 11  # ten samples a read at 200 Hz


def test_the_aligned_line_says_how_navigation_started(caplog: pytest.LogCaptureFixture) -> None:
    """A vehicle that was never still (the simulator's armed-board vibration, a restart in flight) starts
    without a gyro bias and with a large 1σ: the log says so instead of implying a static alignment."""
    report = _report(Parts())
    notes: list[tuple[str, ...]] = []
    report.notifier = SimpleNamespace(notify=lambda *a: notes.append(a))
    est = Estimator(NavConfig())
    caplog.set_level(logging.INFO, "hilnav")
    for how, words in (("static", "(static alignment, 10 s still: tilt and gyro bias from the means)"),
                       ("forced", "(no still 10 s in 60 s: tilt from the mean specific force, no gyro bias)"),
                       ("in flight", "(in-flight alignment, the vehicle not still: tilt from 2 s of specific "
                                     "force, 1σ ≥ 5 m to start, no gyro bias)"),
                       ("reinitialised", "(re-initialised from the aiding)")):
        est.aligned_by = how
        report.on_aligned(est)
        assert words in caplog.records[-1].getMessage()
    assert len(notes) == 4 and notes[-1][0] == "READY=1"
