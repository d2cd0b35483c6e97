"""The composition root: config -> sources -> fusion -> sinks, on a runtime (ARCHITECTURE.md).

What runs where (docs/architecture.md has the whole picture):

* the **sources** (:mod:`hilnav.service.sources`): on a board the I2C source — MPU-6050 + MS5611 on
  one bus, one worker thread, supervised chips and bus (:mod:`hilnav.service.i2c_worker`) — and the
  serial GPS, an event-loop reader (:class:`hilnav.service.devices.GpsSource`);
* the **fusion step** on the event loop (:mod:`hilnav.service.fusion`): the estimator, the publish
  gate, the output grid, the MAVLink component and the recorder sink (which writes from its own thread);
* the **runtime** (:mod:`hilnav.service.runtime`): asyncio and threads for ``hilnav``, or one thread on
  a virtual clock for tests and ``hilnav soak``; both put a barrier around every callback.

``Service(cfg, sim=True)`` takes everything simulated from :class:`hilnav.service.simrig.SimRig` and
builds the same sources from it: nothing below this module asks whether it runs on simulators.
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from typing import Any

from hilnav.config import HilnavConfig
from hilnav.nav import Estimator, NavConfig
from hilnav.samples import PHASE_NAV
from hilnav.sdnotify import Notifier
from hilnav.service.devices import GpsSource, StartupError, make_gps
from hilnav.service.fusion import Fusion, restart
from hilnav.service.health import DEFAULT_GPS_RATE_HZ, HealthMonitor, HealthTimeouts, Watchdog
from hilnav.service.i2c_worker import I2cSource
from hilnav.service.noiselearn import AlignmentNoise
from hilnav.service.params import nav_params
from hilnav.service.runtime import AsyncRuntime, VirtualRuntime
from hilnav.service.sinks import RecorderSink
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.health import Health
from hilnav.telemetry.params import Param

log = logging.getLogger("hilnav")

EX_UNAVAILABLE = 69  # sysexits.h: a device the service needs is absent or wrong
EX_SOFTWARE = 70


class RealClock:
    """The service clock on a vehicle: monotonic seconds (sample times come from it)."""

    speed = 1.0

    @staticmethod
    def now() -> float:
        return time.monotonic()

    @staticmethod
    def sleep(dt: float) -> None:
        if dt > 0:
            time.sleep(dt)


class Service:
    """The navigation service. ``await Service(cfg, sim=...).run()`` returns the exit status."""

    def __init__(self, cfg: HilnavConfig, *, sim: bool = False, duration_s: float | None = None,
                 config_source: str = "<defaults>", device_i2c_faults: dict[str, Any] | None = None,
                 sim_profile: Any = None, sim_start_s: float = 0.0, notifier: Any = None,
                 hil_in: str | None = None, hil_out: str | None = None) -> None:
        self.cfg, self.sim, self.duration_s, self.config_source = cfg, sim, duration_s, config_source
        # --hil-in: the sensors from HIL_SENSOR / HIL_GPS on a link; --hil-out: the simulated ones sent out
        self.hil_in_url, self.hil_out_url = hil_in, hil_out
        self.hil: Any = None  # hilnav.service.hil_source.HilInput
        self.hil_out: Any = None  # hilnav.telemetry.hil.HilOut
        self.hil_out_counters: dict[str, int] = {}
        self._sim_args = {"profile": sim_profile, "device_i2c_faults": device_i2c_faults, "start_s": sim_start_s}
        self.notifier = notifier if notifier is not None else Notifier()
        self.rig: Any = None
        self.clock: Any = RealClock()
        self.i2c: I2cSource | None = None
        self.gps_source: GpsSource | None = None
        self.component: MavlinkComponent | None = None
        self.recorder: RecorderSink | None = None
        self.runtime: Any = None
        self.health = HealthMonitor(HealthTimeouts.from_config(cfg.service, cfg.devices), self._error_count)
        self.watchdog = Watchdog(self.notifier, time.monotonic, self._worker_progress)
        self.fusion = Fusion(cfg.nav, self.clock, health=self.health, watchdog=self.watchdog, component=None,
                             recorder=None, out_period_s=1.0 / self._fastest_rate_hz(), at_instants=False,
                             call_soon=self._call_soon)
        self.fusion.on_aligned = self._on_aligned
        if cfg.service.noise == "auto":
            self.fusion.noise = AlignmentNoise(cfg.nav)

    # --- building -----------------------------------------------------------------------------
    def _fastest_rate_hz(self) -> float:
        """The output grid's rate at start (the component's from then on: it follows rate changes)."""
        from hilnav.telemetry.streams import POSITION_STREAMS, default_rates_hz, grid_hz

        rates = default_rates_hz(self.cfg.mavlink)
        return grid_hz([rates[n] for n in POSITION_STREAMS])

    def params(self) -> list[Param]:
        return nav_params(lambda: self.fusion.estimator.cfg, self.fusion.reconfigure)

    def _build_hil_in(self) -> None:
        """Sensors from HIL messages (no I2C, no serial GPS); the component first: the HIL link shares its
        identity and signing state."""
        from drivers.ms5611 import pressure_altitude_m
        from hilnav.service.hil_source import HilInput

        cfg = self.cfg
        self.component = MavlinkComponent(cfg.mavlink, self.params(), self.clock.now)
        self.component.open()
        self.fusion.component = self.component
        self.hil = HilInput(self.hil_in_url or "", self.component.mav_factory(len(cfg.mavlink.outputs)), self.clock,
                            pressure_altitude_m, lambda: restart(self.fusion))
        self.hil.open()  # StartupError naming the link
        for name in self.hil.sensors:
            self.health.sensors[name].present = True
        self.watchdog.progress = self.hil.progress

    def _build(self, clock: Any = None) -> None:
        if self.hil_in_url is not None:
            self._build_hil_in()
            return
        cfg, devices, gps_rate_hz = self.cfg, self.cfg.devices, DEFAULT_GPS_RATE_HZ
        hooks: dict[str, Any] = {}
        opener: Any
        if self.sim:
            from hilnav.service.simrig import SimRig

            rig = self.rig = SimRig(cfg, clock=clock, **self._sim_args)
            self.clock, opener, bus_name = rig.clock, rig.open_bus, rig.bus_name
            devices, gps_rate_hz = rig.devices(cfg.devices), rig.gps_rate_hz
            hooks = {"before_pass": rig.before_pass, "idle": rig.idle, "on_exit": rig.worker_exit}
        else:
            from drivers.bus import bus_path, open_bus

            opener, bus_name = (lambda: open_bus(cfg.devices.i2c_bus)), bus_path(cfg.devices.i2c_bus)
        clk = self.clock
        self.fusion.clock = clk
        # a fast simulation reads long bursts: its solutions are taken at the output instants themselves
        self.fusion.at_instants = self.sim and cfg.sim.speed > 1.0
        speed = getattr(clk, "speed", 1.0)  # a virtual clock (tests) has no host to wait for
        self.health.timeouts = HealthTimeouts.from_config(cfg.service, cfg.devices, speed=speed,
                                                          source_gps_rate_hz=gps_rate_hz)
        self.i2c = I2cSource(cfg, opener, bus_name=bus_name, clock=clk, **hooks)
        self.gps_source = GpsSource(lambda: make_gps(devices, clock=clk.now, sleep=clk.sleep))
        for src in (self.i2c, self.gps_source):
            src.open()  # StartupError naming the device
            for name in src.sensors:
                self.health.sensors[name].present = True
        self.component = MavlinkComponent(cfg.mavlink, self.params(), clk.now)
        self.component.open()
        self.fusion.component = self.component
        if self.hil_out_url is not None:
            from hilnav.telemetry.hil import HilOut

            # a link id after the outputs': one signing state, a stream of its own at the receiver
            self.hil_out = HilOut(self.hil_out_url, self.component.mav_factory(len(cfg.mavlink.outputs)),
                                  self.hil_out_counters)
            self.hil_out.open(clk.now())
            self.fusion.hil_out = self.hil_out
        if cfg.record.dir:
            from hilnav.replay.record import Recorder

            r = cfg.record
            rec = Recorder(r.dir, max_file_bytes=int(r.max_file_mb * 1e6), flush_interval_s=r.flush_interval_s,
                           fsync_interval_s=r.fsync_interval_s)
            self.recorder = RecorderSink(rec.write, rec.close, interval_s=min(r.flush_interval_s, 1.0))
            self.fusion.recorder = self.recorder
            self.fusion.sinks["recorder"] = self.recorder

    def _attach(self, rt: Any) -> None:
        self.runtime = rt
        assert self.component is not None
        for src in (self.gps_source, self.i2c, self.hil):
            if src is not None:
                src.attach(rt, self.fusion)
        if self.recorder is not None:
            # no exit hook: the recording is finished after the last held samples went in (_finish)
            rt.start_worker("hilnav-rec", self.recorder.step, wake=self.recorder.wake)
        rt.every("health", 1.0, self._health_tick)
        self._mav_wake = rt.schedule("mavlink", self._mavlink_tick)
        self._link_fds: set[int] = set()
        self._next_status_s = 0.0

    def _call_soon(self, fn: Any) -> None:
        self.runtime.call_soon_threadsafe(fn)

    # --- periodic work on the loop ------------------------------------------------------------
    def _health_tick(self) -> None:
        self.fusion.update_health()
        if (now := self.clock.now()) >= self._next_status_s:
            log.info("%s", self.fusion.status_line())
            self._next_status_s = now + 10.0

    def _mavlink_tick(self) -> float:
        """Ticks the component when something is due (heartbeat, status streams, queued parameters, a
        link to reopen) or a link delivered input; the position streams go out from the fusion step."""
        comp, now = self.component, self.clock.now()
        assert comp is not None
        gps = self.gps
        if gps is not None and (unix_s := gps.utc.unix_time_s(now)) is not None:
            comp.note_unix_time(unix_s)  # the signing timestamp never falls behind GPS time (no RTC)
        comp.tick(now)
        fds = set(comp.filenos())  # readers on the links (a ground station talks back; a reopened link has a new fd)
        for fd in self._link_fds - fds:
            self.runtime.unwatch(fd, self._on_link_readable)
        for fd in fds - self._link_fds:
            self.runtime.watch(fd, self._on_link_readable)
        self._link_fds = fds
        return min(comp.next_due_s(now) - now, 1.0)

    def _on_link_readable(self) -> None:
        assert self.component is not None
        self.component.poll(self.clock.now())
        self._mav_wake()  # a PARAM_REQUEST_LIST queues values: the MAVLink tick sends them

    def _on_aligned(self, e: Estimator) -> None:
        log.info("aligned: navigating in %s mode (baro datum %+.2f m%s); GPS %s", e.cfg.mode, e.datum_m,
                 "" if e.datum_known else ", to be learnt at the first fix", "valid" if e.gps_valid else "invalid")
        self.notifier.notify("READY=1", f"STATUS=navigating ({e.cfg.mode})")

    def _worker_progress(self) -> int:
        return self.i2c.stats.i2c_loops if self.i2c is not None else 0

    def _error_count(self, sensor: str) -> int:
        return sum(s.error_count(sensor) for s in (self.i2c, self.gps_source, self.hil) if s is not None)

    # --- running ------------------------------------------------------------------------------
    async def run(self) -> int:
        try:
            self._build()
        except StartupError as exc:
            log.error("%s", exc)
            self._close()
            return EX_UNAVAILABLE
        rt = AsyncRuntime(self.clock)
        rt.bind()
        self._attach(rt)
        sensors = (f"{self.clock.speed:g}× real time" if self.sim else
                   f"sensors from HIL messages on {self.hil_in_url}" if self.hil_in_url else "real sensors")
        log.info("hilnav %s: %s; MAVLink %s (sysid %d, compid %d, %s); config %s",
                 "simulation" if self.sim else "service", sensors, ", ".join(self.cfg.mavlink.outputs),
                 self.cfg.mavlink.system_id,
                 self.component.component_id if self.component else 0, self.cfg.mavlink.identity, self.config_source)
        log.info("initialisation: hold still for the %g s static alignment (in motion: an in-flight alignment)",
                 self.cfg.nav.align_s)
        try:
            await rt.run(self.duration_s)
        finally:
            self.notifier.notify("STOPPING=1")
            self._finish()
            self._close()
            self._log_summary()
        return 0

    def open_virtual(self, clock: Any) -> None:
        """The simulated service on ``clock`` (a :class:`sim.clock.VirtualClock`) in one thread:
        :meth:`advance_virtual` runs the same worker pass, fusion step, GPS read and health update as
        :meth:`run`, deterministically and as fast as the CPU allows. Raises StartupError."""
        self.sim = True
        try:
            self._build(clock)
        except StartupError:
            self._close()
            raise
        self.watchdog.monotonic = self.clock.now  # no host time in a virtual run
        self._attach(VirtualRuntime(self.clock, self.cfg.service.i2c_period_s))

    def advance_virtual(self, duration_s: float) -> None:
        self.runtime.advance(duration_s)

    def close_virtual(self) -> None:
        self.runtime.shutdown()
        self._finish()
        self._close()

    def _finish(self) -> None:
        """After the workers stopped: what the I2C worker read last into the fusion step (and so into the
        recording), then the recording written out and closed, on this thread (its own has ended)."""
        self.fusion.take_held()
        if self.recorder is not None:
            self.recorder.finish()

    def _close(self) -> None:
        for closer in (self.component, self.hil_out, self.hil, self.gps_source, self.i2c, self.rig):
            if closer is not None:
                try:
                    closer.close()
                except Exception:
                    log.exception("closing %s failed", type(closer).__name__)
        self.notifier.close()

    def _log_summary(self) -> None:
        lat = sorted(self.fusion.stats.latency_ms)
        if lat:
            log.info("latency sample→MAVLink: median %.2f ms, p99 %.2f ms (%d)", lat[len(lat) // 2],
                     lat[int(0.99 * (len(lat) - 1))], len(lat))
        log.info("counters: %s", self.counters())

    # --- what the tests and tools read ------------------------------------------------------------
    @property
    def estimator(self) -> Estimator:
        return self.fusion.estimator

    @property
    def sim_world(self) -> Any:
        return self.rig.world if self.rig is not None else None

    @property
    def gps(self) -> Any:
        return self.gps_source.receiver if self.gps_source is not None else None

    def update_health(self) -> Health:
        return self.fusion.update_health()

    def injected(self) -> dict[str, int]:
        """With --sim: every fault the simulators injected so far, flat."""
        return self.rig.injected() if self.rig is not None else {}

    def counters(self) -> dict[str, Any]:
        """Everything counted, by source (logged at exit, and by ``hilnav soak``)."""
        dev: dict[str, dict[str, int]] = {}
        for src in (self.i2c, self.gps_source, self.hil):
            if src is not None:
                dev.update(src.counters())
        out: dict[str, Any] = {"service": {**self.fusion.stats.as_dict(), **dev.pop("i2c", {}),
                                           "watchdog_pets": self.watchdog.pets},
                               "estimator": self.estimator.all_counters(), **dev,
                               "gate_entered": dict(self.fusion.gate.counts)}
        if self.component is not None:
            out["mavlink"] = dict(self.component.counters)
        if self.hil_out is not None:
            out["hil_out"] = dict(self.hil_out_counters)
        if self.recorder is not None:
            out["recorder"] = self.recorder.counters()
        if self.runtime is not None:
            out["barrier_faults"] = dict(self.runtime.barrier.faults)
        out["sensors_lost_events"] = self.health.lost_events()
        return out


def setup_logging(level: str = "info") -> None:
    """Log lines to stderr; under systemd (JOURNAL_STREAM set) without our own timestamp (the journal adds one)."""
    import os

    fmt = "%(levelname)s %(message)s" if os.environ.get("JOURNAL_STREAM") else "%(asctime)s %(levelname)s %(message)s"
    logging.basicConfig(level=getattr(logging, level.upper()), format=fmt, stream=sys.stderr, force=True)


def run_service(cfg: HilnavConfig, *, sim: bool, duration_s: float | None, config_source: str,
                sim_start_s: float = 0.0, hil_in: str | None = None, hil_out: str | None = None) -> int:
    setup_logging(cfg.service.log_level)
    svc = Service(cfg, sim=sim, duration_s=duration_s, config_source=config_source, sim_start_s=sim_start_s,
                  hil_in=hil_in, hil_out=hil_out)
    return asyncio.run(svc.run())


__all__ = ["EX_SOFTWARE", "EX_UNAVAILABLE", "PHASE_NAV", "NavConfig", "Service", "StartupError", "run_service"]
