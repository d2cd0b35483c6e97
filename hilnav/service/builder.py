"""Building the service from its config: the sources, the MAVLink component, the HIL links and the
recorder, opened on a :class:`~hilnav.service.sources.Platform` and wired to the fusion step; and the
:class:`Parts` they make up, attached to a runtime, finished and closed in one order.

Why a module of its own: construction is the one place that knows every concrete class and the order
devices are opened in, and it is the same for the board (:class:`hilnav.service.board.Board`) and the
simulators (:class:`hilnav.service.simrig.SimRig`) — the platform gives the clock, the bus opener,
the receiver's config and the worker's hooks, so nothing here asks whether it runs simulated.
:func:`build` fills a :class:`Parts` passed in, one part at a time: a start-up that fails half way
(:class:`~hilnav.service.devices.StartupError`) leaves what it had opened in it, for
:meth:`Parts.close`; and a test can build and inspect the parts without running a service.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hilnav.atmosphere import pressure_altitude_m
from hilnav.config import HilnavConfig, MavlinkConfig
from hilnav.replay.record import Recorder
from hilnav.service.board import RealClock
from hilnav.service.devices import GpsSource, make_gps
from hilnav.service.fusion import Fusion, restart
from hilnav.service.health import HealthMonitor, HealthTimeouts, Watchdog
from hilnav.service.hil_source import HilInput
from hilnav.service.i2c_worker import I2cSource
from hilnav.service.noiselearn import AlignmentNoise
from hilnav.service.params import fusion_params
from hilnav.service.sinks import RecorderSink
from hilnav.service.sources import Platform
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.hil import HilOut
from hilnav.telemetry.streams import POSITION_STREAMS, default_rates_hz, grid_hz

log = logging.getLogger("hilnav")


def fastest_rate_hz(mav: MavlinkConfig) -> float:
    """The output grid's rate at start (the component's from then on: it follows rate changes)."""
    rates = default_rates_hz(mav)
    return grid_hz([rates[n] for n in POSITION_STREAMS])


@dataclass
class Parts:
    """What :func:`build` opened; each is None until it is (and stays None when not configured)."""

    platform: Platform | None = None
    i2c: I2cSource | None = None
    gps_source: GpsSource | None = None
    hil: Any = None  # hilnav.service.hil_source.HilInput with --hil-in
    component: MavlinkComponent | None = None
    hil_out: Any = None  # hilnav.telemetry.hil.HilOut with --hil-out
    recorder: RecorderSink | None = None
    hil_out_counters: dict[str, int] = field(default_factory=dict)

    def sources(self) -> list[Any]:
        return [s for s in (self.i2c, self.gps_source, self.hil) if s is not None]

    @property
    def gps(self) -> Any:
        """The serial receiver (its UTC time lifts the signing timestamp), or None."""
        return self.gps_source.receiver if self.gps_source is not None else None

    def error_count(self, sensor: str) -> int:
        """SYS_STATUS's error count of ``sensor``, over every source."""
        return sum(s.error_count(sensor) for s in self.sources())

    def worker_progress(self) -> int:
        """The I2C worker's pass count (the watchdog's proof that it runs)."""
        return self.i2c.stats.i2c_loops if self.i2c is not None else 0

    def attach(self, rt: Any, fusion: Fusion) -> None:
        """Start delivering to ``fusion`` on the runtime ``rt``, and the recorder's worker."""
        if self.platform is not None:
            self.platform.attach(rt)
        for src in (self.gps_source, self.i2c, self.hil):
            if src is not None:
                src.attach(rt, fusion)
        if self.recorder is not None:
            # no exit hook: the recording is finished after the last held samples went in (finish)
            rt.start_worker("hilnav-rec", self.recorder.step, wake=self.recorder.wake)

    def finish(self, fusion: Fusion) -> None:
        """After the workers stopped: what the I2C worker read last into the fusion step (and so into the
        recording), then the recording written out and closed, on this thread (its own has ended)."""
        fusion.take_held()
        if self.recorder is not None:
            self.recorder.finish()

    def close(self) -> None:
        """Everything opened, links first, the platform last; a part that fails to close is logged."""
        for closer in (self.component, self.hil_out, self.hil, self.gps_source, self.i2c, self.platform):
            if closer is not None:
                try:
                    closer.close()
                except Exception:
                    log.exception("closing %s failed", type(closer).__name__)


def build_core(cfg: HilnavConfig, parts: Parts, notifier: Any,
               call_soon: Callable[[Callable[[], None]], None]) -> tuple[HealthMonitor, Watchdog, Fusion]:
    """The event loop's parts, built before any device (on the board's clock until :func:`build` sets the
    platform's): the health monitor (error counts from ``parts``), the watchdog (the I2C worker's passes
    as its proof of life) and the fusion step, learning its noise at alignment with ``noise = "auto"``."""
    health = HealthMonitor(HealthTimeouts.from_config(cfg.service, cfg.devices), parts.error_count)
    watchdog = Watchdog(notifier, time.monotonic, parts.worker_progress)
    fusion = Fusion(cfg.nav, RealClock(), health=health, watchdog=watchdog, component=None, recorder=None,
                    out_period_s=1.0 / fastest_rate_hz(cfg.mavlink), at_instants=False, call_soon=call_soon)
    if cfg.service.noise == "auto":
        fusion.noise = AlignmentNoise(cfg.nav)
    return health, watchdog, fusion


def build(parts: Parts, cfg: HilnavConfig, fusion: Fusion, health: HealthMonitor, watchdog: Watchdog, *,
          hil_in: str | None = None, hil_out: str | None = None) -> None:
    """Open everything ``cfg`` asks for on ``parts.platform`` into ``parts``; raises StartupError naming
    the device or link that failed. With ``hil_in`` the sensors come from HIL messages on that link
    (no I2C, no serial GPS)."""
    platform = parts.platform
    assert platform is not None
    clk = platform.clock
    fusion.clock = clk
    fusion.at_instants = platform.fast
    speed = getattr(clk, "speed", 1.0)  # a virtual clock (tests) has no host to wait for
    health.timeouts = HealthTimeouts.from_config(cfg.service, cfg.devices, speed=speed,
                                                 source_gps_rate_hz=platform.gps_rate_hz)
    if hil_in is not None:
        # the component first: the HIL link shares its identity and signing state
        comp = _open_component(parts, cfg, fusion)
        parts.hil = HilInput(hil_in, comp.mav_factory(len(cfg.mavlink.outputs)), clk, pressure_altitude_m,
                             lambda: restart(fusion))
        _open_source(parts.hil, health)
        watchdog.progress = parts.hil.progress
        return
    devices = platform.devices(cfg.devices)
    parts.i2c = I2cSource(cfg, platform.open_bus, bus_name=platform.bus_name, clock=clk, **platform.worker_hooks())
    parts.gps_source = GpsSource(lambda: make_gps(devices, clock=clk.now, sleep=clk.sleep))
    for src in (parts.i2c, parts.gps_source):
        _open_source(src, health)
    comp = _open_component(parts, cfg, fusion)
    i2c_stats = parts.i2c.stats
    # a sensor error after the last valid ODOMETRY: the stream fails at once when no solution follows
    comp.schedule.sensor_errors = lambda: i2c_stats.i2c_errors
    platform.component_opened(comp)
    if hil_out is not None:
        # a link id after the outputs': one signing state, a stream of its own at the receiver
        parts.hil_out = HilOut(hil_out, comp.mav_factory(len(cfg.mavlink.outputs)), parts.hil_out_counters)
        parts.hil_out.open(clk.now())
        fusion.hil_out = parts.hil_out
    if cfg.record.dir:
        r = cfg.record
        rec = Recorder(r.dir, max_file_bytes=int(r.max_file_mb * 1e6), flush_interval_s=r.flush_interval_s,
                       fsync_interval_s=r.fsync_interval_s)
        parts.recorder = RecorderSink(rec.write, rec.close, interval_s=min(r.flush_interval_s, 1.0))
        fusion.recorder = parts.recorder
        fusion.sinks["recorder"] = parts.recorder


def _open_source(src: Any, health: HealthMonitor) -> None:
    src.open()  # StartupError naming the device
    for name in src.sensors:
        health.sensors[name].present = True


def _open_component(parts: Parts, cfg: HilnavConfig, fusion: Fusion) -> MavlinkComponent:
    comp = parts.component = MavlinkComponent(cfg.mavlink, fusion_params(fusion), fusion.clock.now)
    comp.open()
    fusion.component = comp
    return comp


__all__ = ["Parts", "build", "build_core", "fastest_rate_hz"]
