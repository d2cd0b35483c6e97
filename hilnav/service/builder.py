"""Building the service from its config, in the order the parts depend on each other: the platform
(:class:`~hilnav.service.protocols.Platform`, passed in), the health monitor, the sources and their
devices, the MAVLink component and the HIL links, the recorder, the sinks, and last the fusion step
with all of them (:class:`~hilnav.service.fusion.Fusion`: nothing is set on it afterwards); and the
:class:`Parts` they make up, attached to a runtime, finished and closed in one order.

Why a module of its own: construction is the one place that knows every concrete class and the order
devices are opened in, and it is the same for the board (:class:`hilnav.service.board.Board`) and the
simulators (:class:`hilnav.service.simrig.SimRig`) — the platform gives the clock, the bus opener and
the receiver's config, so nothing here asks whether it runs simulated.
:func:`build` fills a :class:`Parts` passed in, one part at a time: a start-up that fails half way
(:class:`~hilnav.service.devices.StartupError`) leaves what it had opened in it, for
:meth:`Parts.close`; and a test can build and inspect the parts without running a service.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hilnav.atmosphere import pressure_altitude_m
from hilnav.config import HilnavConfig, MavlinkConfig
from hilnav.nav import Estimator
from hilnav.replay.record import Recorder
from hilnav.service.devices import GpsSource, make_gps
from hilnav.service.fusion import EstimatorSlot, Fusion, FusionPolicy
from hilnav.service.health import HealthMonitor, HealthTimeouts, Watchdog
from hilnav.service.hil_source import HilInput
from hilnav.service.i2c_worker import I2cSource
from hilnav.service.noiselearn import AlignmentNoise
from hilnav.service.params import fusion_params
from hilnav.service.protocols import Platform, Runtime, Sink
from hilnav.service.sinks import HilOutSink, MavlinkSink, RecorderSink
from hilnav.service.sources import Source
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
    hil: HilInput | None = None  # --hil-in
    component: MavlinkComponent | None = None
    hil_out: HilOut | None = None  # --hil-out
    recorder: RecorderSink | None = None
    mavlink: MavlinkSink | None = None  # the component as the fusion step's sink
    hil_out_counters: dict[str, int] = field(default_factory=dict)

    def sources(self) -> list[Source]:
        return [s for s in (self.i2c, self.gps_source, self.hil) if s is not None]

    def sinks(self) -> list[Sink]:
        """The fusion step's sinks, in the order each sample reaches them: the recorder first (what
        replay reads), HIL-out, the MAVLink component."""
        out: list[Sink] = [self.recorder] if self.recorder is not None else []
        if self.hil_out is not None:
            out.append(HilOutSink(self.hil_out))
        if self.mavlink is not None:
            out.append(self.mavlink)
        return out

    @property
    def gps(self) -> Any:
        """The serial receiver (its UTC time lifts the signing timestamp), or None."""
        return self.gps_source.receiver if self.gps_source is not None else None

    def error_count(self, sensor: str) -> int:
        """SYS_STATUS's error count of ``sensor``, over every source."""
        return sum(s.error_count(sensor) for s in self.sources())

    def progress(self) -> int:
        """The watchdog's proof that the input lives: the I2C worker's passes, or the HIL messages decoded."""
        if self.hil is not None:
            return self.hil.progress()
        return self.i2c.stats.i2c_loops if self.i2c is not None else 0

    def attach(self, rt: Runtime, fusion: Fusion) -> None:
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


def estimator_slot(cfg: HilnavConfig) -> EstimatorSlot:
    """The estimator the service runs, before anything is opened: the component's parameter table is built
    on it (and ``Service.params()`` reads it without a running service)."""
    return EstimatorSlot(cfg.nav)


def health_monitor(cfg: HilnavConfig, parts: Parts) -> HealthMonitor:
    """The sensors' freshness on the platform's timing (a fast simulation's host jitter, the rate its GPS
    promises), with the error counts of every source in ``parts``."""
    platform = parts.platform
    assert platform is not None
    timeouts = HealthTimeouts.from_config(cfg.service, cfg.devices, speed=platform.speed,
                                          source_gps_rate_hz=platform.gps_rate_hz)
    return HealthMonitor(timeouts, parts.error_count)


def build(parts: Parts, cfg: HilnavConfig, slot: EstimatorSlot, runtime: Runtime, notifier: Any, *,
          monotonic: Callable[[], float], on_aligned: Callable[[Estimator], None] | None = None,
          hil_in: str | None = None, hil_out: str | None = None) -> tuple[HealthMonitor, Watchdog, Fusion]:
    """Open everything ``cfg`` asks for on ``parts.platform`` into ``parts``, then the fusion step with its
    sinks; raises StartupError naming the device or link that failed. With ``hil_in`` the sensors come
    from HIL messages on that link (no I2C, no serial GPS). ``monotonic``: the watchdog's clock (the
    host's; a virtual run's own)."""
    health = health_monitor(cfg, parts)
    open_devices(parts, cfg, slot, health, hil_in=hil_in, hil_out=hil_out)
    watchdog = Watchdog(notifier, monotonic, parts.progress)
    return health, watchdog, build_fusion(parts, cfg, slot, runtime, health, watchdog, on_aligned=on_aligned)


def open_devices(parts: Parts, cfg: HilnavConfig, slot: EstimatorSlot, health: HealthMonitor, *,
                 hil_in: str | None = None, hil_out: str | None = None) -> None:
    """The sources, the MAVLink component (its parameters are ``slot``'s), HIL-out and the recorder."""
    platform = parts.platform
    assert platform is not None
    clk = platform.clock
    if hil_in is not None:
        # the component first: the HIL link shares its identity and signing state
        comp = _open_component(parts, cfg, slot)
        parts.hil = HilInput(hil_in, comp.mav_factory(len(cfg.mavlink.outputs)), clk, pressure_altitude_m)
        _open_source(parts.hil, health)
        return
    devices = platform.devices(cfg.devices)
    parts.i2c = I2cSource(cfg, platform.open_bus, bus_name=platform.bus_name, clock=clk)
    parts.gps_source = GpsSource(lambda: make_gps(devices, clock=clk.now, sleep=clk.sleep))
    for src in (parts.i2c, parts.gps_source):
        _open_source(src, health)
    comp = _open_component(parts, cfg, slot)
    i2c_stats = parts.i2c.stats
    # a sensor error after the last valid ODOMETRY: the stream fails at once when no solution follows
    comp.schedule.sensor_errors = lambda: i2c_stats.i2c_errors
    platform.component_opened(comp)
    if hil_out is not None:
        # a link id after the outputs': one signing state, a stream of its own at the receiver
        parts.hil_out = HilOut(hil_out, comp.mav_factory(len(cfg.mavlink.outputs)), parts.hil_out_counters)
        parts.hil_out.open(clk.now())
    if cfg.record.dir:
        r = cfg.record
        rec = Recorder(r.dir, max_file_bytes=int(r.max_file_mb * 1e6), flush_interval_s=r.flush_interval_s,
                       fsync_interval_s=r.fsync_interval_s)
        parts.recorder = RecorderSink(rec.write, rec.close, interval_s=min(r.flush_interval_s, 1.0))


def build_fusion(parts: Parts, cfg: HilnavConfig, slot: EstimatorSlot, runtime: Runtime, health: HealthMonitor,
                 watchdog: Watchdog, *, on_aligned: Callable[[Estimator], None] | None = None) -> Fusion:
    """The fusion step on the platform's clock, feeding the sinks of ``parts`` and the platform's (after
    them: a simulated receiver paced by the samples, hilnav.service.simrig): the output grid the MAVLink
    component's (it follows rate changes) or, without one, the configured fastest rate's; learning its
    noise at alignment with ``noise = "auto"``."""
    platform = parts.platform
    assert platform is not None
    mav = parts.mavlink
    fixed_period_s = 1.0 / fastest_rate_hz(cfg.mavlink)
    policy = FusionPolicy(out_period_s=mav.output_period_s if mav is not None else lambda: fixed_period_s,
                          at_instants=platform.fast)
    noise = AlignmentNoise(cfg.nav) if cfg.service.noise == "auto" else None
    return Fusion(slot, platform.clock, [*parts.sinks(), *platform.sinks()], policy, health=health,
                  watchdog=watchdog, runtime=runtime,
                  noise=noise, on_aligned=on_aligned)


def _open_source(src: Source, health: HealthMonitor) -> None:
    src.open()  # StartupError naming the device
    for name in src.sensors:
        health.sensors[name].present = True


def _open_component(parts: Parts, cfg: HilnavConfig, slot: EstimatorSlot) -> MavlinkComponent:
    assert parts.platform is not None
    comp = parts.component = MavlinkComponent(cfg.mavlink, fusion_params(slot), parts.platform.clock.now)
    comp.open()
    parts.mavlink = MavlinkSink(comp)
    return comp


__all__ = ["Parts", "build", "build_fusion", "estimator_slot", "fastest_rate_hz", "health_monitor", "open_devices"]
