"""What replaces a failed estimator, and when: the recent samples, the replay, and the back-off.

Owned by the event loop (the fusion step, :mod:`hilnav.service.fusion`, calls it). An estimator that
failed under the service (it raised, or its solution went non-finite) is discarded; a new one fed the
last seconds of samples (:data:`RECENT_SAMPLES`) aligns in flight at once. Two things can make that
go wrong, and this class is where they are handled:

* **the data itself fails** (every estimator fed it fails): the sample the old one raised on is never
  fed to a new one; if the replay fails anyway (the culprit is unknown when only a later solution went
  non-finite), the recent samples are dropped and the new estimator starts from what comes next;
* **it fails again at once** (a stream of bad samples): a new estimator per sample would be a fault
  storm, so a fault before the new estimate was confirmed by the aiding defers the next one by a
  back-off, doubling from BACKOFF_MIN_S to BACKOFF_MAX_S; meanwhile no estimator is fed at all.

Why a class of its own: it is the only state that outlives an estimator (the samples, the fault run,
the back-off), and its rules are checked on their own (tests/faults/test_estimator_poison.py) without
the gate or the sinks; the fusion step keeps the gate and reports the transitions.
"""

from __future__ import annotations

import collections
import logging
import math
from typing import Any

from hilnav.nav import Estimator, NavConfig
from hilnav.samples import PHASE_ALIGN, PHASE_NAV, NavSolution
from hilnav.service.sources import worth_logging

log = logging.getLogger("hilnav")

#: samples kept for a new estimator after a fault: about 4 s at 200 + 50 + 10 Hz (the in-flight
#: alignment needs nav.inflight_align_s of them, 2 s by default)
RECENT_SAMPLES = 1024
#: a fault again before the last new estimate was confirmed by the aiding (the data itself may be what
#: fails): the next new estimator waits this long, doubling with each such fault up to BACKOFF_MAX_S, so
#: that a stream of bad samples costs one re-initialisation per back-off, not one per sample. The cap
#: keeps the recovery within 5 s of good data: the restart at most BACKOFF_MAX_S after it ends, a second
#: one if that replay still met bad samples, then the 2 s in-flight alignment and a 0.5 s verdict.
BACKOFF_MIN_S = 0.1
BACKOFF_MAX_S = 1.0


class Idle:
    """Where the samples go during a back-off instead of an estimator: it takes them and steps nothing."""

    phase = PHASE_ALIGN

    @staticmethod
    def update(sample: Any) -> bool:
        return False


IDLE = Idle()


def finite(sol: NavSolution) -> bool:
    # x - x is 0.0 only for a finite x: one test for nan and inf
    return sol.alt_m - sol.alt_m == 0.0 and sol.vz_down_mps - sol.vz_down_mps == 0.0 and \
        sol.alt_std_m - sol.alt_std_m == 0.0


class Recovery:
    """See the module docstring. ``stats`` is the fusion step's :class:`~hilnav.service.fusion.FusionStats`
    (estimator_restarts, estimator_replay_failures, estimator_backoffs are counted into it)."""

    def __init__(self, stats: Any) -> None:
        self.stats = stats
        self.recent: collections.deque[Any] = collections.deque(maxlen=RECENT_SAMPLES)
        self.fault_run = 0  # estimator faults since a new estimate was last confirmed
        self.backoff_until_s: float | None = None  # no estimator is fed until then

    def failed(self, now: float, old: Estimator, nav: NavConfig, culprit: Any = None) -> Estimator:
        """``old`` failed (on ``culprit``, when known): the estimator to hold from now on — fed the recent
        samples on a first fault, not fed at all during the back-off that a repeated fault starts."""
        if culprit is not None and self.recent and self.recent[-1] is culprit:
            self.recent.pop()  # the sample it raised on: never to be fed to a new estimator
        self.fault_run += 1
        if self.fault_run == 1:
            return self._restart(old, nav)
        backoff_s = min(BACKOFF_MIN_S * 2.0 ** (self.fault_run - 2), BACKOFF_MAX_S)
        self.backoff_until_s = now + backoff_s
        self.stats.estimator_backoffs += 1
        if worth_logging(self.stats.estimator_backoffs):
            log.error("estimator failed again before its new estimate was confirmed (%d back-offs so far): "
                      "backing off %.1f s before the next one", self.stats.estimator_backoffs, backoff_s)
        return _new(old, nav)  # what the tools read meanwhile; fed nothing (feed returns IDLE)

    def feed(self, now: float, held: Estimator, nav: NavConfig) -> Estimator | Idle:
        """What the samples go to now: ``held``, or IDLE during a back-off, or at its end a new estimator
        fed the recent samples (the caller holds it from then on: ``feed(...) is not held``)."""
        if self.backoff_until_s is None:
            return held
        if now < self.backoff_until_s:
            return IDLE
        self.backoff_until_s = None
        return self._restart(held, nav)

    def confirmed(self) -> None:
        """The aiding confirmed the estimate (PROBATION or NAVIGATING): a later fault is a new one."""
        self.fault_run = 0

    def reset(self) -> None:
        """A new world (a HIL reset): nothing of the old one is replayed or counted against the new."""
        self.recent.clear()
        self.fault_run = 0
        self.backoff_until_s = None

    def _restart(self, old: Estimator, nav: NavConfig) -> Estimator:
        """A new estimator, fed the recent samples. If they make it fail too (it raises, or navigates to
        a non-finite solution), they are what fails: dropped, and a new one starts from what comes next."""
        est = _new(old, nav)
        self.stats.estimator_restarts += 1
        try:
            for s in self.recent:
                est.update(s)
            ok = est.phase != PHASE_NAV or finite(est.solution())
        except Exception:
            ok = False
        if ok:
            return est
        self.stats.estimator_replay_failures += 1
        if worth_logging(self.stats.estimator_replay_failures):
            log.error("a new estimator failed on the recent samples too (%d times so far): %d samples dropped; "
                      "it starts from what comes next", self.stats.estimator_replay_failures, len(self.recent))
        self.recent.clear()
        return _new(old, nav)


def _new(old: Estimator, nav: NavConfig) -> Estimator:
    est = Estimator(nav)
    if all(math.isfinite(b) for b in old.gyro_bias):
        est.gyro_bias = old.gyro_bias  # learnt at the static alignment; still the best there is
    return est


__all__ = ["BACKOFF_MAX_S", "BACKOFF_MIN_S", "IDLE", "RECENT_SAMPLES", "Idle", "Recovery", "finite"]
