"""The composition root: the platform, its runtime, then sources -> sinks -> fusion (docs/architecture.md).

It only chooses and wires; each piece has its owner in :mod:`hilnav.service`: the platform (a ``Board``, or
with ``--sim`` a ``SimRig``: nothing below here asks whether it runs simulated), the runtime (``runtime``:
asyncio and threads, or one thread on a virtual clock), the parts built on both (``builder``, the fusion
step last), the link pump (``link_pump``), the counters and log lines (``report``)."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from functools import partial
from typing import Any

from hilnav.config import HilnavConfig, apply_reload
from hilnav.sdnotify import Notifier
from hilnav.service.board import Board
from hilnav.service.builder import Parts, build, estimator_slot
from hilnav.service.devices import StartupError
from hilnav.service.link_pump import LinkPump
from hilnav.service.params import fusion_params
from hilnav.service.protocols import Platform, Runtime, SteppedClock
from hilnav.service.report import Report, announce_aligned, setup_logging
from hilnav.service.runtime import AsyncRuntime, VirtualRuntime
from hilnav.service.simrig import SimRig
from hilnav.telemetry.health import Health
from hilnav.telemetry.params import Param

EX_UNAVAILABLE = 69  # sysexits.h: a device the service needs is absent or wrong
EX_SOFTWARE = 70


class Service:
    """``await Service(cfg, sim=...).run()`` is the exit status; ``hil_in``/``hil_out``: HIL_SENSOR/HIL_GPS links."""

    def __init__(self, cfg: HilnavConfig, *, sim: bool = False, duration_s: float | None = None,
                 config_source: str = "<defaults>", device_i2c_faults: dict[str, Any] | None = None,
                 sim_profile: Any = None, sim_start_s: float = 0.0, notifier: Any = None,
                 hil_in: str | None = None, hil_out: str | None = None, reload: Any = None) -> None:
        self.cfg, self.sim, self.duration_s, self.config_source = cfg, sim, duration_s, config_source
        self.hil_in_url, self.hil_out_url, self._reload = hil_in, hil_out, reload  # reload: SIGHUP's config
        self._sim_args = {"profile": sim_profile, "device_i2c_faults": device_i2c_faults, "start_s": sim_start_s}
        self.notifier = notifier if notifier is not None else Notifier()
        self.parts = Parts()
        self.slot = estimator_slot(cfg)  # the parameter table's estimator, before anything runs
        self.rig: SimRig | None = None  # with --sim

    def _platform(self, clock: SteppedClock | None) -> Platform:
        if self.sim and self.hil_in_url is None:  # with --hil-in the sensors come from the link
            self.parts.platform = self.rig = SimRig(self.cfg, clock=clock, **self._sim_args)
        else:
            self.parts.platform = Board(self.cfg)
        return self.parts.platform

    def _build(self, rt: Runtime, monotonic: Callable[[], float]) -> None:
        """Everything on the platform and the runtime (builder.build), then the link pump and the report."""
        self.runtime = rt
        self.health, self.watchdog, self.fusion = build(
            self.parts, self.cfg, self.slot, rt, self.notifier, monotonic=monotonic,
            on_aligned=partial(announce_aligned, self.notifier), hil_in=self.hil_in_url, hil_out=self.hil_out_url)
        assert self.parts.mavlink is not None  # build opens the component on every path
        self.links = LinkPump(self.parts.mavlink, self.clock, lambda: self.parts.gps)
        self.report = Report(self.cfg, self.fusion, self.parts, self.health, self.watchdog, rt,
                             after_health=self.links.wake)
        self.parts.attach(rt, self.fusion)
        self.links.attach(rt)
        rt.every("health", 1.0, self.report.health_tick)

    async def run(self) -> int:
        try:
            platform = self._platform(None)
            rt = AsyncRuntime(platform.clock, platform.speed)
            rt.bind(self.reload)  # SIGTERM and SIGINT stop the runtime (run() returns, then _stop); SIGHUP reloads
            self._build(rt, time.monotonic)
        except StartupError as exc:
            logging.getLogger("hilnav").error("%s", exc)
            self._close()
            return EX_UNAVAILABLE
        self.report.log_start(self.sim, self.hil_in_url, self.config_source)
        try:
            await rt.run(self.duration_s)
        finally:
            self._stop()
        return 0

    def reload(self) -> None:  # SIGHUP (systemctl reload): hilnav.config.apply_reload says what changes live
        try:
            self.cfg = apply_reload(self.cfg, self._reload(), self.parts.component)
        except (ValueError, TypeError) as exc:  # a ConfigError, or no reload source: the running config is kept
            logging.getLogger("hilnav").error("reload refused, the running config is kept: %s", exc)

    def open_virtual(self, clock: SteppedClock) -> None:
        """The simulated service on a sim.clock.VirtualClock in one thread, deterministic (StartupError)."""
        self.sim = True
        try:
            self._platform(clock)
            self.virtual = VirtualRuntime(clock, self.cfg.service.i2c_period_s)
            self._build(self.virtual, clock.now)  # no host time in a virtual run
        except StartupError:
            self._close()
            raise

    def advance_virtual(self, duration_s: float) -> None:
        self.virtual.advance(duration_s)

    def close_virtual(self) -> None:
        self.virtual.shutdown()
        self._stop()

    def _stop(self) -> None:
        """After the runtime stopped (both runtimes): STOPPING=1, the last samples in, all closed, the counters."""
        self.notifier.notify("STOPPING=1")
        self.parts.finish(self.fusion)
        self._close()
        self.report.log_summary()

    def _close(self) -> None:
        self.parts.close()
        self.notifier.close()

    clock = property(lambda self: self.parts.platform.clock, doc="the service clock (the platform's)")
    i2c = property(lambda self: self.parts.i2c)
    component = property(lambda self: self.parts.component)
    recorder = property(lambda self: self.parts.recorder)
    gps = property(lambda self: self.parts.gps, doc="the serial GPS receiver, or None")
    sim_world = property(lambda self: self.rig.world if self.rig is not None else None, doc="--sim's truth")
    estimator = property(lambda self: self.slot.estimator, doc="the estimator running now")

    def params(self) -> list[Param]:
        return fusion_params(self.slot)

    def update_health(self) -> Health:  # tests: the report now, between the 1 Hz ticks
        return self.fusion.update_health()
    def injected(self) -> dict[str, int]:  # with --sim: every fault the simulators injected so far, flat
        return self.rig.injected() if self.rig is not None else {}

    def counters(self) -> dict[str, Any]:
        return self.report.counters()  # everything counted, by source


def run_service(cfg: HilnavConfig, **kw: Any) -> int:
    """``hilnav run``: ``kw`` are Service's (sim, duration_s, config_source, sim_start_s, hil_in/out, reload)."""
    setup_logging(cfg.service.log_level)
    return asyncio.run(Service(cfg, **kw).run())


__all__ = ["EX_SOFTWARE", "EX_UNAVAILABLE", "Service", "StartupError", "run_service", "setup_logging"]
