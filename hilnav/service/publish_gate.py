"""When the navigation solution may go out: the withhold rule as an explicit state machine.

Pure: no clock, no logging, no estimator. The fusion step feeds it events with their service time and
reads :attr:`PublishGate.publishing`; every transition is returned as a :class:`Transition` (the caller
logs it and pushes a health report at once, so HEARTBEAT says CRITICAL within the same step).

States::

    ALIGNING         no estimate yet (the static or in-flight alignment runs)          withheld
    NAVIGATING       the estimate is trusted                                           published
    IMU_LOST         the IMU delivers nothing (health)                                  withheld
    GAP_HOLD         after an IMU gap the estimator bridged blind, or a failed verdict  withheld
                     in probation: wait until the aiding agrees again
    PROBATION        published, but the aiding is judged each HOLD_JUDGE_S for         published
                     PROBATION_S: one disagreeing verdict and it is GAP_HOLD again
    ESTIMATOR_FAULT  the estimator raised or went non-finite; a new one is aligning     withheld
                     in flight from GPS, baro and a short accelerometer average
    RECOVERING       the new estimate is published with its (large) 1 sigma, but        published,
                     reported degraded (HEARTBEAT CRITICAL, AHRS health bit clear)      degraded
                     until the aiding agrees with it

A verdict is "the aiding agreed with the estimate since the previous verdict" (GPS, or baro without
GPS: measurements fused, at most a third gated out, no gate reset), at most one per HOLD_JUDGE_S.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from hilnav.nav.status import AidSourceStatus, EstimatorStatus

#: the aiding is judged over at least this long (5 GPS fixes at 10 Hz, 10 baro samples)
HOLD_JUDGE_S = 0.5
#: ... and for this long after it agreed again: an estimator that bridged a gap in motion can carry a
#: velocity or tilt error that shows only seconds later, as the measurements drift out of its gates
PROBATION_S = 60.0

IMU_LOST_REASON = "IMU lost: no navigation solution is published until it returns"
IMU_GAP_REASON = ("IMU samples missing (bridged blind): no navigation solution is published until GPS/baro "
                  "agree with the estimate again")
DISAGREE_REASON = ("the estimate left GPS/baro during probation: no navigation solution is published until "
                   "they agree again")
FAULT_REASON = "estimator failed: re-initialising navigation in flight from GPS and baro"
RECOVERING_REASON = "estimator re-initialised in flight: large uncertainty until GPS/baro confirm it"


_NONE = AidSourceStatus(0, 0, 0.0)


def aiding_agrees(now: EstimatorStatus, before: EstimatorStatus | None) -> bool:
    """The verdict from the estimator's status now against the one at the previous verdict (None: since
    navigation began): the aiding measurements were fused, at most a third of them gated out and none
    forced in by a gate reset; GPS when it is valid now, else the baro. Most accepted, not all: a
    late-stamped fix or a spike is gated in normal operation too; an estimate that has really left the
    measurements has them all rejected until a gate reset."""
    if now.gate_resets != (before.gate_resets if before is not None else 0):
        return False
    src, old = (now.gps_alt, before.gps_alt if before is not None else _NONE) if now.gps_valid else (
        now.baro, before.baro if before is not None else _NONE)
    fused = src.fused - old.fused
    return fused > 0 and 2 * (src.rejected - old.rejected) <= fused


class GateState(Enum):
    ALIGNING = "aligning"
    NAVIGATING = "navigating"
    IMU_LOST = "imu_lost"
    GAP_HOLD = "gap_hold"
    PROBATION = "probation"
    ESTIMATOR_FAULT = "estimator_fault"
    RECOVERING = "recovering"


_PUBLISHING = frozenset({GateState.NAVIGATING, GateState.PROBATION, GateState.RECOVERING})


@dataclass(frozen=True)
class Transition:
    old: GateState
    new: GateState
    t_s: float
    reason: str  # the new state's reason ("" when it publishes undegraded)


class PublishGate:
    """See the module docstring. ``counts`` holds how often each state was entered."""

    def __init__(self) -> None:
        self.state = GateState.ALIGNING
        self.reason = ""
        self.since_s = -math.inf
        self.probation_until_s = -math.inf
        self.last_verdict_s = -math.inf
        self.counts: dict[str, int] = {s.value: 0 for s in GateState}

    # --- what the outside reads ---------------------------------------------------------------
    @property
    def publishing(self) -> bool:
        return self.state in _PUBLISHING

    @property
    def judging(self) -> bool:
        """True while the aiding must be judged (a verdict is wanted)."""
        return self.state in (GateState.GAP_HOLD, GateState.PROBATION, GateState.RECOVERING)

    def verdict_due(self, t_s: float) -> bool:
        return self.judging and t_s - self.last_verdict_s >= HOLD_JUDGE_S

    # --- events ---------------------------------------------------------------------------------
    def aligned(self, t_s: float) -> Transition | None:
        """The estimator navigates (first alignment, or the in-flight one after a fault)."""
        if self.state is GateState.ALIGNING:
            return self._go(GateState.NAVIGATING, t_s)
        if self.state is GateState.ESTIMATOR_FAULT:
            self.last_verdict_s = t_s  # the first verdict covers measurements fused by the new estimate
            return self._go(GateState.RECOVERING, t_s, RECOVERING_REASON)
        return None

    def imu_lost(self, t_s: float) -> Transition | None:
        if self.state in (GateState.ALIGNING, GateState.ESTIMATOR_FAULT, GateState.IMU_LOST):
            return None
        return self._go(GateState.IMU_LOST, t_s, IMU_LOST_REASON)

    def imu_back(self, t_s: float) -> Transition | None:
        """The IMU delivers again: the estimator bridged the outage blind."""
        if self.state is not GateState.IMU_LOST:
            return None
        self.last_verdict_s = t_s
        return self._go(GateState.GAP_HOLD, t_s, IMU_GAP_REASON)

    def imu_gap(self, t_s: float) -> Transition | None:
        """An IMU gap longer than the estimator integrates (it coasted across it)."""
        if self.state in (GateState.ALIGNING, GateState.ESTIMATOR_FAULT, GateState.IMU_LOST):
            return None
        self.last_verdict_s = t_s
        self.probation_until_s = math.inf
        if self.state is GateState.GAP_HOLD:
            return None
        return self._go(GateState.GAP_HOLD, t_s, IMU_GAP_REASON)

    def verdict(self, t_s: float, agree: bool) -> Transition | None:
        """The aiding's verdict since the previous one (call when :meth:`verdict_due`)."""
        self.last_verdict_s = t_s
        st = self.state
        if st in (GateState.GAP_HOLD, GateState.RECOVERING):
            if agree:
                self.probation_until_s = t_s + PROBATION_S
                return self._go(GateState.PROBATION, t_s)
            return None
        if st is GateState.PROBATION:
            if not agree:
                self.probation_until_s = math.inf
                return self._go(GateState.GAP_HOLD, t_s, DISAGREE_REASON)
            if t_s >= self.probation_until_s:
                return self._go(GateState.NAVIGATING, t_s)
        return None

    def estimator_failed(self, t_s: float) -> Transition | None:
        """The estimator raised or produced a non-finite solution; a new one is being aligned."""
        if self.state is GateState.ESTIMATOR_FAULT:
            return None
        return self._go(GateState.ESTIMATOR_FAULT, t_s, FAULT_REASON)

    def _go(self, new: GateState, t_s: float, reason: str = "") -> Transition:
        tr = Transition(self.state, new, t_s, reason)
        self.state = new
        self.reason = reason
        self.since_s = t_s
        self.counts[new.value] += 1
        return tr


__all__ = ["HOLD_JUDGE_S", "PROBATION_S", "GateState", "PublishGate", "Transition", "aiding_agrees"]
