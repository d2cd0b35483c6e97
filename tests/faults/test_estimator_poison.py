"""A fault that the data itself causes: every estimator fed the same samples fails on them.

The fusion step replaces a failed estimator by a new one fed the recent samples
(hilnav.service.fusion, RECENT_SAMPLES). That is right for a fault of the estimator's own state, but
when the samples are what fails, replaying them fails again. These tests make ``Estimator`` itself
(the class: every new instance too) fail on chosen samples, on the virtual clock, and check that the
service neither loops nor storms, counts what happened, publishes nothing wrong, says CRITICAL (and
clears the SYS_STATUS AHRS bit) while it does not navigate, pets the watchdog only while honest, and
navigates again within 5 s of good data.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import pytest

from hilnav.daemon import Service
from hilnav.nav import Estimator
from hilnav.samples import ImuSample
from hilnav.service.publish_gate import GateState
from hilnav.service.recovery import BACKOFF_MAX_S
from hilnav.telemetry.health import MAV_STATE_ACTIVE, MAV_STATE_CRITICAL, SENSOR_BITS_NAV

from .conftest import honest_pet, recorded_service

STEP_S = 0.05
T_POISON_S = 100.5  # in the profile's climbing turn: a recovery must align in flight
RECOVERED = (GateState.PROBATION, GateState.NAVIGATING)


@dataclass
class Poison:
    """Makes every Estimator fail on the samples ``is_poison`` picks: by raising in ``update`` or, when
    ``silent``, by taking them and producing non-finite solutions from then on (the culprit is then not
    known when the fault shows). ``updates`` counts every Estimator.update call (the work done)."""

    is_poison: Callable[[Any], bool]
    silent: bool = False
    updates: int = 0
    poisoned: set[int] = field(default_factory=set)  # id() of the estimators a silent poison reached

    def install(self, monkeypatch: pytest.MonkeyPatch) -> None:
        real_update, real_solution = Estimator.update, Estimator.solution

        def update(est: Estimator, s: Any) -> bool:
            self.updates += 1
            if self.is_poison(s):
                if not self.silent:
                    raise FloatingPointError("injected: this sample breaks every estimator")
                self.poisoned.add(id(est))
            return real_update(est, s)

        def solution(est: Estimator) -> Any:
            sol = real_solution(est)
            return replace(sol, alt_m=math.nan) if id(est) in self.poisoned else sol

        monkeypatch.setattr(Estimator, "update", update)
        monkeypatch.setattr(Estimator, "solution", solution)


@dataclass
class Run:
    """What a service did, step by step, after the poison was installed."""

    svc: Service
    published: list[tuple[float, float, float]] = field(default_factory=list)  # (t, error, 1σ) as sent
    states: list[tuple[float, GateState]] = field(default_factory=list)
    samples: int = 0

    def watch_publish(self) -> None:
        comp = self.svc.component
        assert comp is not None
        real_publish, world = comp.publish, self.svc.sim_world

        def publish(sol: Any) -> None:
            self.published.append((sol.t_s, sol.alt_m - world.altitude_m(sol.t_s), sol.alt_std_m))
            real_publish(sol)

        comp.publish = publish  # type: ignore[method-assign]

    def advance(self, until_s: float) -> None:
        """Step the service to ``until_s``, checking the health report after every step."""
        svc = self.svc
        n0 = svc.fusion.stats.samples_in
        while svc.clock.now() < until_s - 1e-9:
            svc.advance_virtual(STEP_S)
            f = svc.fusion
            h = f.last_health
            assert h is not None
            st = f.gate.state
            self.states.append((svc.clock.now(), st))
            if not f.gate.publishing or st in (GateState.ESTIMATOR_FAULT, GateState.RECOVERING):
                _, _, healthy = h.sensor_bitmaps()
                # CRITICAL with the AHRS bit clear while it does not navigate or is not confirmed ...
                assert h.system_status == MAV_STATE_CRITICAL and not healthy & SENSOR_BITS_NAV, st
                # ... and the sensors it still reads are reported as what they are: healthy
                assert h.imu.healthy and h.baro.healthy, st
        self.samples += svc.fusion.stats.samples_in - n0

    def first_recovered_s(self, after_s: float) -> float:
        return next((t for t, st in self.states if t >= after_s and st in RECOVERED), math.inf)

    def check_published_honest(self, after_s: float) -> None:
        out = [p for p in self.published if p[0] >= after_s]
        assert all(math.isfinite(e) and math.isfinite(s) for _, e, s in out), "a non-finite solution went out"
        # within 3σ (+ half the 0.1 m NMEA resolution and the baro's quantisation): nothing wrong went out
        worst = max((abs(e) / (s + 0.1) for _, e, s in out), default=0.0)
        assert worst < 3.0, worst


def _first_imu_at(t_s: float) -> Callable[[Any], bool]:
    """The first IMU sample at or after ``t_s``, and only that one object."""
    chosen: list[Any] = []

    def is_poison(s: Any) -> bool:
        if not chosen and type(s) is ImuSample and s.t_s >= t_s:
            chosen.append(s)
        return bool(chosen) and s is chosen[0]

    return is_poison


@pytest.mark.parametrize("silent", [False, True], ids=["raises", "non-finite"])
def test_a_poison_sample_is_not_replayed_for_ever(monkeypatch: pytest.MonkeyPatch, silent: bool) -> None:
    # one IMU sample breaks every estimator fed it; it is in the recent samples a new estimator is fed.
    # raises: the culprit is known (update raised on it): the new estimator is fed the others, at once.
    # non-finite: the solution after it is NaN, the culprit unknown: the replay fails too, the recent
    # samples are dropped, and a new estimator aligns in flight from what comes next (2 s).
    with recorded_service() as (svc, notifier):
        svc.advance_virtual(T_POISON_S - 0.5)
        assert svc.fusion.gate.state is GateState.NAVIGATING
        poison = Poison(_first_imu_at(T_POISON_S), silent=silent)
        poison.install(monkeypatch)
        run = Run(svc)
        run.watch_publish()
        run.advance(T_POISON_S + 10.0)
        c = svc.counters()["service"]
        assert c["estimator_faults"] == 1, c  # no loop: the poison is not fed to estimator after estimator
        assert c["estimator_restarts"] == 1, c
        assert c["estimator_replay_failures"] == (1 if silent else 0), c
        assert c["estimator_backoffs"] == 0, c
        t_back = run.first_recovered_s(T_POISON_S)
        assert t_back - T_POISON_S <= (5.0 if silent else 1.0), t_back
        # withheld from the fault on (no solution of the poisoned estimator went out) until recovered
        run.check_published_honest(T_POISON_S)
        assert svc.update_health().system_status == MAV_STATE_ACTIVE
        assert notifier.pets and all(honest_pet(p) for p in notifier.pets)


def test_a_persistent_poison_backs_off_and_recovers(monkeypatch: pytest.MonkeyPatch,
                                                    caplog: pytest.LogCaptureFixture) -> None:
    # every sample breaks every estimator for 10 s: a new estimator per sample would be a fault storm
    # (and, fed the last 1024 samples each time, 1000 updates per sample); the service backs off
    t_end_s = T_POISON_S + 10.0
    caplog.set_level(logging.WARNING, "hilnav")
    with recorded_service() as (svc, notifier):
        svc.advance_virtual(T_POISON_S - 0.5)
        poison = Poison(lambda s: T_POISON_S <= s.t_s < t_end_s)
        poison.install(monkeypatch)
        run = Run(svc)
        run.watch_publish()
        run.advance(t_end_s)
        c = svc.counters()["service"]
        # bounded work: a restart per back-off period at most (0.1 s doubling to BACKOFF_MAX_S), and
        # about one Estimator.update per sample plus a few replays of the recent samples
        n_periods = 4 + math.ceil(10.0 / BACKOFF_MAX_S)
        assert 2 <= c["estimator_restarts"] <= n_periods + 1, c
        assert c["estimator_faults"] <= 2 * n_periods + 2, c
        assert c["estimator_backoffs"] >= 2, c
        assert poison.updates <= run.samples + 3 * 1024, (poison.updates, run.samples)
        assert any("backing off" in r.getMessage() for r in caplog.records)
        assert all(st is not GateState.NAVIGATING for t, st in run.states if t > T_POISON_S + 0.1)
        # good data again: navigating (confirmed by the aiding) within 5 s
        run.advance(t_end_s + 8.0)
        t_back = run.first_recovered_s(t_end_s)
        assert t_back - t_end_s <= 5.0, t_back - t_end_s
        run.check_published_honest(T_POISON_S)
        assert svc.update_health().system_status == MAV_STATE_ACTIVE
        assert notifier.pets and all(honest_pet(p) for p in notifier.pets)
        # the pets went on through the fault (an honest degraded state), so systemd did not restart it
        assert any(T_POISON_S + 1.0 < p[0] < t_end_s for p in notifier.pets)
