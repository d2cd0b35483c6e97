"""The fusion step, owned by the event loop: the estimator (in its :class:`EstimatorSlot`), the publish
gate, the output grid and the sinks (:class:`~hilnav.service.protocols.Sink`).

* samples arrive through :meth:`Fusion.offer` (from the I2C worker: held by the
  :class:`~hilnav.service.handoff.Handoff` until an output instant, then taken on the loop) and
  :meth:`Fusion.push` (on the loop: GPS fixes, HIL messages);
* every sample goes into the estimator (behind a barrier: an exception or a non-finite solution is an
  *estimator fault*, recovered in flight) and to every sink (the recorder, HIL-out, the MAVLink
  component's raw streams), in that order;
* the solution of each output instant passes the :class:`~hilnav.service.publish_gate.PublishGate`,
  then goes to the sinks; the recorder writes from its own thread (:class:`RecorderSink`);
* the health report (1 Hz, and at once at every gate transition) goes to the sinks, and the
  systemd watchdog is petted only from here, when a solution went out or the degraded state that
  withholds it has been reported (:class:`~hilnav.service.health.Watchdog`).

In-flight (re)alignment. A service started while the vehicle moves (systemd restarted it in flight)
cannot wait for a 10 s static alignment: the estimator aligns in flight by itself when it is not still
and has GPS and baro (``nav.inflight_align_s``, tilt from a short accelerometer average, a large 1σ).
An estimator that fails under the service (an exception, a non-finite solution) is discarded: a new one
is fed the last seconds of samples (RECENT_SAMPLES, kept for this) and so aligns in flight at once —
unless the samples are what fails, or it fails again at once: :mod:`hilnav.service.recovery` decides
(drop them; back off). The estimator's own re-initialisations (a runaway state it repaired) are
reported the same way.

Everything the step needs is passed at construction (:mod:`hilnav.service.builder` builds the platform,
the devices and links, the sinks, then this). The noise learnt from the alignment (``[service] noise =
"auto"``, :mod:`hilnav.service.noiselearn`) is identified and its gains designed off the event loop
(``Runtime.run_job``), and taken by the estimator on the loop when the job is done.
"""

from __future__ import annotations

import collections
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from hilnav.nav import Estimator, NavConfig
from hilnav.nav.status import EstimatorStatus
from hilnav.samples import PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution
from hilnav.service.handoff import Handoff
from hilnav.service.health import HealthMonitor, Watchdog
from hilnav.service.noiselearn import AlignmentNoise, Learnt
from hilnav.service.protocols import Clock, Runtime, Sink
from hilnav.service.publish_gate import GateState, PublishGate, Transition, aiding_agrees
from hilnav.service.recovery import RECENT_SAMPLES, Idle, Recovery, finite
from hilnav.service.sources import Sample, worth_logging
from hilnav.telemetry.component import next_output_instant_s
from hilnav.telemetry.health import Health, SensorHealth

log = logging.getLogger("hilnav")

#: the latency figures of the steady state start this long after the first datagram
LATENCY_SETTLE_S = 10.0



@dataclass
class FusionStats:
    samples_in: int = 0
    solutions: int = 0
    solutions_withheld: int = 0
    withheld_after_imu_loss: int = 0  # health periods the IMU was back but the aiding disagreed
    estimator_faults: int = 0  # the estimator raised or went non-finite under the service ...
    estimator_restarts: int = 0  # ... and a new one took over, fed the recent samples
    estimator_replay_failures: int = 0  # ... which failed on them too: they were dropped (the data itself)
    estimator_backoffs: int = 0  # a fault again before the new estimate was confirmed: restart deferred
    estimator_reinits_reported: int = 0  # the estimator re-initialised itself (a repaired runaway state)
    sink_errors: int = 0  # a sink raised (counted and logged, never fatal for the fusion step)
    latency_ms: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=20000))
    # the same from LATENCY_SETTLE_S after the first solution went out: the steady state, without the
    # start's one-off work (the first designs, the learnt noise taken by the estimator)
    latency_settled_ms: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=20000))
    first_sent_s: float = math.nan

    def as_dict(self) -> dict[str, int]:
        return {k: v for k, v in vars(self).items()
                if k not in ("latency_ms", "latency_settled_ms", "first_sent_s")}

    def note_latency(self, now_s: float, ms: float) -> None:
        self.latency_ms.append(ms)
        if not now_s - self.first_sent_s < LATENCY_SETTLE_S:  # also the first: nan compares false
            if self.first_sent_s != self.first_sent_s:
                self.first_sent_s = now_s
                return
            self.latency_settled_ms.append(ms)


class EstimatorSlot:
    """The estimator the service runs and the config a new one starts from: the fusion step replaces the
    estimator (a fault, a HIL reset), the MAVLink parameters (:mod:`hilnav.service.params`) read and
    reconfigure it. Built before the component (its parameter table) and handed to :class:`Fusion`."""

    def __init__(self, nav: NavConfig) -> None:
        self.nav = nav
        self.estimator = Estimator(nav)

    def reconfigure(self, **changes: Any) -> None:
        """New settings from a ground station; NavConfig refuses unstable gains (ValueError)."""
        new = replace(self.estimator.cfg, **changes)
        self.estimator.reconfigure(new)
        self.nav = replace(self.nav, **changes)
        log.info("estimator reconfigured by a ground station: %s", ", ".join(f"{k}={v}" for k, v in changes.items()))


@dataclass(frozen=True)
class FusionPolicy:
    """How the fusion step publishes: the output grid's period (read at every output instant: the MAVLink
    component's follows MAV_CMD_SET_MESSAGE_INTERVAL), and whether solutions are taken at the output
    instants themselves (a fast simulation, which reads long bursts: exact stream rates in simulated
    time) or at the newest sample (real time: the lowest latency)."""

    out_period_s: Callable[[], float]
    at_instants: bool


class OutputGrid:
    """The output instants: multiples of ``period_s`` in sample time, the grid the MAVLink component paces
    its position streams on as well (MavlinkComponent.tick); read by the I2C worker to time its passes
    (floats read whole: the loop sets them)."""

    def __init__(self, period_s: Callable[[], float]) -> None:
        self._period = period_s
        self.period_s = period_s()
        self.next_t_s = -math.inf

    def next_after(self, after_s: float) -> float:
        """The first output instant after ``after_s`` (the loop sets the next one when it publishes, so
        one the worker's last samples reached is not yet moved on: its successor)."""
        t = self.next_t_s
        return t if t > after_s else next_output_instant_s(after_s, self.period_s)

    def passed(self, t_s: float) -> None:
        """A solution of sample time ``t_s`` was taken: the next instant of the grid, whatever its lag,
        on the period in force now (the component follows MAV_CMD_SET_MESSAGE_INTERVAL)."""
        self.period_s = self._period()
        if t_s >= self.next_t_s:
            self.next_t_s = next_output_instant_s(t_s, self.period_s)


class Fusion:
    """See the module docstring. ``runtime`` takes callables to the loop from other threads and runs the
    noise learning (``noise``) off it; ``on_aligned`` is told when navigation starts."""

    def __init__(self, slot: EstimatorSlot, clock: Clock, sinks: Sequence[Sink], policy: FusionPolicy, *,
                 health: HealthMonitor, watchdog: Watchdog, runtime: Runtime,
                 noise: AlignmentNoise | None = None,
                 on_aligned: Callable[[Estimator], None] | None = None) -> None:
        self.slot = slot
        self.clock = clock
        self.sinks = tuple(sinks)
        self.policy = policy
        self.health = health
        self.watchdog = watchdog
        self.runtime = runtime
        self.noise = noise  # [service] noise = "auto": learnt from the alignment
        self.on_aligned = on_aligned
        self.stats = FusionStats()
        self.gate = PublishGate()
        self.recovery = Recovery(self.stats)
        self._recent = self.recovery.recent  # every sample goes in (_take)
        self._sample_sinks = tuple(sink.sample for sink in self.sinks)
        self._reinits_seen = 0  # the estimator's own re-initialisations reported so far
        self.grid = grid = OutputGrid(policy.out_period_s)
        self.handoff = Handoff(clock.now, lambda: runtime.call_soon_threadsafe(self.take_held),
                               lambda: grid.next_t_s)
        self._judged: EstimatorStatus | None = None  # the estimator's status at the previous verdict
        self._sensors: dict[str, SensorHealth] | None = None
        self._reported_reason: str | None = None
        self.last_health: Health | None = None
        self._published = False

    @property
    def estimator(self) -> Estimator:
        return self.slot.estimator

    def offer(self, samples: Sequence[Sample], gap: bool = False) -> bool:
        """From the I2C worker (:class:`~hilnav.service.handoff.Handoff`)."""
        return self.handoff.offer(samples, gap)

    def next_output_s(self, after_s: float) -> float:
        """From the I2C worker: the first output instant after ``after_s`` (:meth:`OutputGrid.next_after`)."""
        return self.grid.next_after(after_s)

    def push(self, samples: Sequence[Sample]) -> None:
        """On the loop: fuse ``samples`` after whatever the worker holds (in time order for the estimator)."""
        held, gap = self.handoff.take()
        self.ingest([*held, *samples], gap)

    def take_held(self) -> None:
        held, gap = self.handoff.take()
        if held:
            self.ingest(held, gap)

    def restart(self) -> None:
        """The sensors' world restarted (a HIL reset): a new estimator aligns from scratch, the gate withholds
        the solution meanwhile, and the sinks start over (the component re-zeroes its home)."""
        self.slot.estimator = Estimator(self.slot.nav)
        self.recovery.reset()  # the old world's samples: never to be replayed into the new estimator
        self._reinits_seen = 0
        if (tr := self.gate.estimator_failed(self.clock.now())) is not None:
            self._transition(tr)
        self._to_sinks(lambda sink: sink.restarted())

    # --- the fusion step --------------------------------------------------------------------------
    def ingest(self, samples: list[Sample], gap: bool = False) -> None:
        """Every sample into the estimator and the sinks, then the newest solution to the sinks."""
        now = self.clock.now()
        self._judge(now, gap)
        self._published = False
        est = self._fed(now)
        if self.noise is not None and not self.noise.done and est.phase != PHASE_NAV:
            self.noise.collect(samples)
        sol = self._fuse(samples, est, now)
        self.stats.samples_in += len(samples)
        if sol is not None and sol.t_s >= self.grid.next_t_s:
            # only at an output instant: a GPS fix pushed between two (or a batch the hand-off timer
            # sent early) would publish nothing the streams send, at the cost of a solution and a tick
            self._emit(sol, now)
        self._after_burst(now)

    def _judge(self, now: float, gap: bool) -> None:
        """The gate's events before a burst: an IMU gap in it, or a verdict that is due."""
        gate = self.gate
        tr = gate.imu_gap(now) if gap else None
        if tr is None and gate.verdict_due(now):
            tr = gate.verdict(now, self._aiding_agrees())
        if tr is not None:
            self._transition(tr)

    def _fuse(self, samples: list[Sample], est: Estimator | Idle, now: float) -> NavSolution | None:
        """Feed ``samples`` one by one; publish the output instants inside the burst; the solution of its
        last IMU step, when that reaches the next output instant (published by the caller)."""
        pending = False  # an IMU step whose solution has not been taken yet
        sol: NavSolution | None = None
        grid = self.grid  # its next instant moves on when a solution inside the burst is published
        t_end_s = max(s.t_s for s in samples) if samples else -math.inf
        # the solution published at the end of the burst is that of its last IMU step: taken only there
        # (a solution before an earlier baro sample would be overwritten by the next IMU step's)
        last_imu_i = len(samples) - 1
        while last_imu_i >= 0 and type(samples[last_imu_i]) is not ImuSample:
            last_imu_i -= 1
        # ... and only when it reaches the next output instant (else the streams would send nothing of it)
        t_last_imu_s = samples[last_imu_i].t_s if last_imu_i >= 0 else -math.inf
        for i, s in enumerate(samples):
            kind = type(s)
            if pending and kind is not ImuSample and i > last_imu_i and t_last_imu_s >= grid.next_t_s:
                # the solution of an IMU step is the state right after it, before a later baro or GPS
                # update: exactly what a replay of the recording computes at that step
                sol = self._solution(est, now)
                est = self._fed(now)  # a new one (or none: a back-off) if that solution was a fault
                pending = False
            self._take(s, now)
            try:
                stepped = est.update(s)
            except Exception as exc:  # the estimator's barrier: recovered in flight, never fatal
                self._estimator_fault(now, f"{type(exc).__name__}: {exc}", exc, culprit=s)
                est, pending, sol = self._fed(now), False, None
                continue
            if stepped:
                pending = True
                if s.t_s >= grid.next_t_s and (self.policy.at_instants or t_end_s >= s.t_s + grid.period_s):
                    # an output instant inside a burst that reaches the next one too, or in a fast
                    # simulation (which reads ~100 ms of samples at once): publish it now, so the streams
                    # keep their rate in service time. At real time the last instant of a burst is
                    # published at its end, from the newest sample: that is the latency the ground
                    # station sees.
                    if (inst := self._solution(est, now)) is not None:
                        self._emit(inst, now)
                    est = self._fed(now)
                    pending = False
                    sol = None
        if pending and t_last_imu_s >= grid.next_t_s:
            sol = self._solution(est, now)
        return sol

    def _take(self, s: Sample, now: float) -> None:
        """One sample kept for a recovery, seen by the health monitor and handed to the sinks."""
        self._recent.append(s)
        sensors = self.health.sensors
        if type(s) is ImuSample:
            sensors["imu"].seen(now, (s.ax_mps2, s.ay_mps2, s.az_mps2, s.gx_radps))
        elif type(s) is BaroSample:
            sensors["baro"].seen(now, s.pressure_pa)
        elif type(s) is GpsFix and s.valid:
            sensors["gps"].seen(now, (s.alt_msl_m, s.t_s))
        try:
            for put in self._sample_sinks:
                put(s, now)
        except Exception:  # a sink's fault is counted and logged, never fatal for the fusion step
            self._sink_failed()

    def _after_burst(self, now: float) -> None:
        """The estimator's own re-initialisations and its alignment reported; the watchdog petted."""
        est = self.estimator
        gate = self.gate
        if est.reinits != self._reinits_seen:
            self._reinits_seen = est.reinits
            self._estimator_reinitialised(now)
        if gate.state in (GateState.ALIGNING, GateState.ESTIMATOR_FAULT) and est.phase == PHASE_NAV:
            self._aligned(now)
        # the watchdog: solutions went out, or the state that withholds them is what HEARTBEAT says
        # (a fusion step between output instants, e.g. a GPS fix, proves nothing while navigating: the
        # next instant's does)
        if self._published or gate.state is GateState.ALIGNING or (
                gate.reason != "" and self._reported_reason == gate.reason):
            self.watchdog.prove()

    def _solution(self, est: Estimator | Idle, now: float) -> NavSolution | None:
        try:
            sol = est.solution()  # type: ignore[union-attr]  # pending only after a step: an Estimator
        except Exception as exc:
            self._estimator_fault(now, f"{type(exc).__name__}: {exc}", exc)
            return None
        if not finite(sol):
            self._estimator_fault(now, f"non-finite solution (alt {sol.alt_m}, vz {sol.vz_down_mps}, "
                                       f"1σ {sol.alt_std_m})", None)
            return None
        return sol

    def _emit(self, sol: NavSolution, now: float) -> None:
        """One solution to the sinks (or withheld by the gate, and counted); the latency of one sent."""
        self.grid.passed(sol.t_s)
        if not self.gate.publishing:
            self.stats.solutions_withheld += 1
            return
        self.stats.solutions += 1
        self._published = True
        sent = False
        for sink in self.sinks:
            try:
                sent = sink.solution(sol, now) or sent
            except Exception:
                self._sink_failed()
        if sent:
            t = self.clock.now()
            self.stats.note_latency(t, (t - sol.t_s) * 1000.0)

    def _to_sinks(self, call: Callable[[Sink], None]) -> None:
        for sink in self.sinks:
            try:
                call(sink)
            except Exception:
                self._sink_failed()

    def _sink_failed(self) -> None:
        """Inside an ``except``: a sink fault counted, and logged now and then."""
        self.stats.sink_errors += 1
        if worth_logging(self.stats.sink_errors):
            log.exception("a sink of the fusion step failed (%d so far)", self.stats.sink_errors)

    # --- alignment, in flight and after a fault --------------------------------------------------
    def _estimator_fault(self, now: float, what: str, exc: BaseException | None,
                         culprit: Sample | None = None) -> None:
        """The estimator raised (on ``culprit``, when known) or produced a non-finite solution: withheld at
        once (ESTIMATOR_FAULT), and replaced (:class:`~hilnav.service.recovery.Recovery`: by one fed the
        recent samples, so that it aligns in flight now, or after a back-off when it fails again)."""
        self.stats.estimator_faults += 1
        n = self.stats.estimator_faults
        if worth_logging(n):
            log.error("estimator fault (%d so far): %s; re-initialising navigation in flight", n, what,
                      exc_info=exc)
        if (tr := self.gate.estimator_failed(now)) is not None:
            self._transition(tr)
        self.slot.estimator = self.recovery.failed(now, self.estimator, self.slot.nav, culprit)
        self._reinits_seen = 0

    def _fed(self, now: float) -> Estimator | Idle:
        """The estimator the samples go to (none during a back-off; a new one at its end)."""
        est = self.recovery.feed(now, self.estimator, self.slot.nav)
        if est is not self.estimator and isinstance(est, Estimator):
            self.slot.estimator = est
            self._reinits_seen = 0
        return est

    def _estimator_reinitialised(self, now: float) -> None:
        """The estimator repaired a runaway state by re-initialising from the aiding (counted by it): a
        published solution is reported degraded until GPS/baro agree with the new state."""
        self.stats.estimator_reinits_reported += 1
        if self.gate.publishing and (tr := self.gate.estimator_failed(now)) is not None:
            self._transition(tr)

    def _aligned(self, now: float) -> None:
        est = self.estimator
        if (tr := self.gate.aligned(now)) is not None:
            self._transition(tr)
        if self.noise is not None and not self.noise.done:
            # identification and the gain design take tens of milliseconds: off the loop (inline on the
            # virtual runtime), then taken on the loop by whichever estimator runs by then
            self.runtime.run_job("noise learning", self.noise.job(est.cfg), self._learnt)
        if self.on_aligned is not None:
            self.on_aligned(est)

    def _learnt(self, learnt: Learnt) -> None:
        assert self.noise is not None
        self.slot.nav = self.noise.apply(self.estimator, learnt)  # a new estimator starts from it

    def _aiding_agrees(self) -> bool:
        now = self.estimator.status()
        agrees = aiding_agrees(now, self._judged)
        self._judged = now
        return agrees

    def _transition(self, tr: Transition) -> None:
        if tr.new is GateState.PROBATION or tr.new is GateState.NAVIGATING:
            self.recovery.confirmed()
        if self.gate.judging:  # a fresh verdict window from here
            self._judged = self.estimator.status()
        if tr.reason and not self.gate.publishing:
            log.error("%s", tr.reason)
        elif tr.reason:
            log.warning("%s", tr.reason)
        elif tr.old is not GateState.ALIGNING:
            log.info("navigation solution published again (%s after %s)", tr.new.value, tr.old.value)
        self.report(tr.t_s)

    def update_health(self) -> Health:
        """Sensor health, the gate's IMU events, and the report to the sinks (1 Hz)."""
        now = self.clock.now()
        sensors = self._sensors = self.health.sensor_health(now)
        gate = self.gate
        imu_present = self.health.sensors["imu"].present
        imu_ok = sensors["imu"].healthy
        tr = gate.imu_lost(now) if imu_present and not imu_ok else gate.imu_back(now) if imu_ok else None
        if tr is not None:
            self._transition(tr)
        if gate.state is GateState.GAP_HOLD:
            self.stats.withheld_after_imu_loss += 1
        return self.report(now)

    def report(self, now: float) -> Health:
        sensors = self._sensors if self._sensors is not None else self.health.sensor_health(now)
        self._sensors = sensors
        gate = self.gate
        h = self.health.report(sensors, navigating=gate.publishing, booting=gate.state is GateState.ALIGNING,
                               reason=gate.reason)
        self._reported_reason = gate.reason
        self.last_health = h
        self._to_sinks(lambda sink: sink.health(h))
        return h


def status_line(e: Estimator, h: Health | None, gate_state: str) -> str:
    """The 10 s status log line."""
    if e.phase != PHASE_NAV or e.vc is None:
        return f"aligning ({e.counters['align_restarts']} restarts)"
    s = e.solution()
    sens = " ".join(f"{n}:{'ok' if getattr(h, n).healthy else 'LOST'}" for n in ("imu", "baro", "gps")) if h else ""
    return (f"alt {s.alt_m:8.2f} m ±{s.alt_std_m:.2f}  vz_down {s.vz_down_mps:+6.2f} m/s ±{s.vz_std_mps:.2f}  "
            f"GPS {'valid' if s.gps_valid else 'INVALID'}  {sens}  [{gate_state}]")


__all__ = ["RECENT_SAMPLES", "EstimatorSlot", "Fusion", "FusionPolicy", "FusionStats"]
