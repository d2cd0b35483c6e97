"""hilnav.nav.design: gains designed from the noise model: closed forms, oracle, stability, round trips."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilnav.configload import dumps_toml, from_mapping, read_toml
from hilnav.nav.config import NavConfig
from hilnav.nav.design import (
    describe,
    design_gains,
    designed_nav,
    discretize,
    expm,
    gains_from_kalman,
    loop_steady_state,
    nav_gain_table,
    steady_state_kalman,
)
from hilnav.nav.gains import PAPER_SIM, Gains, check_stability, kf_gains, routh_hurwitz
from hilnav.nav.gravity import C0_PER_S2
from hilnav.nav.noise import NoiseModel


def table1(**changes: float) -> NoiseModel:
    """Table 1's noise model (the paper preset's noise keys; the [nav] defaults are a real board's)."""
    from hilnav.presets import PAPER

    return dataclasses.replace(NoiseModel.from_nav(PAPER.apply()), **changes)


# ------------------------------------------------------------------ linear algebra
def test_expm_and_van_loan_against_closed_forms() -> None:
    dt = 0.1
    f = np.array([[0.0, 1.0], [0.0, 0.0]])
    phi, q = discretize(f, np.diag([0.0, 2.0]), dt)
    # white acceleration of PSD q: Q = q [[T³/3, T²/2], [T²/2, T]]
    np.testing.assert_allclose(phi, [[1.0, dt], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(q, 2.0 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), rtol=1e-12)
    rot = np.array([[0.0, -3.0], [3.0, 0.0]])
    np.testing.assert_allclose(expm(rot), [[math.cos(3), -math.sin(3)], [math.sin(3), math.cos(3)]], atol=1e-12)


def test_riccati_matches_scipy_oracle() -> None:
    scipy_linalg = pytest.importorskip("scipy.linalg")
    for noise in (NoiseModel(), NoiseModel(accel_noise_mps2=0.2, baro_noise_m=0.3, accel_bias_rw_mps2_sqrt_s=1e-3)):
        dt = 0.1
        f = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
        qc = np.diag([0.0, noise.accel_noise_mps2**2 / noise.accel_rate_hz, noise.accel_bias_rw_mps2_sqrt_s**2])
        phi, q = discretize(f, qc, dt)
        h = np.array([[1.0, 0.0, 0.0]])
        r = np.array([[noise.baro_noise_m**2]])
        sol = steady_state_kalman(phi, q, h, r)
        ref = scipy_linalg.solve_discrete_are(phi.T, h.T, q, r)
        np.testing.assert_allclose(sol.p_prior, ref, rtol=1e-8, atol=1e-18)
        # and it is a fixed point of the Riccati recursion it doubles
        s = h @ ref @ h.T + r
        nxt = phi @ (ref - ref @ h.T @ np.linalg.inv(s) @ h @ ref) @ phi.T + q
        np.testing.assert_allclose(nxt, ref, rtol=1e-8, atol=1e-18)


def test_doubling_equals_plain_riccati_iteration() -> None:
    phi = np.array([[1.0, 0.5], [0.0, 1.0]])
    q = np.array([[0.01, 0.02], [0.02, 0.05]])
    h = np.array([[1.0, 0.0]])
    r = np.array([[0.3]])
    p = np.zeros((2, 2))
    for _ in range(2000):
        s = h @ p @ h.T + r
        p = phi @ (p - p @ h.T @ np.linalg.inv(s) @ h @ p) @ phi.T + q
    np.testing.assert_allclose(steady_state_kalman(phi, q, h, r).p_prior, p, rtol=1e-10)


def test_unobservable_model_is_refused() -> None:
    phi = np.diag([1.0, 1.05])  # the second state diverges and the measurement never sees it
    with pytest.raises(ValueError, match="did not converge"):
        steady_state_kalman(phi, np.eye(2) * 0.1, np.array([[1.0, 0.0]]), np.array([[1.0]]))


# ------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("lam", [0.01, 0.3, 1.0, 5.0])
def test_alpha_beta_tracker_gains_from_the_tracking_index(lam: float) -> None:
    """Kalata's closed form: the steady-state gains [α, β/T] of the discrete white-noise-acceleration
    model with tracking index λ = σ_w T² / σ_v."""
    dt, sigma_v = 0.1, 1.0
    sigma_w = lam * sigma_v / dt**2
    phi = np.array([[1.0, dt], [0.0, 1.0]])
    g = np.array([[dt**2 / 2], [dt]])
    q = sigma_w**2 * (g @ g.T)
    sol = steady_state_kalman(phi, q, np.array([[1.0, 0.0]]), np.array([[sigma_v**2]]))
    root = math.sqrt(lam**2 + 8 * lam)
    alpha = -(lam**2 + 8 * lam - (lam + 4) * root) / 8
    beta = (lam**2 + 4 * lam - lam * root) / 4
    np.testing.assert_allclose(sol.gain[:, 0], [alpha, beta / dt], rtol=1e-9)


@pytest.mark.parametrize("rate_hz, rtol", [(10.0, 3e-3), (100.0, 3e-4)])
def test_third_order_limit_is_a_butterworth_pattern(rate_hz: float, rtol: float) -> None:
    """Bias random walk only (white jerk), baro white: the continuous steady-state filter has the
    third-order Butterworth poles of radius ω = (q_b / r)^(1/6), i.e. s³ + 2ω s² + 2ω² s + ω³, so
    C1 = 2ω, C2 - c0 = 2ω², C3 = ω³; the discrete design tends to it as ωT → 0."""
    omega = 0.02
    dt = 1.0 / rate_hz
    r_cont = 1.0 * dt  # σ_v = 1 m per sample: PSD σ_v² T
    rw = math.sqrt(omega**6 * r_cont)
    d = design_gains(table1(accel_noise_mps2=0.0, accel_bias_rw_mps2_sqrt_s=rw, baro_bias_sigma_m=0.0),
                     baro_rate_hz=rate_hz)
    g = d.gains
    np.testing.assert_allclose([g.c1, g.c2 - C0_PER_S2, g.c3], [2 * omega, 2 * omega**2, omega**3], rtol=rtol)
    expected = np.array([-omega, omega * complex(-0.5, math.sqrt(3) / 2), omega * complex(-0.5, -math.sqrt(3) / 2)])
    for p in expected:  # the discrete filter's own poles are on the pattern
        assert np.min(np.abs(d.filter_poles - p)) < 1e-6 * omega


# ------------------------------------------------------------------ the design itself
def test_table1_design_is_stable_and_beats_the_paper_gains() -> None:
    d = design_gains(table1())
    assert d.stable
    check_stability(d.gains)
    assert all(p.real < 0 for p in d.poles)
    for law in ("tanh", "sinh"):
        assert d.kf[law] == kf_gains(d.gains, law, 2.0)
        check_stability(d.kf[law])
    # the loop with designed gains, under the same noise, is far better than the paper's set
    assert d.performance.alt_std_m < 0.5 * d.paper_performance.alt_std_m
    assert d.paper_performance == loop_steady_state(PAPER_SIM, table1())
    # the folded baro bias is a small addition for Table 1 (its power sits far below the bandwidth)
    assert 1.0 < d.model.baro_var_eff_m2 < 1.01


def test_kalman_to_loop_conversion_keeps_the_poles() -> None:
    d = design_gains(table1())
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(d.filter_poles), rtol=0.02)
    k = d.kalman_gain
    g = gains_from_kalman(k, 0.1)
    assert g == d.gains
    assert g.c2 == pytest.approx(k[1] / 0.1 + C0_PER_S2)
    assert g.c3 > 0 > k[2]  # the bias is subtracted: C3 = -K_b / T


def test_designed_gains_minimise_the_outage_variance() -> None:
    """With the baro bias off, the design model is the loop's whole error model: the steady-state
    Kalman gains give the least altitude variance, and its P matches the loop's own Lyapunov solution."""
    noise = table1(baro_bias_sigma_m=0.0, accel_bias_rw_mps2_sqrt_s=1e-4)
    d = design_gains(noise)
    best = loop_steady_state(d.gains, noise).alt_std_m
    assert best == pytest.approx(d.filter_std[0], rel=0.01)
    g = d.gains
    for i in range(3):
        for factor in (0.8, 1.25):
            c = [g.c1, g.c2, g.c3]
            c[i] *= factor
            other = loop_steady_state(Gains(*c), noise).alt_std_m
            assert other > best * 1.0005, (i, factor, other, best)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    accel=st.floats(1e-3, 1.0), rate=st.sampled_from([50.0, 100.0, 200.0, 1000.0]),
    rw=st.floats(1e-7, 1e-2), baro=st.floats(0.05, 5.0), bsig=st.floats(0.0, 2.0),
    btau=st.floats(10.0, 3000.0), baro_rate=st.sampled_from([5.0, 10.0, 25.0, 50.0]),
)
def test_designed_loop_is_always_stable(accel, rate, rw, baro, bsig, btau, baro_rate) -> None:
    noise = NoiseModel(accel_noise_mps2=accel, accel_rate_hz=rate, accel_bias_rw_mps2_sqrt_s=rw,
                       baro_noise_m=baro, baro_bias_sigma_m=bsig, baro_bias_tau_s=btau)
    d = design_gains(noise, baro_rate_hz=baro_rate)
    assert d.stable, describe(d)
    assert np.all(d.poles.real < 0)
    assert np.all(np.abs(np.exp(d.filter_poles / baro_rate)) < 1.0)
    # The outage sets follow the paper's Dmax rule, which scales C1 and C2 but keeps C3: for sinh (gains
    # shrink) that can break C1 (C2 - c0) > C3 — a real property of the rule (SPEC §5). The verdict must
    # then be reported, and a service config asking for that law refused by name.
    for law in ("tanh", "sinh"):
        kf = d.kf[law]
        assert [ok for _, ok in d.kf_stability[law]] == [ok for _, ok in routh_hurwitz(kf)]
        if not all(ok for _, ok in d.kf_stability[law]):
            with pytest.raises(ValueError, match="Routh"):
                designed_nav(NavConfig(mode=law, accel_noise_mps2=accel, accel_rate_hz=rate,  # type: ignore[arg-type]
                                       accel_bias_rw_mps2_sqrt_s=rw, baro_noise_m=baro, baro_bias_sigma_m=bsig,
                                       baro_bias_tau_s=btau), baro_rate)


def test_random_constant_bias_gets_a_floor_and_zero_bias_model_is_refused() -> None:
    d = design_gains(NoiseModel(accel_bias_rw_mps2_sqrt_s=0.0, accel_bias_sigma_mps2=1e-4))
    assert d.model.bias_floor_used and d.stable
    assert d.model.bias_psd_m2ps5 == pytest.approx(1e-8 / 600.0)
    with pytest.raises(ValueError, match="accel_bias_rw_mps2_sqrt_s and accel_bias_sigma_mps2"):
        design_gains(NoiseModel(accel_bias_rw_mps2_sqrt_s=0.0, accel_bias_sigma_mps2=0.0))
    with pytest.raises(ValueError, match="dmax_m"):
        design_gains(NoiseModel(), dmax_m=0.0)


def test_a_wandering_baro_bias_slows_the_loop() -> None:
    quiet = design_gains(NoiseModel(baro_bias_sigma_m=0.0))
    wandering = design_gains(NoiseModel(baro_bias_sigma_m=1.0, baro_bias_tau_s=20.0))
    assert wandering.model.baro_var_eff_m2 > 2.0 * quiet.model.baro_var_eff_m2
    assert wandering.gains.c1 < quiet.gains.c1


# ------------------------------------------------------------------ use: config, text, JSON
@pytest.mark.parametrize("mode", ["constant", "tanh", "sinh", "kalman"])
def test_designed_nav_config_round_trips(mode: str, tmp_path) -> None:
    cfg = designed_nav(NavConfig(mode=mode))
    d = design_gains(NoiseModel.from_nav(cfg))
    assert cfg.gains == d.gains
    if mode in ("tanh", "sinh"):
        assert cfg.kf_gains == d.kf[mode]
    path = tmp_path / "nav.toml"
    path.write_text(dumps_toml({"nav": {"mode": mode, **nav_gain_table(d, cfg.law), **d.noise.nav_table()}}),
                    encoding="utf-8")
    back = from_mapping(NavConfig, read_toml(path)["nav"], str(path), "nav")
    assert back.gains == cfg.gains and back.kf_gains == cfg.kf_gains and back.mode == mode
