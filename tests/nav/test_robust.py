"""Issue 12: the estimator survives hostile input — nothing escapes, nothing goes non-finite, the 1σ is
honest, the gates are not fooled by one sample, the timeouts follow the measured rates, unstable gain sets
are refused, and a restart in flight navigates within seconds. Each case failed on the estimator before."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from hilnav.atmosphere import normal_gravity_mps2
from hilnav.nav import Estimator, NavConfig, VerticalChannel
from hilnav.nav.config import MODES
from hilnav.nav.gains import Gains, UnstableGains, check_loop, discrete_spectral_radius
from hilnav.nav.gravity import GravityModel
from hilnav.presets import PAPER
from hilnav.samples import BaroSample, GpsFix, ImuSample

LAT = 45.0
G100 = normal_gravity_mps2(math.radians(LAT), 100.0)

Baro = Callable[[float, float], float | None]  # (t, true h) -> baro altitude or None (no sample)
Gps = Callable[[float, float, float], GpsFix | None]  # (t, true h, true v up) -> fix or None


def _gps_ok(t: float, h: float, v: float) -> GpsFix:
    return GpsFix(t, 3, LAT, 10.0, h, 0.0, 0.0, -v)


def _samples(seconds: float, *, imu_hz: float = 100.0, baro_hz: float = 10.0, gps_hz: float = 5.0,
             baro: Baro | None = None, gps: Gps | None = None, t0: float = 0.0, h0: float = 100.0,
             a_up: Callable[[float], float] = lambda t: 0.0, seed: int = 0,
             accel_noise: float = 0.02) -> Iterator[tuple[object, float]]:
    """A level vehicle (truth h(t) from ``a_up``) as samples in time order, each with the true altitude."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / imu_hz
    h, v = h0, 0.0
    kb = round(imu_hz / baro_hz)
    kg = round(imu_hz / gps_hz)
    for k in range(round(seconds * imu_hz)):
        t = t0 + k * dt
        a = a_up(t)
        v += a * dt
        h += v * dt
        n = rng.normal(0.0, accel_noise, 3)
        yield ImuSample(t, n[0], n[1], -(a + normal_gravity_mps2(math.radians(LAT), h)) + n[2], 0.0, 0.0, 0.0), h
        if k % kb == 0:
            alt = (baro or (lambda _t, hh: hh - 30.0))(t, h)
            if alt is not None:
                yield BaroSample(t, 0.0, 20.0, alt + float(rng.normal(0.0, 0.1))), h
        if k % kg == 0:
            f = (gps or _gps_ok)(t, h, v)
            if f is not None:
                yield f, h


def _run(est: Estimator, samples: Iterator[tuple[object, float]]) -> tuple[np.ndarray, np.ndarray, list]:
    """Feed; (times, alt error, solutions) at every IMU step that gave a solution."""
    ts, err, sols = [], [], []
    for s, h in samples:
        sol = est.step(s)  # type: ignore[arg-type]
        if sol is not None:
            ts.append(sol.t_s)
            err.append(sol.alt_m - h)
            sols.append(sol)
    return np.array(ts), np.array(err), sols


def _aligned(mode: str = "sinh", **cfg: object) -> Estimator:
    # the paper's simulation settings (the [nav] defaults are a real board's since issue 13)
    est = Estimator(PAPER.apply().with_(mode=mode, align_s=5.0, **cfg))
    _run(est, _samples(20.0))
    assert est.phase == "nav"
    return est


# ------------------------------------------------------------------ nothing escapes, nothing poisons
def test_one_nan_accelerometer_sample_does_not_poison_the_state():
    est = _aligned()
    est.step(ImuSample(20.0, math.nan, 0.0, -G100, 0.0, 0.0, 0.0))
    _, err, sols = _run(est, _samples(5.0, t0=20.01))
    assert all(math.isfinite(s.alt_m) and math.isfinite(s.alt_std_m) for s in sols)
    assert np.max(np.abs(err)) < 0.5
    assert est.counters["imu_bad"] == 1
    assert sols[-1].inputs_rejected == 1


def test_every_kind_of_bad_input_is_refused_counted_and_never_raises():
    est = _aligned()
    t = 20.0
    bad = [
        ImuSample(t, math.inf, 0.0, -G100, 0.0, 0.0, 0.0),
        ImuSample(t, 0.0, 0.0, -400.0, 0.0, 0.0, 0.0),  # beyond ±16 g
        ImuSample(t, 0.0, 0.0, -G100, 100.0, 0.0, 0.0),  # beyond ±2000 °/s on every axis
        ImuSample(math.nan, 0.0, 0.0, -G100, 0.0, 0.0, 0.0),
        ImuSample(19.5, 0.0, 0.0, -G100, 0.0, 0.0, 0.0),  # backwards
        BaroSample(t, 0.0, 20.0, math.nan),
        BaroSample(t, 0.0, 20.0, 1e9),
        BaroSample(math.inf, 0.0, 20.0, 70.0),
        BaroSample(t + 1e6, 0.0, 20.0, 70.0),  # stamped on another clock
        GpsFix(t, 3, LAT, 10.0, 1e7),
        GpsFix(t, 3, 95.0, 10.0, 100.0),
        GpsFix(t, 3, LAT, 10.0, 100.0, vz_down_mps=math.inf),
        GpsFix(t, 3, LAT, 10.0, 100.0, alt_std_m=-1.0),
        GpsFix(math.nan, 3, LAT, 10.0, 100.0),
    ]
    for s in bad:
        assert est.update(s) is False
    c = est.all_counters()
    assert c["imu_bad"] == 3 and c["imu_dt_bad"] == 2 and c["baro_bad"] == 4 and c["gps_bad"] == 5
    assert c["inputs_rejected"] == 14
    # the stream goes on as if nothing happened: the later baro samples are not "backwards"
    _, err, _sols = _run(est, _samples(5.0, t0=20.01))
    assert np.max(np.abs(err)) < 0.5 and est.all_counters()["baro_bad"] == 4


def test_a_broken_covariance_is_repaired_counted_and_flagged():
    est = _aligned()
    est.vc.P = [-1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 1e-6, 0.0, 0.0025]  # not positive definite
    _, err, sols = _run(est, _samples(3.0, t0=20.01))
    c = est.all_counters()
    assert c["repairs"] >= 1
    assert sols[-1].degraded and sols[-1].repairs >= 1
    assert all(np.isfinite([s.alt_m, s.alt_std_m, s.vz_std_mps]).all() for s in sols)
    assert np.linalg.eigvalsh(est.vc.covariance()).min() > 0
    assert np.max(np.abs(err)) < 1.0


def test_a_non_finite_state_is_reinitialised_from_the_aiding():
    est = _aligned()
    est.vc.h = math.nan
    est.vc.v = math.inf
    _, err, sols = _run(est, _samples(12.0, t0=20.01))
    assert est.counters["state_repairs"] == 1 and est.counters["reinits"] == 1
    assert all(math.isfinite(s.alt_m) for s in sols)
    assert abs(err[-1]) < 0.5
    assert sols[0].degraded and not sols[-1].degraded  # degraded_hold_s = 10 s


def test_receiver_altitude_accuracy_of_zero_twice_is_floored():
    est = _aligned(mode="kalman")
    for k in range(2):
        est.step(GpsFix(20.0 + 0.2 * k, 3, LAT, 10.0, 100.0, 0.0, 0.0, 0.0, alt_std_m=0.0, vz_std_mps=0.0))
        est.step(ImuSample(20.0 + 0.2 * k + 0.01, 0.0, 0.0, -G100, 0.0, 0.0, 0.0))
    assert est.counters["gps_acc_floored"] == 2
    sol = est.solution()
    assert sol.alt_std_m >= 0.0 and math.isfinite(sol.alt_m)
    assert np.linalg.eigvalsh(est.vc.covariance()).min() > 0


def test_imu_clock_reset_is_adopted_and_navigation_restarts():
    est = _aligned()
    # the clock starts again from 0 (a restarted sensor clock): after a short run the new base is adopted
    _run(est, _samples(20.0, t0=0.0))
    assert est.counters["imu_clock_resets"] == 1
    assert est.phase == "nav" and abs(est.solution().alt_m - 100.0) < 0.5


# ------------------------------------------------------------------ hostile random streams
def _hostile(rng: np.random.Generator, n_imu: int, p_bad: float) -> list[object]:
    """A plausible 100 Hz IMU / 10 Hz baro / 5 Hz GPS stream (n_imu IMU samples, 1.15 n_imu in all) where
    each value is, with probability p_bad, replaced by something hostile (NaN, inf, huge, zero, negative,
    denormal), and the times jitter, repeat, go back and jump ahead (a gap or a clock jump)."""
    hostile = np.array([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 1e6, -1e6, 5e-324])

    def bad(x: np.ndarray) -> np.ndarray:
        hit = rng.random(x.shape) < p_bad
        return np.where(hit, rng.choice(hostile, x.shape), x)

    r = rng.random(n_imu)
    step = 0.01 * rng.uniform(0.5, 1.5, n_imu)
    step = np.where(r < p_bad * 0.4, 0.0, step)  # duplicate time
    step = np.where(r < p_bad * 0.3, rng.uniform(0.2, 30.0, n_imu), step)  # a gap / a jump ahead
    step = np.where(r < p_bad * 0.2, -rng.uniform(0.0, 2.0, n_imu), step)  # backwards
    t = np.cumsum(step)
    h = 100.0 + np.cumsum(rng.normal(0.0, 0.05, n_imu))
    imu = np.column_stack([t, rng.normal(0, 0.5, (n_imu, 2)), -9.8 + rng.normal(0, 0.5, n_imu),
                           rng.normal(0, 0.02, (n_imu, 3))])
    imu = bad(imu).tolist()
    kb = np.arange(9, n_imu, 10)
    baro = bad(np.column_stack([t[kb], np.full(kb.size, 95000.0), np.full(kb.size, 20.0),
                                h[kb] - 30.0 + rng.normal(0, 0.3, kb.size)])).tolist()
    kg = np.arange(19, n_imu, 20)
    m = kg.size
    fix_type = np.where(rng.random(m) < p_bad, rng.choice([0, 2, 3], m), 3).tolist()
    gps = bad(np.column_stack([t[kg], np.full(m, LAT), np.full(m, 10.0), h[kg] + rng.normal(0, 0.5, m),
                               np.zeros(m), np.zeros(m), rng.normal(0, 0.1, m), np.ones(m), np.ones(m),
                               np.ones(m), np.full(m, 0.3)])).tolist()
    out: list[object] = []
    ib = ig = 0
    for k, row in enumerate(imu):
        out.append(ImuSample(*row))
        if ib < len(baro) and kb[ib] == k:
            out.append(BaroSample(*baro[ib]))
            ib += 1
        if ig < m and kg[ig] == k:
            g = gps[ig]
            out.append(GpsFix(g[0], fix_type[ig], g[1], g[2], g[3], g[4], g[5], g[6], 8, *g[7:]))
            ig += 1
    return out


@settings(max_examples=2, derandomize=True, deadline=None, database=None, suppress_health_check=list(HealthCheck),
          phases=[Phase.explicit, Phase.generate])  # no shrinking: one example is minutes of samples
@given(seed=st.integers(0, 2**32 - 1), p_bad=st.sampled_from([0.01, 0.05]))
def test_every_mode_survives_hostile_streams(seed: int, p_bad: float) -> None:
    """Per mode 2 examples × 50 000 samples (10^5) of hostile input: no exception, a finite state after
    every step and a positive definite covariance after every step that changed it (numpy's eigenvalues:
    the estimator's own test is what is under test), a finite solution with a positive 1σ."""
    stream = _hostile(np.random.default_rng(seed), 43_500, p_bad)
    assert len(stream) >= 50_000
    for mode in MODES:
        est = Estimator(NavConfig(mode=mode, align_s=2.0, align_timeout_s=5.0))
        navigated = 0
        last_p = None
        for s in stream:
            fresh = est.update(s)  # type: ignore[arg-type]
            vc = est.vc
            if vc is None:
                continue
            assert math.isfinite(vc.h) and math.isfinite(vc.v) and math.isfinite(vc.ab), mode
            if vc.P is not last_p:
                last_p = vc.P
                assert np.linalg.eigvalsh(vc.covariance()).min() > 0, (mode, vc.P)
            if fresh:
                navigated += 1
                if navigated % 23 == 0:
                    sol = est.solution()
                    assert math.isfinite(sol.alt_m) and math.isfinite(sol.alt_std_m) and sol.alt_std_m > 0
                    assert math.isfinite(sol.vz_down_mps) and math.isfinite(sol.vz_std_mps)
        assert navigated > 1000, mode


# ------------------------------------------------------------------ an honest 1σ
def test_unaided_the_1sigma_grows_with_the_error():
    """60 s of IMU only: the old estimator kept the 1σ of its last update (0.02 m) while the error grew."""
    est = _aligned(mode="constant")
    s0 = est.solution().alt_std_m
    _, _err, sols = _run(est, _samples(60.0, t0=20.01, baro=lambda t, h: None, gps=lambda t, h, v: None))
    sd = np.array([s.alt_std_m for s in sols])
    assert np.all(np.diff(sd) >= 0)  # monotonic while unaided
    # the model's own growth: white accel noise (0.05 m/s² per sample at 100 Hz) gives q·t³/3 ...
    q = 0.05**2 / 100.0
    assert sd[-1] ** 2 >= q * 60.0**3 / 3.0 + s0**2 - 1e-9
    assert sd[-1] > 50 * s0


def test_output_variance_is_the_covariance_propagation_itself():
    from hilnav.nav.vertical import var_at

    vc = VerticalChannel.single(NavConfig(mode="kalman", accel_bias_rw_mps2_sqrt_s=1e-3, outage_alt_wander_m=0.0,
                                          outage_vrw_mps_sqrt_s=0.0), alt0_m=100.0)
    vc.P = [2.0, 0.3, 0.01, 0.001, 0.5, 0.02, 0.001, 1e-3, 1e-6, 0.0025]
    p = list(vc.P)
    vc.propagate(vc.grav.g(100.0), 7.5)
    want = vc.output_var()
    assert want == var_at(p[0], p[1], p[2], p[4], p[5], p[7], 7.5, vc.c0, vc.p.qa, vc.qab, vc.p.beta_a)
    vc._propagate_cov()
    assert (vc.P[0], vc.P[4]) == want and vc.output_var() == want


def test_the_consider_terms_grow_from_the_last_gps_altitude_only():
    from hilnav.nav.vertical import consider_var

    cfg = NavConfig(mode="kalman", outage_alt_wander_m=2.0, outage_alt_wander_tau_s=20.0,
                    outage_vrw_mps_sqrt_s=0.1)
    vc = VerticalChannel.single(cfg, alt0_m=100.0)
    plain = VerticalChannel.single(cfg.with_(outage_alt_wander_m=0.0, outage_vrw_mps_sqrt_s=0.0), alt0_m=100.0)
    for ch in (vc, plain):
        ch.propagate(ch.grav.g(100.0), 1.0)
        ch.gps_update(100.0)
        ch.propagate(ch.grav.g(100.0), 10.0)
    q_v = 0.1**2 - cfg.accel_noise_mps2**2 / cfg.accel_rate_hz
    # 10 s after the fix: 2σ²·Δt/(Δt + τ) on the altitude, q·Δt on the velocity, on top of P's own
    assert consider_var(10.0, 8.0, 20.0, q_v) == pytest.approx((8.0 * 10.0 / 30.0, q_v * 10.0))
    (h, v), (h0, v0) = vc.output_var(), plain.output_var()
    assert h - h0 == pytest.approx(8.0 * 10.0 / 30.0) and v - v0 == pytest.approx(q_v * 10.0)
    # the gains are not touched: the same estimate with and without
    assert (vc.h, vc.v, vc.P) == (plain.h, plain.v, plain.P)
    # an accepted fix restarts them
    vc.gps_update(100.0)
    assert vc.output_var()[0] == pytest.approx(vc.P[0])


def test_nees_over_unaided_stretches_is_near_one():
    """Monte Carlo with the model's own noise: an unaided stretch of 60 s after 100 s with baro and GPS;
    the normalised squared errors of altitude and velocity, averaged over 200 filters, stay in the
    chi-square band over the stretch (before, the 1σ froze and the NEES grew to hundreds)."""
    rng = np.random.default_rng(12)
    n = 200
    # the model's own noise only: no consider terms (they stand for what the model leaves out)
    cfg = NavConfig(mode="kalman", outage_alt_wander_m=0.0, outage_vrw_mps_sqrt_s=0.0)
    g = GravityModel.at(LAT)
    vc = VerticalChannel.batch([cfg] * n, 500.0 + rng.normal(0, 1.0, n), rng.normal(0, 0.1, n), lat_deg=LAT)
    bias = rng.normal(0, cfg.accel_bias_sigma_mps2, n)
    dt = 1.0 / cfg.accel_rate_hz
    h = 500.0
    nh, nv = [], []
    walk = cfg.accel_bias_rw_mps2_sqrt_s * math.sqrt(dt)
    for k in range(16000):
        # the model's noise: accel_noise_mps2 per sample at accel_rate_hz (= 1/dt here), the bias's walk
        bias = bias + rng.normal(0, walk, n)
        vc.propagate(g.g(h) + bias + rng.normal(0, cfg.accel_noise_mps2, n), dt)
        t = k * dt
        if t < 100.0 and k % 10 == 0:
            vc.baro_update(h + rng.normal(0, cfg.baro_noise_m, n), 0.1, True)
            if k % 20 == 0:
                vc.gps_update(h + rng.normal(0, cfg.gps_alt_noise_m, n))
        if t >= 100.0 and k % 50 == 0:
            nh.append(np.mean((vc.h - h) ** 2 / vc.alt_std_m**2))
            nv.append(np.mean(vc.v**2 / vc.vz_std_mps**2))
    lo, hi = 0.74, 1.30  # 95 % band of chi2(200)/200 is narrower; this is 100's, for margin
    nh_a, nv_a = np.array(nh), np.array(nv)
    assert np.mean((nh_a > lo) & (nh_a < hi)) > 0.8, nh_a
    assert np.mean((nv_a > lo) & (nv_a < hi)) > 0.8, nv_a


# ------------------------------------------------------------------ gates
def test_one_gps_fix_50m_off_after_a_30s_outage_does_not_move_the_estimate():
    est = _aligned()

    def gps(t: float, h: float, v: float) -> GpsFix | None:
        if 20.0 <= t < 50.0:
            return None  # the outage
        if 50.0 <= t < 50.1:
            return GpsFix(t, 3, LAT, 10.0, h + 50.0, 0.0, 0.0, -v)
        return _gps_ok(t, h, v)

    _, err, _ = _run(est, _samples(40.0, t0=20.0, gps=gps))
    assert np.max(np.abs(err)) < 1.0
    assert est.vc.counts["gate_resets"] == 0


def test_one_baro_spike_40m_after_an_8s_baro_gap_does_not_move_the_estimate():
    est = _aligned()

    def baro(t: float, h: float) -> float | None:
        if 20.0 <= t < 28.0:
            return None
        if 28.0 <= t < 28.1:
            return h - 30.0 + 40.0
        return h - 30.0

    # GPS invalid from 20 s on: the baro is the only aiding (the case in which the old gate re-acquired)
    _, err, _ = _run(est, _samples(15.0, t0=20.0, baro=baro, gps=lambda t, h, v: None))
    assert np.max(np.abs(err)) < 1.0
    assert est.vc.counts["gate_resets"] == 0


def test_a_500m_gps_excursion_for_3s_moves_the_estimate_no_more_than_the_gate_allows():
    est = _aligned(mode="kalman")

    def gps(t: float, h: float, v: float) -> GpsFix:
        if 25.0 <= t < 28.0:  # the receiver's altitude jumps by 500 m, its velocity with it
            return GpsFix(t, 3, LAT, 10.0, h + 500.0, 0.0, 0.0, -100.0 if t < 25.5 else 0.0)
        return _gps_ok(t, h, v)

    _ts, err, _sols = _run(est, _samples(15.0, t0=20.0, gps=gps))
    # a fix passes the gate only within gps_gate_sigma (6σ) of the estimate: with σ of a few cm, decimetres
    assert np.max(np.abs(err)) < 0.5
    assert est.vc.counts["gate_resets"] == 0 and est.vc.counts["vel_resets"] == 0


def test_a_persistent_shift_re_acquires_after_the_run_not_on_one_sample():
    """GPS absent; the baro moves by 30 m and stays: re-acquired once the run of consistent rejections has
    lasted gate_reset_s from its first sample, with the velocity on the run's slope (0 here)."""
    est = _aligned(mode="sinh")
    _, err, sols = _run(est, _samples(15.0, t0=20.0, gps=lambda t, h, v: None,
                                      baro=lambda t, h: h - 30.0 + (30.0 if t >= 22.0 else 0.0)))
    ts = np.array([s.t_s for s in sols])
    moved = ts[np.abs(err - 30.0) < 1.0]
    assert moved.size and 27.0 <= moved[0] < 27.5  # 5 s after the first rejected sample at 22 s
    assert est.vc.counts["gate_resets"] == 1
    assert abs(sols[-1].vz_down_mps) < 0.3


def test_gps_vertical_velocity_is_gated():
    est = _aligned(mode="kalman")
    n0 = est.vc.counts["gps_vel_rejected"]
    _run(est, _samples(2.0, t0=20.0, gps=lambda t, h, v: GpsFix(t, 3, LAT, 10.0, h, 0.0, 0.0, 30.0)))
    assert est.vc.counts["gps_vel_rejected"] - n0 >= 9
    assert abs(est.solution().vz_down_mps) < 0.2


# ------------------------------------------------------------------ rate-aware timeouts
def test_a_1hz_receiver_is_valid_between_its_fixes():
    est = Estimator(NavConfig(mode="sinh", align_s=5.0))
    _, _, sols = _run(est, _samples(40.0, gps_hz=1.0))
    valid = np.array([s.gps_valid for s in sols])
    assert valid[20 * 100:].all()  # the old fixed 0.5 s: valid 50 % of the time
    assert est.gps_timeout_s == pytest.approx(2.5, abs=0.01)
    # and it still expires: 2.5 periods after the last fix
    _run(est, _samples(3.0, t0=40.0, gps=lambda t, h, v: None))
    assert not est.gps_valid


def test_the_baro_interval_cap_follows_the_measured_baro_rate():
    est = Estimator(NavConfig(mode="sinh", align_s=5.0))
    _run(est, _samples(20.0, baro_hz=2.0))
    assert est.baro_interval_cap_s == pytest.approx(1.25)
    est2 = Estimator(NavConfig(mode="sinh", align_s=5.0))
    _run(est2, _samples(20.0, baro_hz=50.0))
    assert est2.baro_interval_cap_s == NavConfig().max_baro_interval_s  # the floor


# ------------------------------------------------------------------ gains checked as they run
def test_a_continuous_stable_set_unstable_as_the_discrete_loop_runs_is_refused():
    g = Gains(1000.0, 3e5, 1.0)
    assert not [name for name, ok in __import__("hilnav.nav.gains", fromlist=["x"]).routh_hurwitz(g) if not ok]
    assert discrete_spectral_radius(g, 0.1, 0.01) > 1.0
    with pytest.raises(UnstableGains, match="discrete"):
        check_loop(g, baro_rate_hz=10.0, imu_rate_hz=100.0)
    with pytest.raises(ValueError, match=r"GPS valid.*discrete stability condition"):
        NavConfig(mode="constant", c1=1000.0, c2=3e5, c3=1.0)
    # the PARAM_SET path builds configs with with_: the same refusal
    with pytest.raises(ValueError, match="discrete"):
        NavConfig().with_(c1=1000.0, c2=3e5, c3=1.0)
    # the same gains at a 1 kHz baro / IMU run stably
    check_loop(Gains(1.0, 0.3, 0.01), baro_rate_hz=10.0, imu_rate_hz=100.0)


def test_tanhs_floored_set_and_sinhs_steepest_set_are_checked():
    # sinh's outage set with tanh's floor 0.25: C1·C2 at the floor no longer exceeds C3 (Routh–Hurwitz)
    with pytest.raises(ValueError, match=r"tanh KF set floored at adaptive_min_ratio = 0\.25.*C1 \(C2 - c0\) > C3"):
        NavConfig(mode="tanh", c1=1.1, c2=0.63, c3=0.11, c1_kf=0.61, c2_kf=0.35)
    NavConfig(mode="tanh", c1=1.1, c2=0.63, c3=0.11, c1_kf=0.61, c2_kf=0.35, adaptive_min_ratio=0.8)
    # sinh's multiplier reaches cosh(4) = 27.3: an outage set fine at 1 but not at 27 times its value
    with pytest.raises(ValueError, match=r"sinh KF set x 27\.31"):
        NavConfig(mode="sinh", c1=0.5, c2=0.1, c3=1e-3, c1_kf=0.9, c2_kf=0.5, sinh_clamp_x=4.0)
    with pytest.raises(ValueError, match="adaptive_min_ratio"):
        NavConfig(adaptive_min_ratio=1.5)


def test_non_finite_config_values_are_refused():
    for name in ("c1", "baro_gate_m", "gate_reset_s", "reacquire_tol_m"):
        with pytest.raises(ValueError, match=name):
            NavConfig().with_(**{name: math.nan})
    with pytest.raises(ValueError, match="max_coast_s"):
        NavConfig(max_coast_s=0.1)


# ------------------------------------------------------------------ the delayed update
def test_delayed_fix_velocity_is_taken_after_its_altitude_correction_as_one_joint_update():
    cfg = NavConfig(mode="kalman")
    vc = VerticalChannel.single(cfg, alt0_m=100.0)
    vc.P = [4.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1e-6, 0.0, 0.0025]
    x0 = np.array([vc.h, vc.v])
    p0 = vc.covariance()[:2, :2].copy()
    h_at, v_at = 99.0, 0.5  # the INS at the fix's time (the history)
    z = np.array([101.0, -0.3])
    rh, rv = 0.3**2, 0.2**2
    vc.gps_update(z[0], z[1], 0.3, 0.2, h_at, v_at)
    # the joint update of [h, v] (the accelerometer and baro-bias rows are uncorrelated here)
    s = p0 + np.diag([rh, rv])
    k = p0 @ np.linalg.inv(s)
    x = x0 - k @ (np.array([h_at, v_at]) - z)
    assert vc.h == pytest.approx(x[0], rel=1e-12)
    assert vc.v == pytest.approx(x[1], rel=1e-12)


def test_the_ins_history_moves_with_each_correction():
    est = _aligned(mode="kalman")
    t_past = est._t_imu - 0.2
    h_before, _ = est.history.at(t_past)
    h_now = est.vc.h
    est.step(GpsFix(est._t_imu, 3, LAT, 10.0, h_now + 0.2, 0.0, 0.0, 0.0))
    h_after, _ = est.history.at(t_past)
    assert h_after - h_before == pytest.approx(est.vc.h - h_now, rel=1e-9)
    assert est.vc.h - h_now > 0.01


# ------------------------------------------------------------------ in-flight alignment and re-initialisation
def test_a_restart_in_flight_navigates_within_5s_of_gps_and_baro():
    """The service restarted while the vehicle flies (climbing, oscillating): no still window ever comes;
    the old estimator waited align_timeout_s (60 s)."""
    def a_up(t: float) -> float:
        return 1.5 * math.sin(2 * math.pi * t / 4.0)

    est = Estimator(NavConfig(mode="sinh"))
    ts, err, sols = _run(est, _samples(30.0, a_up=a_up, accel_noise=0.3,
                                       gps=lambda t, h, v: _gps_ok(t, h, v) if t >= 3.0 else None))
    assert est.counters["align_inflight"] == 1 and est.aligned_by == "in flight"
    assert ts[0] - 3.0 < 5.0
    assert sols[0].alt_std_m >= NavConfig().inflight_alt_sigma_m - 1e-9  # a large 1σ to start with
    assert np.max(np.abs(err[ts > ts[0] + 10.0])) < 1.0


def test_reinitialise_in_flight_from_the_aiding():
    est = _aligned(mode="sinh")
    est.vc.h += 40.0  # a state the service no longer trusts
    assert est.aligned_by == "static"
    assert est.reinitialise("test") is True and est.aligned_by == "reinitialised"
    sol = est.solution()
    assert sol.alt_m == pytest.approx(100.0, abs=0.2) and sol.degraded
    assert sol.alt_std_m == pytest.approx(NavConfig().inflight_alt_sigma_m, rel=0.01)
    _, err, _ = _run(est, _samples(10.0, t0=20.01))
    assert abs(err[-1]) < 0.3
    # without any aiding the estimator goes back to alignment rather than invent a state
    lonely = _aligned(mode="sinh")
    _run(lonely, _samples(6.0, t0=20.01, baro=lambda t, h: None, gps=lambda t, h, v: None))
    assert lonely.reinitialise() is False and lonely.phase == "align"
