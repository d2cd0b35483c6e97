"""The vertical channel's dynamics and covariance (SPEC §4, §6)."""

import math

import numpy as np
import pytest

from hilnav.nav import NavConfig, VerticalChannel
from hilnav.nav.gravity import GravityModel
from hilnav.presets import PAPER  # the NEES test simulates Table 1's noise


def _still_accel(vc: VerticalChannel, h_true: float) -> float:
    """The upward specific force a perfect accelerometer reads at rest at h_true."""
    return float(vc.grav.g(h_true))


def test_free_channel_diverges_at_the_schuler_like_rate_and_damped_does_not():
    cfg = NavConfig(mode="constant")
    free = VerticalChannel.single(cfg, alt0_m=101.0)  # 1 m initial error, no baro
    damped = VerticalChannel.single(cfg, alt0_m=101.0)
    dt, h_true = 0.1, 100.0
    c0 = free.grav.c0_per_s2
    t_end = 1200.0
    for _k in range(int(t_end / dt)):
        a = _still_accel(free, h_true)
        free.propagate(a, dt)
        damped.propagate(a, dt)
        damped.baro_update(h_true, dt, gps_valid=False)
    # dh'' = c0 dh  →  dh(t) = cosh(sqrt(c0) t) for dh(0) = 1, dv(0) = 0: exp(t/570 s) asymptotically
    expected = math.cosh(math.sqrt(c0) * t_end)
    assert free.h - h_true == pytest.approx(expected, rel=0.01)
    assert 1.0 / math.sqrt(c0) == pytest.approx(570.0, rel=0.01)
    assert abs(damped.h - h_true) < 0.2


def test_constant_accelerometer_bias_is_absorbed_and_baro_bias_passes_through():
    cfg = NavConfig(mode="constant", gain_source="tau", tau_s=20.0)
    vc = VerticalChannel.single(cfg, alt0_m=50.0)
    bias, baro_bias = 0.02, 0.7
    dt = 0.05
    for _ in range(int(1500 / dt)):
        vc.propagate(_still_accel(vc, 50.0) + bias, dt)
        vc.baro_update(50.0 + baro_bias, dt, gps_valid=False)
    assert vc.ab == pytest.approx(bias, rel=1e-3)  # the compensator state took the bias
    assert vc.h - 50.0 == pytest.approx(baro_bias, abs=1e-3)  # a constant baro bias B gives dh → B
    assert abs(vc.v) < 1e-4


def test_adaptive_laws_linearise_to_the_constant_loop_with_the_kf_set():
    sinh = NavConfig(mode="sinh")
    tanh = NavConfig(mode="tanh")
    runs = {}
    for name, cfg in (
        ("sinh", sinh),
        ("tanh", tanh),
        ("lin_sinh", NavConfig(mode="constant", c1=sinh.kf_gains.c1, c2=sinh.kf_gains.c2)),
        ("lin_tanh", NavConfig(mode="constant", c1=tanh.kf_gains.c1, c2=tanh.kf_gains.c2)),
    ):
        vc = VerticalChannel.single(cfg, alt0_m=10.001)  # 1 mm error: f(x) ≈ x
        out = []
        for _k in range(3000):
            vc.propagate(_still_accel(vc, 10.0), 0.1)
            vc.baro_update(10.0, 0.1, gps_valid=False)
            out.append(vc.h - 10.0)
        runs[name] = np.array(out)
    assert np.allclose(runs["sinh"], runs["lin_sinh"], atol=2e-8)
    assert np.allclose(runs["tanh"], runs["lin_tanh"], atol=2e-8)
    assert not np.allclose(runs["sinh"], runs["tanh"], atol=2e-8)


def test_gps_valid_uses_the_gps_set_and_outage_the_kf_set():
    cfg = NavConfig(mode="tanh")
    vc = VerticalChannel.single(cfg, alt0_m=3.0)
    vc.propagate(_still_accel(vc, 0.0), 0.1)
    vc.baro_update(0.0, 0.1, gps_valid=True)
    assert vc.c1_eff == pytest.approx(cfg.gains.c1)
    vc.baro_update(0.0, 0.1, gps_valid=False)
    x = vc.baro_innov_m
    assert vc.c1_eff == pytest.approx(cfg.kf_gains.c1 * math.tanh(x) / x)


def test_joseph_expanded_equals_matrix_joseph():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 4))
    P = a @ a.T + 4 * np.eye(4)
    vc = VerticalChannel.single(NavConfig())
    vc.P = [P[0, 0], P[0, 1], P[0, 2], P[0, 3], P[1, 1], P[1, 2], P[1, 3], P[2, 2], P[2, 3], P[3, 3]]
    H = np.array([1.0, 0.0, 0.0, -1.0])
    R = 0.7
    K = rng.normal(size=4) * 0.1  # an arbitrary (non-optimal) gain
    c = P @ H
    s = H @ P @ H + R
    vc._joseph(*K, tuple(c), s)
    ikh = np.eye(4) - np.outer(K, H)
    expected = ikh @ P @ ikh.T + R * np.outer(K, K)
    assert np.allclose(vc.covariance(), expected, rtol=1e-12, atol=1e-12)


def test_covariance_stays_symmetric_positive_definite_over_a_long_run():
    rng = np.random.default_rng(7)
    for mode in ("constant", "tanh", "sinh", "kalman"):
        vc = VerticalChannel.single(NavConfig(mode=mode), alt0_m=100.0)
        h = 100.0
        for k in range(36000):  # one hour at 10 Hz, with 10-minute outages
            vc.propagate(_still_accel(vc, h) + rng.normal(0, 0.05 / math.sqrt(10)), 0.1)  # Table 1 PSD
            gps = (k // 3000) % 2 == 0
            vc.baro_update(h + rng.normal(0, 1.0), 0.1, gps_valid=gps)
            if gps:
                vc.gps_update(h + rng.normal(0, 0.05), rng.normal(0, 1e-3))
            if k % 1000 == 0:
                P = vc.covariance()
                assert np.allclose(P, P.T)
                assert np.linalg.eigvalsh(P).min() > 0, (mode, k)
        assert abs(vc.h - h) < 5.0


def test_batch_equals_single_for_each_mode():
    rng = np.random.default_rng(11)
    cfgs = [NavConfig(mode=m) for m in ("constant", "tanh", "sinh", "kalman")]
    n = len(cfgs)
    alt0 = np.array([101.0, 99.0, 102.5, 100.3])
    batch = VerticalChannel.batch(cfgs, alt0, np.zeros(n))
    singles = [VerticalChannel.single(c, a) for c, a in zip(cfgs, alt0)]
    g = GravityModel.at(45.0)
    for k in range(4000):
        a = g.g(100.0) + rng.normal(0, 0.05, n)
        batch.propagate(a, 0.01)
        for i, s in enumerate(singles):
            s.propagate(a[i], 0.01)
        if k % 10 == 9:
            gps = not 1500 < k < 3000
            hb = 100.0 + rng.normal(0, 1.0, n)
            hb[k % n] += 15.0 if k % 170 == 9 else 0.0  # an occasional gated outlier
            batch.baro_update(hb, 0.1, gps)
            for i, s in enumerate(singles):
                s.baro_update(hb[i], 0.1, gps)
            if gps:
                hg = 100.0 + rng.normal(0, 0.05, n)
                vg = rng.normal(0, 1e-3, n)
                batch.gps_update(hg, vg)
                for i, s in enumerate(singles):
                    s.gps_update(hg[i], vg[i])
    for i, s in enumerate(singles):
        assert batch.h[i] == pytest.approx(s.h, abs=1e-9)
        assert batch.v[i] == pytest.approx(s.v, abs=1e-12)
        assert np.allclose(batch.covariance()[i], s.covariance(), rtol=1e-9, atol=1e-15)
        for key in s.counts:
            assert batch.counts[key][i] == s.counts[key], key
    assert sum(s.counts["baro_rejected"] for s in singles) > 0


def test_baro_gate_rejects_outliers_and_reacquires_after_timeout():
    cfg = NavConfig(mode="sinh", gate_reset_s=5.0)
    vc = VerticalChannel.single(cfg, alt0_m=0.0)
    for _ in range(20):
        vc.propagate(_still_accel(vc, 0.0), 0.1)
        vc.baro_update(0.0, 0.1, gps_valid=False)
    h_before = vc.h
    vc.propagate(_still_accel(vc, 0.0), 0.1)
    vc.baro_update(50.0, 0.1, gps_valid=False)  # a spike: rejected
    assert vc.counts["baro_rejected"] == 1
    assert vc.h == pytest.approx(h_before, abs=1e-3)
    # the baro really moved by 30 m (a datum jump): after gate_reset_s the gate re-acquires
    for _ in range(80):
        vc.propagate(_still_accel(vc, 0.0), 0.1)
        vc.baro_update(30.0, 0.1, gps_valid=False)
    assert vc.counts["gate_resets"] == 1
    assert vc.h == pytest.approx(30.0, abs=0.5)


def test_nees_consistency_with_table1_noise():
    """Seeded consistency: normalised estimation errors of altitude and velocity inside the 95 %
    chi-square band of the mean over runs, at most times (SPEC §6 [A]: the streamed 1σ is honest)."""
    rng = np.random.default_rng(2014)
    n = 100
    out = {}
    for mode in ("constant", "sinh", "kalman"):
        vc = VerticalChannel.batch([PAPER.apply().with_(mode=mode)] * n, 500.0 + rng.normal(0, 1.0, n),
                                   rng.normal(0, 0.1, n))
        g = GravityModel.at(45.0)
        acc_bias = rng.normal(0, 1e-3, n)
        baro_b = rng.normal(0, 0.05, n)
        p = math.exp(-0.1 / 300.0)
        h = 500.0
        nees_h, nees_v = [], []
        for k in range(3000):  # 300 s at 10 Hz IMU steps of 0.1 s
            vc.propagate(g.g(h) + acc_bias + rng.normal(0, 0.05 / math.sqrt(10), n), 0.1)
            baro_b = p * baro_b + 0.05 * math.sqrt(1 - p * p) * rng.normal(size=n)
            gps = not 1200 <= k < 1800
            vc.baro_update(h + baro_b + rng.normal(0, 1.0, n), 0.1, gps)
            if gps:  # GPS velocity noise at the filter's floor (SPEC §7 [A]), so that P is not conservative
                vc.gps_update(h + rng.normal(0, 0.05, n), rng.normal(0, 0.05, n))
            if k >= 200 and k % 10 == 0:
                nees_h.append(np.mean((vc.h - h) ** 2 / vc.P[0]))
                nees_v.append(np.mean(vc.v**2 / vc.P[4]))
        out[mode] = (np.array(nees_h), np.array(nees_v))
    lo, hi = 0.74, 1.30  # 95 % band of chi2(100)/100
    for mode, (nh, nv) in out.items():
        # consecutive samples are correlated, so ask for most times inside the band and a mean near 1
        assert np.mean((nh > lo) & (nh < hi)) > 0.75, (mode, nh.mean())
        assert np.mean((nv > lo) & (nv < hi)) > 0.75, (mode, nv.mean())
        assert 0.8 < nh.mean() < 1.25 and 0.8 < nv.mean() < 1.25, (mode, nh.mean(), nv.mean())


def test_the_covariance_propagation_keeps_its_coefficients_per_interval_and_follows_c0_and_qab():
    """_propagate_cov keeps Φ's entries and Q's terms per interval: a kept set must give the floats a fresh
    one gives, and a new q_ab (the bias walk's adaptation) or latitude (c0) must be taken at once."""
    import copy

    cfg = NavConfig()
    kept = VerticalChannel.single(cfg, 100.0)

    def step(vc: VerticalChannel) -> None:
        vc.t_s = vc.t_cov_s + 0.25  # exact in binary: every interval is the same key
        vc._propagate_cov()

    def fresh_step(vc: VerticalChannel) -> None:
        vc._phi_cache.clear()
        step(vc)

    for _ in range(20):
        fresh = copy.deepcopy(kept)
        step(kept)
        fresh_step(fresh)
        assert kept.P == fresh.P
    assert list(kept._phi_cache) == [0.25]
    for change in ("qab", "lat"):
        stale = copy.deepcopy(kept)
        if change == "qab":
            kept.qab = kept.qab * 4.0
        else:
            kept.set_latitude(10.0)
        fresh = copy.deepcopy(kept)
        step(kept)
        step(stale)
        fresh_step(fresh)
        assert kept.P == fresh.P and kept.P != stale.P, change
