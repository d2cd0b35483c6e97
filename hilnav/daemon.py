"""The composition root: a platform -> sources -> fusion -> sinks, on a runtime (docs/architecture.md).

It only chooses and wires; each piece has its owner in :mod:`hilnav.service`: the platform (a ``Board``, or
with ``--sim`` a ``SimRig``: nothing below here asks whether it runs simulated), the parts built on it
(``builder``), the fusion step (``fusion``), the link pump (``link_pump``), the counters and log lines
(``report``), the runtime (``runtime``: asyncio and threads, or one thread on a virtual clock).
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from hilnav.config import HilnavConfig, apply_reload
from hilnav.nav import Estimator
from hilnav.sdnotify import Notifier
from hilnav.service.board import Board
from hilnav.service.builder import Parts, build, build_core
from hilnav.service.devices import StartupError
from hilnav.service.link_pump import LinkPump
from hilnav.service.params import fusion_params
from hilnav.service.report import Report, setup_logging
from hilnav.service.runtime import AsyncRuntime, VirtualRuntime
from hilnav.service.simrig import SimRig
from hilnav.telemetry.health import Health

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
        self.rig: Any = None  # the SimRig with --sim
        self.runtime: Any = None  # AsyncRuntime or VirtualRuntime, once running
        self.health, self.watchdog, self.fusion = build_core(
            cfg, self.parts, self.notifier, lambda fn: self.runtime.call_soon_threadsafe(fn))
        self.report = Report(cfg, self.fusion, self.parts, self.health, self.watchdog, self.notifier)
        self.fusion.on_aligned = self.report.on_aligned

    def _build(self, clock: Any = None) -> None:
        if self.sim and self.hil_in_url is None:  # with --hil-in the sensors come from the link
            self.parts.platform = self.rig = SimRig(self.cfg, clock=clock, **self._sim_args)
        else:
            self.parts.platform = Board(self.cfg)
        build(self.parts, self.cfg, self.fusion, self.health, self.watchdog, hil_in=self.hil_in_url,
              hil_out=self.hil_out_url)

    def _attach(self, rt: Any) -> None:
        self.runtime = self.report.runtime = rt
        self.parts.attach(rt, self.fusion)
        self.links = LinkPump(self.parts.component, self.clock, lambda: self.parts.gps, self.fusion)
        self.links.attach(rt)
        self.report.after_health = self.links.wake if self.parts.component is not None else None
        rt.every("health", 1.0, self.report.health_tick)

    async def run(self) -> int:
        try:
            self._build()
        except StartupError as exc:
            logging.getLogger("hilnav").error("%s", exc)
            self._close()
            return EX_UNAVAILABLE
        rt = AsyncRuntime(self.clock)
        rt.bind(self.reload)  # SIGTERM and SIGINT stop the runtime (run() returns, then _stop); SIGHUP reloads
        self._attach(rt)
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

    def open_virtual(self, clock: Any) -> None:
        """The simulated service on a sim.clock.VirtualClock in one thread, deterministic (StartupError)."""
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

    clock = property(lambda self: self.fusion.clock, doc="the service clock (the platform's once built)")
    i2c = property(lambda self: self.parts.i2c)
    component = property(lambda self: self.parts.component)
    recorder = property(lambda self: self.parts.recorder)
    gps = property(lambda self: self.parts.gps, doc="the serial GPS receiver, or None")
    sim_world = property(lambda self: self.rig.world if self.rig is not None else None, doc="--sim's truth")

    @property
    def estimator(self) -> Estimator:
        return self.fusion.estimator

    def params(self) -> list[Any]:
        return fusion_params(self.fusion)

    def update_health(self) -> Health:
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
