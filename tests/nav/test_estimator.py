"""The Estimator: alignment, tilt, sample timing, GPS validity."""

import math

import numpy as np
import pytest

from hilnav.atmosphere import normal_gravity_mps2
from hilnav.nav import Estimator, NavConfig
from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution

LAT = 45.0


def _fly(est, seconds, *, roll_deg=0.0, roll_rate_start=None, climb=None, baro_offset=-30.0, gps=True,
         gps_gap=None, gyro_bias=(0.0, 0.0, 0.0), rng=None, imu_hz=200, t0=0.0, h0=100.0):
    """A vehicle that stays still, then (optionally) rolls to ``roll_deg`` at 20°/s and climbs/dives
    with the acceleration pulses of ``climb`` [(start, length, a_up)], noise from ``rng``."""
    rng = rng or np.random.default_rng(0)
    h, v, roll = h0, 0.0, 0.0
    sols = []
    truth = []
    dt = 1.0 / imu_hz
    for k in range(int(seconds * imu_hz)):
        t = t0 + k * dt
        a_up = sum(a for (s, n, a) in (climb or []) if s <= t < s + n)
        v += a_up * dt
        h += v * dt
        wx = 0.0
        if roll_rate_start is not None and roll_rate_start <= t and roll < math.radians(roll_deg):
            wx = math.radians(20.0)
            roll = min(math.radians(roll_deg), roll + wx * dt)
        f_d = -a_up - normal_gravity_mps2(math.radians(LAT), h)
        fy, fz = math.sin(roll) * f_d, math.cos(roll) * f_d
        n = rng.normal(0, 0.02, 3)
        s = est.step(ImuSample(t, n[0], fy + n[1], fz + n[2], wx + gyro_bias[0], gyro_bias[1], gyro_bias[2]))
        if k % 4 == 0:
            est.step(BaroSample(t, 0.0, 20.0, h + baro_offset + rng.normal(0, 0.3)))
        in_gap = gps_gap is not None and gps_gap[0] <= t < gps_gap[1]
        if gps and k % 20 == 0 and not in_gap:
            est.step(GpsFix(t, 3, LAT, 10.0, h + rng.normal(0, 0.05), 0.0, 0.0, -v))
        if s is not None:
            sols.append(s)
            truth.append((h, v))
    return sols, np.array(truth)


def test_alignment_datum_and_gyro_bias():
    est = Estimator(NavConfig(mode="sinh", align_s=10.0))
    sols, _ = _fly(est, 12.0, gyro_bias=(0.01, -0.02, 0.005))
    assert est.phase == "nav" and est.aligned_by == "static"
    assert est.datum_m == pytest.approx(30.0, abs=0.2)
    assert est.gyro_bias == pytest.approx((0.01, -0.02, 0.005), abs=2e-3)
    assert isinstance(sols[0], NavSolution)
    assert sols[0].t_s == pytest.approx(10.0, abs=0.01)
    assert sols[-1].alt_m == pytest.approx(100.0, abs=0.3)


def test_moving_vehicle_restarts_alignment():
    # without GPS (with GPS and baro a moving vehicle aligns in flight: test_inflight_alignment...)
    est = Estimator(NavConfig(align_s=5.0, align_timeout_s=1000.0))
    _fly(est, 20.0, climb=[(2.0, 1.0, 2.0), (3.0, 1.0, -2.0), (7.0, 1.0, 2.0), (8.0, 1.0, -2.0)], gps=False)
    assert est.counters["align_restarts"] >= 1
    assert est.phase == "nav"


def test_tilted_manoeuvring_vehicle_gets_the_right_down_specific_force():
    climb = [(30.0, 4.0, 1.5), (40.0, 4.0, -1.5), (60.0, 4.0, -2.5), (70.0, 4.0, 2.5)]
    est = Estimator(NavConfig(mode="sinh"))
    sols, truth = _fly(est, 90.0, roll_deg=30.0, roll_rate_start=20.0, climb=climb, gps_gap=(25.0, 90.0))
    err = np.array([s.alt_m for s in sols]) - truth[:, 0]
    verr = np.array([-s.vz_down_mps for s in sols]) - truth[:, 1]
    assert sols[-1].roll_rad == pytest.approx(math.radians(30.0), abs=0.01)
    assert np.max(np.abs(verr)) < 0.15
    assert np.max(np.abs(err)) < 1.0
    # the same flight with the accelerometer z axis taken as f_D (no attitude) is far off
    cos_err = normal_gravity_mps2(math.radians(LAT), 100.0) * (1 - math.cos(math.radians(30)))
    assert cos_err > 1.0  # 1.3 m/s² of fake vertical acceleration: tens of metres in a minute


def test_gps_outage_means_no_gps_update_and_validity_follows_timeout():
    est = Estimator(NavConfig(mode="sinh", gps_timeout_s=0.5))
    _fly(est, 15.0)
    assert est.gps_valid
    n_updates = est.vc.counts["gps_updates"]
    # fixes without a 3-D fix are counted and never fused (K = 0)
    t = 15.0
    for k in range(200):
        est.step(ImuSample(t + k * 0.005, 0.0, 0.0, -normal_gravity_mps2(math.radians(LAT), 100.0), 0, 0, 0))
        if k % 10 == 0:
            est.step(GpsFix(t + k * 0.005, 0, LAT, 10.0, 500.0))
    assert est.vc.counts["gps_updates"] == n_updates
    assert est.counters["gps_nofix"] == 20
    assert not est.gps_valid
    assert est.solution().alt_m == pytest.approx(100.0, abs=0.5)


def test_duplicate_and_out_of_order_imu_samples_are_dropped_and_counted():
    est = Estimator(NavConfig(align_s=1.0))
    g = -normal_gravity_mps2(math.radians(LAT), 0.0)
    for t in (0.0, 0.01, 0.02, 0.02, 0.015, 0.03):
        est.step(ImuSample(t, 0.0, 0.0, g, 0.0, 0.0, 0.0))
    assert est.counters["imu_dt_bad"] == 2
    with pytest.raises(TypeError, match="ImuSample"):
        est.step("not a sample")  # type: ignore[arg-type]


def test_datum_learnt_at_first_fix_when_alignment_had_none():
    est = Estimator(NavConfig(mode="kalman", align_s=2.0))
    _fly(est, 5.0, gps=False)
    assert est.phase == "nav" and not est.datum_known
    sols, truth = _fly(est, 10.0, t0=5.0)
    assert est.datum_known and est.counters["datum_late"] == 1
    assert sols[-1].alt_m == pytest.approx(truth[-1, 0], abs=0.3)


def test_reconfigure_keeps_state_and_refuses_unstable_gains():
    est = Estimator(NavConfig(mode="sinh"))
    _fly(est, 12.0)
    h = est.solution().alt_m
    est.reconfigure(est.cfg.with_(mode="tanh", c1=0.5))
    assert est.solution().alt_m == h
    assert est.vc.p.c1 == 0.5
    with pytest.raises(ValueError, match="unstable"):
        est.reconfigure(est.cfg.with_(c2=1e-7))


def test_static_alignment_takes_the_vertical_accelerometer_error():
    # an IMU that reads 2 % short along gravity (log171's reads 9.59 m/s² at rest): without the alignment
    # taking it, the INS would run away at 0.2 m/s² until the slow loop absorbs it
    est = Estimator(NavConfig(mode="sinh", align_s=10.0))
    g = normal_gravity_mps2(math.radians(LAT), 100.0)
    scale = 0.98
    for k in range(200 * 60):
        t = k / 200
        est.step(ImuSample(t, 0.0, 0.0, -g * scale, 0.0, 0.0, 0.0))
        if k % 4 == 0:
            est.step(BaroSample(t, 0.0, 20.0, 70.0))
    assert est.vc.ab == pytest.approx(-0.02 * g, rel=1e-3)
    sol = est.solution()
    assert abs(sol.vz_down_mps) < 1e-3
    assert sol.alt_m == pytest.approx(70.0, abs=0.01)


def test_imu_gap_is_coasted_not_integrated():
    est = Estimator(NavConfig(mode="sinh", align_s=2.0))
    g = normal_gravity_mps2(math.radians(LAT), 100.0)
    for k in range(600):
        est.step(ImuSample(k / 200, 0.0, 0.0, -g, 0.0, 0.0, 0.0))
    v0 = est.solution().vz_down_mps
    # 2.5 s of lost samples, then a sample caught in a 3 g vibration peak
    est.step(ImuSample(3.0 + 2.5, 0.0, 0.0, -3 * g, 0.0, 0.0, 0.0))
    assert est.counters["imu_gaps"] == 1
    assert abs(est.solution().vz_down_mps - v0) < 1e-6
    # the covariance takes an unknown acceleration over the gap (2 m/s² 1σ by default): 5 m/s after 2.5 s
    assert est.solution().vz_std_mps == pytest.approx(5.0, rel=0.01)
    assert est.solution().alt_std_m == pytest.approx(2.0 * 2.5**2 / 2, rel=0.05)


def test_state_columns_are_the_solutions_numbers_bit_for_bit():
    """The replay keeps every step as raw_state() and converts at the end: the columns must be the
    very floats solution() gives at each of those steps (GPS outage included: gps_valid flips)."""
    est = Estimator(NavConfig(mode="tanh", align_s=5.0))
    rng = np.random.default_rng(3)
    raw, sols = [], []
    t = 0.0
    for k in range(200 * 40):
        t = k / 200.0
        g = -normal_gravity_mps2(math.radians(LAT), 100.0)
        fresh = est.update(ImuSample(t, *rng.normal(0, 0.02, 2), g + rng.normal(0, 0.02), 0.0, 0.0, 0.0))
        if k % 10 == 0:
            est.update(BaroSample(t, 0.0, 20.0, 70.0 + rng.normal(0, 0.3)))
        if k % 20 == 0 and not 15.0 <= t < 25.0:
            est.update(GpsFix(t, 3, LAT, 10.0, 100.0 + rng.normal(0, 0.05), 0.0, 0.0, 0.0))
        if fresh:
            raw.extend(est.raw_state())
            sols.append(est.solution())
    cols = est.state_columns(raw)
    names = ("t_s", "alt_m", "vz_down_mps", "alt_std_m", "vz_std_mps", "gps_valid", "baro_alt_m")
    for name, col in zip(names, cols):
        want = np.array([getattr(s, name) for s in sols])
        assert col.dtype == want.dtype and col.tobytes() == want.tobytes(), name
    assert cols[5].any() and not cols[5].all()
    assert all(c.shape == (0,) for c in Estimator().state_columns([]))


def test_the_tilt_gate_stands_above_the_receivers_velocity_noise():
    # a receiver with 0.15 m/s of velocity noise (the corpus's) and no acceleration: its 1 s differences
    # scatter by 0.2 m/s², which at a fixed 0.2 m/s² gate held the tilt's correction at half the fixes
    rng = np.random.default_rng(3)
    est = Estimator(NavConfig(gps_vel_noise_mps=0.15))
    for k in range(600):
        t = 0.2 * k
        est._horizontal_accel_gate(GpsFix(t, 3, LAT, 10.0, 100.0, 5.0 + rng.normal(0, 0.15),
                                          rng.normal(0, 0.15), 0.0))
    assert est.counters["tilt_held"] <= 15  # 1 % of the fixes (a 3σ gate on a 2-D norm), not half
    # ...while a real 1 m/s² acceleration holds it at (nearly) every fix
    for k in range(100):
        t = 200.0 + 0.2 * k
        est._horizontal_accel_gate(GpsFix(t, 3, LAT, 10.0, 100.0, 5.0 + 1.0 * (t - 200.0), 0.0, 0.0))
    assert est.counters["tilt_held"] >= 90


def test_the_written_out_hot_paths_are_their_references_bit_for_bit():
    """Estimator.update writes VerticalChannel.propagate and InsHistory.push out, and solution()
    Tilt's angles (the per-sample hot paths): each step must be the reference's floats."""
    import copy

    est = Estimator(NavConfig(mode="sinh", align_s=5.0))
    rng = np.random.default_rng(5)
    steps = 0
    for k in range(200 * 30):
        t = k / 200.0
        g = -normal_gravity_mps2(math.radians(LAT), 100.0)
        imu = ImuSample(t, *rng.normal(0, 0.05, 2), g + 0.3 * math.sin(t) + rng.normal(0, 0.05),
                        *rng.normal(0, 0.01, 3))
        before = copy.deepcopy((est.vc, est.history, est.tilt)) if est.vc is not None else None
        if est.update(imu) and before is not None and est._t_imu - t == 0.0 and est.counters["imu_gaps"] == 0:
            vc, hist, tilt = before
            bx, by, bz = est.gyro_bias
            dt = t - hist.t[(hist.i - 1) % hist.capacity]
            f_d = tilt.step(imu.ax_mps2, imu.ay_mps2, imu.az_mps2, imu.gx_radps - bx, imu.gy_radps - by,
                            imu.gz_radps - bz, dt, t >= est._tilt_hold_until)
            vc.propagate(-f_d, dt)
            hist.push(t, vc.h, vc.v)
            assert (vc.h, vc.v, vc.t_s) == (est.vc.h, est.vc.v, est.vc.t_s)
            assert (hist.t, hist.h, hist.v, hist.i, hist.count) == (est.history.t, est.history.h, est.history.v,
                                                                    est.history.i, est.history.count)
            steps += 1
        if k % 4 == 0:
            est.update(BaroSample(t, 0.0, 20.0, 70.0 + rng.normal(0, 0.3)))
        if k % 20 == 0 and not 15.0 <= t < 22.0:
            est.update(GpsFix(t, 3, LAT, 10.0, 100.0 + rng.normal(0, 0.05), 0.0, 0.0, 0.0))
        if est.vc is not None and k % 3 == 0:
            sol = est.solution()
            var_h, var_v = est.vc.output_var()
            assert type(sol) is NavSolution
            assert (sol.alt_std_m, sol.vz_std_mps) == (math.sqrt(var_h), math.sqrt(var_v))
            assert (sol.roll_rad, sol.pitch_rad) == (est.tilt.roll_rad, est.tilt.pitch_rad)
    assert steps > 4000
