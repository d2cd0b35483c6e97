"""Faults injected in the simulators, the whole service on a virtual clock: it keeps navigating, and every
fault ends as a count, a health bit or a mode change — never an exception, never a silent wrong answer.

Each test builds the service (``Service.open_virtual``), lets it align (about 10 s of the static start of
the default profile), injects one kind of fault and checks what the service did about it.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest

from hilnav.daemon import Service
from hilnav.samples import PHASE_NAV
from hilnav.telemetry.health import (
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    SENSOR_BITS_BARO,
    SENSOR_BITS_GPS,
    SENSOR_BITS_IMU,
    SENSOR_BITS_NAV,
)
from sim.faults import I2cFaults

from .conftest import alt_error_m, virtual_service

IMU_HZ = 200.0


def _health_bits(svc: Service) -> tuple[int, int]:
    h = svc.update_health()
    _, enabled, healthy = h.sensor_bitmaps()
    assert enabled & SENSOR_BITS_IMU == SENSOR_BITS_IMU  # the sensors stay enabled while lost
    return h.system_status, healthy


def _all_healthy(svc: Service) -> None:
    status, healthy = _health_bits(svc)
    assert status == MAV_STATE_ACTIVE, svc.counters()
    want = SENSOR_BITS_IMU | SENSOR_BITS_BARO | SENSOR_BITS_GPS | SENSOR_BITS_NAV
    assert healthy & want == want


def test_transient_bus_errors_are_retried_counted_and_nothing_is_lost() -> None:
    bus = I2cFaults(error_rate=0.03, nack_rate=0.01)
    with virtual_service(mpu_bus=bus, baro_bus=bus) as svc:
        svc.advance_virtual(40.0)
        inj = svc.injected()
        c = svc.counters()
        # every failed transaction is counted by the driver that made it (retries included)
        assert inj["bus.0x68.eio"] + inj["bus.0x68.nack"] == c["mpu6050"]["bus_errors"] > 50
        assert inj["bus.0x77.eio"] + inj["bus.0x77.nack"] == c["ms5611"]["bus_errors"] > 20
        # a pass that failed after the retries is made up by the next: the FIFO kept the samples
        assert c["service"]["imu_samples_missing"] == 0 and c["estimator"]["imu_gaps"] == 0
        assert c["estimator"]["imu"] == pytest.approx(40.0 * IMU_HZ, abs=5)
        assert c["service"]["bus_reopens"] == 0
        _all_healthy(svc)
        assert abs(alt_error_m(svc)) < 0.5


def test_error_storm_reopens_the_bus_and_both_chips_come_back() -> None:
    bus = I2cFaults(burst_every_s=20.0, burst_len_s=0.6)  # every transaction fails for 0.6 s
    with virtual_service(mpu_bus=bus, baro_bus=bus) as svc:
        svc.advance_virtual(19.0)
        before = svc.estimator.all_counters()["imu"]
        svc.advance_virtual(18.0)  # to 37 s (the clock starts at the end of the drivers' set-up, 0.18 s)
        c = svc.counters()
        assert c["service"]["bus_reopens"] >= 1
        assert c["service"]["reinits"] >= 2  # both chips re-initialised once they answer again
        # what the burst cost is accounted for: the samples that the time gaps show are missing
        missing = c["service"]["imu_samples_missing"]
        assert missing > 0 and c["service"]["imu_gaps"] >= 1
        got = svc.estimator.all_counters()["imu"] - before
        assert got + missing == pytest.approx(18.0 * IMU_HZ, abs=3)
        _all_healthy(svc)
        assert abs(alt_error_m(svc)) < 1.0


def test_silently_reset_imu_is_detected_and_reinitialised_quickly() -> None:
    with virtual_service({"sim": {"faults": {"mpu": {"silent_reset_at_s": [15.0, 25.0]}}}}) as svc:
        svc.advance_virtual(35.0)
        c = svc.counters()
        assert svc.injected()["mpu.silent_reset"] == 2
        assert c["mpu6050"]["reinits"] == 2
        assert c["service"]["imu_quiet_checks"] >= 2  # found by the quiet-IMU check, not the 1 s one
        # each reset costs the quiet time and the re-initialisation (0.18 s of datasheet waits), well under
        # the 0.5 s sensor timeout: the IMU is never reported lost
        assert c["service"]["imu_samples_missing"] <= 2 * 0.25 * IMU_HZ
        assert c["sensors_lost_events"]["imu"] == 0
        _all_healthy(svc)


def test_fifo_overflow_is_reset_and_the_lost_samples_counted() -> None:
    with virtual_service({"sim": {"faults": {"mpu": {"fifo_flood_every_s": 12.0}}}}) as svc:
        svc.advance_virtual(37.0)
        c = svc.counters()
        floods = svc.injected()["mpu.fifo_flood"]
        assert floods == 3
        assert c["mpu6050"]["fifo_overflows"] + c["mpu6050"]["fifo_misaligned"] == floods
        assert c["mpu6050"]["samples_lost"] > 0
        assert c["service"]["imu_samples_missing"] == c["mpu6050"]["samples_lost"]
        _all_healthy(svc)


def test_imu_lost_withholds_the_solution_says_so_and_recovers() -> None:
    with virtual_service(mpu_bus=I2cFaults(absent_windows=((20.0, 5.0),))) as svc:
        svc.advance_virtual(19.0)
        _all_healthy(svc)
        svc.advance_virtual(3.0)
        status, healthy = _health_bits(svc)
        h = svc.update_health()
        assert status == MAV_STATE_CRITICAL
        assert healthy & SENSOR_BITS_IMU == 0 and healthy & SENSOR_BITS_NAV == 0
        assert healthy & SENSOR_BITS_BARO and healthy & SENSOR_BITS_GPS
        assert "IMU lost" in h.nav_lost_reason and not h.navigating
        published = svc.fusion.stats.solutions
        svc.advance_virtual(2.5)  # still inside the window: nothing it cannot stand behind goes out
        assert svc.fusion.stats.solutions == published
        assert svc.i2c is not None and svc.i2c.imu is not None and svc.i2c.imu.failed
        assert svc.counters()["service"]["reinit_failures"] >= 1
        svc.advance_virtual(7.5)  # back at 25 s; re-initialised within the back-off, solution again
        assert svc.fusion.stats.solutions > published
        _all_healthy(svc)
        assert svc.update_health().nav_lost_reason == ""
        c = svc.counters()
        assert c["sensors_lost_events"]["imu"] == 1
        # the outage is accounted for: 5 s and at most one back-off (1 s) of samples
        assert 5.0 * IMU_HZ <= c["service"]["imu_samples_missing"] <= 6.3 * IMU_HZ
        assert abs(alt_error_m(svc)) < 1.0


def test_imu_lost_in_flight_no_wrong_solution_is_published_afterwards() -> None:
    # lost for 3 s at 100 s, in a climbing turn: the estimator bridges the gap blind, and the service
    # publishes again only while the GPS agrees with it. The defaults (nav, simulators, learnt noise):
    # 0.20 m at worst (kalman, the default; constant, tanh and sinh 0.30: docs/faults.md "Tests")
    with virtual_service(mpu_bus=I2cFaults(absent_windows=((100.0, 3.0),))) as svc:
        svc.advance_virtual(100.0)
        published_s = 0
        for _ in range(30):
            published = svc.fusion.stats.solutions
            svc.advance_virtual(1.0)
            h = svc.update_health()
            if svc.fusion.stats.solutions > published:
                published_s += 1
                assert abs(alt_error_m(svc)) < 1.0
            else:
                assert h.nav_lost_reason and h.system_status == MAV_STATE_CRITICAL
        assert svc.fusion.stats.withheld_after_imu_loss > 0
        # ... and it does publish again: the 3 s lost, one withheld and the rest judged (27 s)
        assert published_s >= 25


def test_an_autopilots_odometry_goes_out_failed_at_its_rate_through_an_i2c_loss() -> None:
    """The chips stop answering: an autopilot profile's ODOMETRY turns failed once 2.5 of its periods pass
    without a solution, then keeps going at its rate, paced by the clock: no solution comes to tick the
    component, and the link pump must not sleep as if one would (it once did, for up to its 1 s
    backstop: 800 ms without a message here, where ArduPilot times the source out after 500 ms)."""
    loss = (40.0, 3.0)
    sent: list[tuple[float, int]] = []
    with virtual_service({"mavlink": {"profile": "ardupilot"}}, mpu_bus=I2cFaults(absent_windows=(loss,)),
                         baro_bus=I2cFaults(absent_windows=(loss,))) as svc:
        comp = svc.component
        broadcast = comp.broadcast

        def spy(msgs: Any, now_s: float) -> None:
            msgs = list(msgs)
            sent.extend((now_s, m.quality) for m in msgs if m.get_type() == "ODOMETRY")
            broadcast(msgs, now_s)

        comp.broadcast = spy  # type: ignore[method-assign]
        svc.advance_virtual(loss[0] + 2.0)
    around = [(t, q) for t, q in sent if t >= loss[0] - 1.0]
    last_valid = max(t for t, q in around if q > 0)
    failed = [t for t, q in around if q < 0]
    assert last_valid < loss[0] and failed and min(failed) > last_valid
    # the first failed one at the first 25 ms tick of the virtual runtime after the 83 ms at 30 Hz
    assert min(failed) - last_valid <= 0.1 + 1e-9
    gaps = [b - a for (a, _), (b, _) in itertools.pairwise(around)]
    assert max(gaps) <= 0.1 + 1e-9, max(gaps)
    assert len(failed) >= 35  # 1.9 s of them at 30 Hz (on the runtime's 25 ms ticks: 20-40 Hz)


# (was xfail with the paper's gains: the tilt off by ~12 deg after the gap biased f_D for tens of seconds;
# with the real-board defaults -- tilt gates a multirotor passes, the designed gains -- it comes back)
def test_imu_lost_in_flight_the_estimate_comes_back() -> None:
    with virtual_service(mpu_bus=I2cFaults(absent_windows=((100.0, 3.0),))) as svc:
        svc.advance_virtual(130.0)
        svc.update_health()
        assert svc.update_health().nav_lost_reason == ""
        assert abs(alt_error_m(svc)) < 1.0


def test_baro_lost_navigates_on_gps_alone_and_recovers() -> None:
    with virtual_service(baro_bus=I2cFaults(absent_windows=((20.0, 10.0),))) as svc:
        svc.advance_virtual(22.0)
        updates = svc.estimator.all_counters()
        status, healthy = _health_bits(svc)
        assert status == MAV_STATE_CRITICAL
        assert healthy & SENSOR_BITS_BARO == 0
        assert healthy & SENSOR_BITS_NAV  # the solution is still published: GPS + IMU
        published = svc.fusion.stats.solutions
        svc.advance_virtual(7.0)
        now = svc.estimator.all_counters()
        assert now["baro_updates"] == updates["baro_updates"]  # no baro in the filter ...
        assert now["gps_updates"] - updates["gps_updates"] >= 65  # ... the GPS carries it (10 Hz)
        # one per output instant (the 20 Hz grid of the position streams), as on the board
        assert svc.fusion.stats.solutions - published == pytest.approx(7.0 * 20, rel=0.05)
        assert svc.estimator.solution().gps_valid
        assert abs(alt_error_m(svc)) < 0.5
        svc.advance_virtual(4.0)
        _all_healthy(svc)
        c = svc.counters()
        assert c["service"]["imu_samples_missing"] == 0  # losing the baro cost the IMU nothing
        assert c["sensors_lost_events"]["baro"] == 1


def test_gps_lost_predicts_with_k0_and_recovers() -> None:
    with virtual_service({"sim": {"faults": {"gps": {"silent_windows": [[20.0, 10.0]]}}}}) as svc:
        svc.advance_virtual(20.0)
        std_before = svc.estimator.solution().alt_std_m
        gps_updates = svc.estimator.all_counters()["gps_updates"]
        svc.advance_virtual(9.0)
        sol = svc.estimator.solution()
        status, healthy = _health_bits(svc)
        assert status == MAV_STATE_CRITICAL and healthy & SENSOR_BITS_GPS == 0
        assert healthy & SENSOR_BITS_NAV
        assert not sol.gps_valid  # K = 0: prediction with the damping loop on the baro
        assert svc.estimator.all_counters()["gps_updates"] == gps_updates
        assert sol.alt_std_m > std_before  # the uncertainty grows without GPS ...
        assert abs(alt_error_m(svc)) < 3 * sol.alt_std_m + 0.05  # ... and still covers the error
        svc.advance_virtual(3.0)
        sol = svc.estimator.solution()
        assert sol.gps_valid and sol.alt_std_m < std_before * 1.5
        _all_healthy(svc)


def test_gps_no_fix_is_counted_and_reported_lost() -> None:
    with virtual_service({"sim": {"faults": {"gps": {"no_fix_windows": [[20.0, 5.0]]}}}}) as svc:
        svc.advance_virtual(24.0)
        assert _health_bits(svc)[1] & SENSOR_BITS_GPS == 0
        assert not svc.estimator.solution().gps_valid
        svc.advance_virtual(3.0)
        assert svc.estimator.all_counters()["gps_nofix"] == svc.injected()["gps.no_fix"] == 50
        _all_healthy(svc)


def test_gps_jumps_are_rejected_by_the_gate_and_counted() -> None:
    faults = {"gps": {"jump_every_s": 20.0, "jump_len_s": 1.0, "jump_m": 30.0}}
    with virtual_service({"sim": {"faults": faults}}) as svc:
        svc.advance_virtual(35.0)
        c = svc.counters()["estimator"]
        assert c["gps_rejected"] == svc.injected()["gps.jump"] == 10
        assert c["gate_resets"] == 0
        assert abs(alt_error_m(svc)) < 0.3


def test_a_gate_that_rejects_too_long_is_reset_not_locked_out() -> None:
    # GPS off by 30 m for 8 s: after gate_reset_s (5 s) the filter re-acquires on it, and re-acquires
    # the truth when the jump ends; never stuck rejecting
    faults = {"gps": {"jump_every_s": 20.0, "jump_len_s": 8.0, "jump_m": 30.0}}
    with virtual_service({"sim": {"faults": faults}}) as svc:
        svc.advance_virtual(27.5)
        assert svc.estimator.all_counters()["gate_resets"] >= 1
        svc.advance_virtual(12.0)
        c = svc.counters()["estimator"]
        assert c["gps_rejected"] > 0 and c["gate_resets"] >= 2
        assert abs(alt_error_m(svc)) < 1.0
        assert svc.estimator.solution().gps_valid


def test_baro_spikes_and_bad_adc_reads_are_rejected_and_counted() -> None:
    faults = {"baro": {"spike_rate": 0.05, "spike_m": 25.0, "adc_zero_rate": 0.02, "adc_saturate_rate": 0.01}}
    with virtual_service({"sim": {"faults": faults}}) as svc:
        svc.advance_virtual(35.0)
        inj = svc.injected()
        c = svc.counters()
        assert c["ms5611"]["failed_conversions"] == inj["baro.adc_zero"] + inj["baro.adc_saturate"] > 10
        # a spike during the alignment goes into the datum average; after it, every one is gated
        assert c["estimator"]["baro_rejected"] >= 0.6 * inj["baro.spike"] > 10
        assert abs(alt_error_m(svc)) < 0.5
        _all_healthy(svc)


def test_babbling_gps_is_counted_and_still_used() -> None:
    faults = {"gps": {"garbage_rate": 0.2, "bad_checksum_rate": 0.05, "truncate_rate": 0.05, "merge_rate": 0.03,
                      "nan_rate": 0.05}}
    with virtual_service({"sim": {"faults": faults}}) as svc:
        svc.advance_virtual(35.0)
        inj = svc.injected()
        g = svc.counters()["gps"]
        assert inj["gps.garbage"] > 20 and g["bytes_garbage"] > 0
        assert g["checksum_errors"] + g["malformed"] >= inj["gps.bad_checksum"]
        e = svc.estimator.all_counters()
        assert e["gps_updates"] > 0.6 * 25 * 10  # most epochs still make a fix the filter uses
        assert e["gps_rejected"] == 0  # nothing damaged got through as a plausible wrong altitude
        assert abs(alt_error_m(svc)) < 0.3
        _all_healthy(svc)


def test_serial_device_unplugged_and_back_is_reopened() -> None:
    with virtual_service({"sim": {"faults": {"gps": {"disconnect_windows": [[20.0, 3.0]]}}}}) as svc:
        svc.advance_virtual(22.0)
        assert not svc.gps.is_open
        assert _health_bits(svc)[1] & SENSOR_BITS_GPS == 0
        svc.advance_virtual(10.0)
        g = svc.counters()["gps"]
        assert svc.injected()["gps.disconnect"] == 1
        assert g["port_errors"] >= 1 and g["reopens"] >= 1 and svc.gps.is_open
        _all_healthy(svc)
        assert svc.estimator.solution().gps_valid


def test_the_estimate_stays_finite_and_bounded_under_everything_at_once() -> None:
    from hilnav.soak import fault_plan

    faults, per_device = fault_plan(0.1)
    with virtual_service({"sim": {"faults": faults}}, mpu_bus=per_device["mpu"], baro_bus=per_device["baro"]) as svc:
        for _ in range(30):
            svc.advance_virtual(1.0)
            if svc.estimator.phase == PHASE_NAV:
                sol = svc.estimator.solution()
                assert math.isfinite(sol.alt_m) and math.isfinite(sol.vz_down_mps)
                assert abs(alt_error_m(svc)) < 2.0
        injected = {k: n for k, n in svc.injected().items() if n}
        # bus faults are drawn per transaction (the FIFO's at 20 passes a second, the baro's at 40): what
        # matters is that every kind of the plan happened, several times over
        assert len(injected) >= 10 and sum(injected.values()) > 30, injected


def test_saturated_imu_readings_are_dropped_and_counted() -> None:
    with virtual_service({"sim": {"faults": {"mpu": {"spike_rate": 0.01}}}}) as svc:
        svc.advance_virtual(30.0)
        spikes = svc.injected()["mpu.spike"]
        assert spikes > 20
        # a spike in a sample the FIFO read drops is not seen; every one seen is dropped
        assert 0.9 * spikes <= svc.i2c.stats.imu_saturated <= spikes
        svc.fusion.take_held()  # the samples the hand-off still holds for the next output instant
        assert svc.estimator.all_counters()["imu"] == svc.counters()["mpu6050"]["samples"] - svc.i2c.stats.imu_saturated
        assert abs(alt_error_m(svc)) < 0.3
        _all_healthy(svc)


def test_an_error_storm_moves_every_driver_to_the_new_bus_handle() -> None:
    # the board's path (the simulated bus hands out a new handle per open, and a closed one fails as
    # smbus2's does: TypeError from ioctl(None, ...)): only the MPU-6050 storms; the MS5611 kept
    # answering and must not be left on the closed handle
    with virtual_service(mpu_bus=I2cFaults(burst_every_s=20.0, burst_len_s=0.6)) as svc:
        svc.advance_virtual(25.0)
        rig, i2c = svc.rig, svc.i2c
        assert i2c is not None
        c = svc.counters()
        assert c["service"]["bus_reopens"] >= 1
        assert len(rig.handles) == 1 + c["service"]["bus_reopens"]
        assert all(h.fd is None for h in rig.handles[:-1]) and rig.handles[-1].fd is not None
        assert i2c.mpu.dev.bus is rig.handles[-1] and i2c.ms5611.dev.bus is rig.handles[-1]
        assert c["service"]["chip_faults"] == 0 and c["service"]["worker_faults"] == 0
        assert not c.get("barrier_faults")
        baro = c["ms5611"]["samples"]
        svc.advance_virtual(2.0)
        assert svc.counters()["ms5611"]["samples"] > baro + 50  # the baro kept delivering
        _all_healthy(svc)


def test_a_driver_left_on_a_closed_handle_is_caught_counted_and_reinitialised() -> None:
    # what killed the I2C thread before: a chip still holding the closed smbus2 handle raises TypeError,
    # not OSError. The chip's barrier counts it, marks it failed and re-initialises it on the open handle
    with virtual_service() as svc:
        svc.advance_virtual(15.0)
        i2c = svc.i2c
        assert i2c is not None
        stale = svc.rig.open_bus()
        stale.close()
        i2c.ms5611.rebind(stale)  # a supervisor bug that forgot one driver
        svc.advance_virtual(3.0)
        c = svc.counters()
        assert c["service"]["chip_faults"] >= 1 and c["service"]["reinits"] >= 1
        assert i2c.ms5611.dev.bus is i2c.bus.handle
        assert c["service"]["worker_faults"] == 0
        _all_healthy(svc)
