"""What the service tells its operator and systemd: the log format, the start-up lines, READY=1 at
alignment, the 10 s status line, every counter by source, and the summary at exit.

Why a class of its own: the counters are read from every part (sources, fusion step, watchdog,
component, recorder, runtime barriers, health), and ``hilnav soak``, the fault tests and the exit
summary all read the same dictionary; gathering it in one place that only reads keeps the parts free
of each other, and lets a test check the summary without running a service.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hilnav.config import HilnavConfig
from hilnav.nav import Estimator
from hilnav.service.builder import Parts
from hilnav.service.fusion import LATENCY_SETTLE_S, Fusion, status_line
from hilnav.service.health import HealthMonitor, Watchdog
from hilnav.service.protocols import Runtime

log = logging.getLogger("hilnav")

#: the status line's period (service seconds)
STATUS_PERIOD_S = 10.0


@dataclass
class Report:
    """See the module docstring; ``runtime``'s barrier counts the faults of every callback."""

    cfg: HilnavConfig
    fusion: Fusion
    parts: Parts
    health: HealthMonitor
    watchdog: Watchdog
    runtime: Runtime
    #: after each health report: the link pump's wake(), so that a change of state goes out in the same
    #: wake-up of the loop, not at the pump's next tick (which defers to the fusion step's)
    after_health: Callable[[], None] | None = None
    _next_status_s: float = 0.0

    def log_start(self, sim: bool, hil_in: str | None, config_source: str) -> None:
        mav, comp = self.cfg.mavlink, self.parts.component
        speed = self.parts.platform.speed if self.parts.platform is not None else 1.0
        sensors = (f"{speed:g}× real time" if sim else
                   f"sensors from HIL messages on {hil_in}" if hil_in else "real sensors")
        log.info("hilnav %s: %s; MAVLink %s (sysid %d, compid %d, %s); config %s",
                 "simulation" if sim else "service", sensors,
                 ", ".join(mav.outputs), mav.system_id, comp.component_id if comp else 0, mav.identity,
                 config_source)
        log.info("initialisation: hold still for the %g s static alignment (in motion: an in-flight alignment)",
                 self.cfg.nav.align_s)

    def health_tick(self) -> None:
        """1 Hz on the loop: the health report, and the status line every STATUS_PERIOD_S."""
        self.fusion.update_health()
        if self.after_health is not None:
            self.after_health()
        if (now := self.fusion.clock.now()) >= self._next_status_s:
            f = self.fusion
            log.info("%s", status_line(f.estimator, f.last_health, f.gate.state.value))
            self._next_status_s = now + STATUS_PERIOD_S

    def counters(self) -> dict[str, Any]:
        """Everything counted, by source (logged at exit, and by ``hilnav soak``)."""
        p, f = self.parts, self.fusion
        dev: dict[str, dict[str, int]] = {}
        for src in p.sources():
            dev.update(src.counters())
        out: dict[str, Any] = {"service": {**f.stats.as_dict(), **dev.pop("i2c", {}),
                                           "watchdog_pets": self.watchdog.pets},
                               "estimator": f.estimator.all_counters(), **dev, "gate_entered": dict(f.gate.counts)}
        if p.component is not None:
            out["mavlink"] = dict(p.component.counters)
        if p.hil_out is not None:
            out["hil_out"] = dict(p.hil_out_counters)
        if p.recorder is not None:
            out["recorder"] = p.recorder.counters()
        if p.platform is not None and (plat := p.platform.counters()):
            out["platform"] = plat  # --sim-truth: the external truth's messages, refusals, losses
        out["barrier_faults"] = self.runtime.fault_counts()
        out["sensors_lost_events"] = self.health.lost_events()
        return out

    def log_summary(self) -> None:
        stats = self.fusion.stats
        lat = sorted(stats.latency_ms)
        if lat:
            log.info("latency sample→MAVLink: median %.2f ms, p99 %.2f ms (%d)", lat[len(lat) // 2],
                     lat[int(0.99 * (len(lat) - 1))], len(lat))
        settled = sorted(stats.latency_settled_ms)
        if settled:
            log.info("latency sample→MAVLink from %g s after the first datagram: median %.2f ms, p99 %.2f ms, "
                     "max %.2f ms (%d)", LATENCY_SETTLE_S, settled[len(settled) // 2],
                     settled[int(0.99 * (len(settled) - 1))], settled[-1], len(settled))
        log.info("counters: %s", self.counters())


def announce_aligned(notifier: Any, e: Estimator) -> None:
    """The log line that says how navigation started, and READY=1 to systemd (the fusion step's on_aligned)."""
    c = e.cfg
    how = {"static": f"static alignment, {c.align_s:g} s still: tilt and gyro bias from the means",
           "forced": f"no still {c.align_s:g} s in {c.align_timeout_s:g} s: tilt from the mean specific force, "
                     "no gyro bias",
           "in flight": f"in-flight alignment, the vehicle not still: tilt from {c.inflight_align_s:g} s of "
                        f"specific force, 1σ ≥ {c.inflight_alt_sigma_m:g} m to start, no gyro bias",
           "reinitialised": "re-initialised from the aiding"}.get(e.aligned_by, e.aligned_by)
    log.info("aligned (%s): navigating in %s mode (baro datum %+.2f m%s); GPS %s", how, c.mode, e.datum_m,
             "" if e.datum_known else ", to be learnt at the first fix", "valid" if e.gps_valid else "invalid")
    notifier.notify("READY=1", f"STATUS=navigating ({e.cfg.mode})")


def setup_logging(level: str = "info") -> None:
    """Log lines to stderr; under systemd (JOURNAL_STREAM set) without our own timestamp (the journal adds one)."""
    fmt = "%(levelname)s %(message)s" if os.environ.get("JOURNAL_STREAM") else "%(asctime)s %(levelname)s %(message)s"
    logging.basicConfig(level=getattr(logging, level.upper()), format=fmt, stream=sys.stderr, force=True)


__all__ = ["STATUS_PERIOD_S", "Report", "announce_aligned", "setup_logging"]
