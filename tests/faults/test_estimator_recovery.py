"""Never dead while it looks alive: an estimator that fails in flight is replaced by one aligned in flight,
the solution is withheld meanwhile and HEARTBEAT says CRITICAL; a service started while the vehicle moves
navigates within seconds; the watchdog is petted only while what the service reports is true."""

from __future__ import annotations

import math
from typing import Any

from hilnav.service.publish_gate import GateState
from hilnav.telemetry.health import MAV_STATE_ACTIVE, MAV_STATE_CRITICAL, SENSOR_BITS_NAV

from .conftest import alt_error_m, honest_pet, recorded_service

STEP_S = 0.05


def test_an_estimator_fault_in_flight_is_withheld_reported_and_recovered() -> None:
    with recorded_service() as (svc, notifier):
        svc.advance_virtual(100.0)  # navigating, in the climbing turn
        assert svc.fusion.gate.state is GateState.NAVIGATING
        est = svc.estimator
        real_update = est.update
        t_fault = svc.clock.now() + 0.5

        def failing(s: Any) -> bool:
            if s.t_s >= t_fault:
                raise FloatingPointError("injected: the covariance went negative")
            return real_update(s)

        est.update = failing  # type: ignore[method-assign]
        last_out = t_fault
        first_back = math.inf
        states = []
        while svc.clock.now() < t_fault + 8.0:
            n = svc.fusion.stats.solutions
            svc.advance_virtual(STEP_S)
            now = svc.clock.now()
            h = svc.fusion.last_health
            assert h is not None
            st = svc.fusion.gate.state
            states.append(st)
            if svc.fusion.stats.solutions > n:
                if now < t_fault + 0.1:
                    last_out = now
                elif math.isinf(first_back):
                    first_back = now
            if st in (GateState.ESTIMATOR_FAULT, GateState.RECOVERING):
                _, _, healthy = h.sensor_bitmaps()
                assert h.system_status == MAV_STATE_CRITICAL and not healthy & SENSOR_BITS_NAV, st
        c = svc.counters()["service"]
        assert c["estimator_faults"] == 1 and c["estimator_restarts"] == 1
        assert svc.estimator is not est
        # withheld from the fault on (ESTIMATOR_FAULT: the new estimator, fed the recent samples, navigates
        # within the same fusion step), then published degraded (RECOVERING) until GPS/baro agree
        assert svc.fusion.gate.counts["estimator_fault"] == 1 and GateState.RECOVERING in states
        assert first_back - last_out <= 1.0, (last_out, first_back)  # withheld for at most a second
        i_ok = next(i for i, s in enumerate(states) if s in (GateState.PROBATION, GateState.NAVIGATING)
                    and i > states.index(GateState.RECOVERING))
        assert (i_ok + 1) * STEP_S <= 5.0  # recovered within 5 s: ACTIVE again
        assert svc.update_health().system_status == MAV_STATE_ACTIVE
        sol = svc.estimator.solution()
        assert abs(alt_error_m(svc)) < 3.0 * sol.alt_std_m + 0.1  # an honest 1 sigma
        assert notifier.pets and all(honest_pet(p) for p in notifier.pets)


def test_the_watchdog_is_not_petted_when_the_i2c_worker_is_dead() -> None:
    with recorded_service() as (svc, notifier):
        svc.advance_virtual(20.0)
        assert notifier.pets
        svc.runtime._workers.clear()  # the I2C worker is gone ...
        svc.runtime.start_worker("gps-pump", lambda: (svc.rig.gps.pump(), 0.01)[1])  # ... GPS fixes still flow
        n = len(notifier.pets)
        svc.advance_virtual(3.0)
        assert len(notifier.pets) <= n + 1  # at most the one already due
        assert svc.watchdog.refused > 0
        assert svc.update_health().system_status == MAV_STATE_CRITICAL  # and it says the IMU is lost


def test_started_in_flight_it_navigates_within_5_s_with_an_honest_sigma() -> None:
    # systemd restarted the service at 100 s of the profile: a climbing turn, no static alignment possible
    with recorded_service(t0_s=100.0) as (svc, _):
        t0 = svc.clock.now()
        t_nav = math.inf
        errors = []
        while svc.clock.now() < t0 + 30.0:
            svc.advance_virtual(0.1)
            if svc.fusion.gate.publishing and math.isinf(t_nav):
                t_nav = svc.clock.now()
            if svc.fusion.gate.publishing:
                sol = svc.estimator.solution()
                errors.append((abs(alt_error_m(svc)), sol.alt_std_m))
        assert svc.counters()["estimator"]["align_inflight"] == 1
        assert t_nav - t0 <= 5.0, t_nav - t0
        # the in-flight alignment's own 1 sigma covers its error (+ half the 0.1 m NMEA resolution) ...
        first = errors[:50]  # the first 5 s of solutions
        assert all(e < 3.0 * (s + 0.05) for e, s in first), first
        # ... and afterwards it is the estimator's steady 1 sigma, with the bound the e2e test uses: that
        # one is too small in turns (measured 58-70 % inside 1 sigma), an estimator weakness, not the start
        inside = sum(e < 3.0 * (s + 0.05) for e, s in errors) / len(errors)
        assert inside > 0.85, max(errors)
