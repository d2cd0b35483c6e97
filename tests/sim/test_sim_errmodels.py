"""sim.errmodels: seeded statistics match the configured values, with tolerances from the sample size."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.errmodels import (
    AxisErrorModel,
    BaroErrorModel,
    BaroErrors,
    GpsErrorModel,
    GpsErrors,
    ImuErrorModel,
    ImuErrors,
)


def _std_tol(sigma: float, n: int, k: float = 5.0) -> float:
    """k standard errors of a sample standard deviation (normal data)."""
    return k * sigma / math.sqrt(2.0 * n)


def test_table1_defaults() -> None:
    imu, baro, gps = ImuErrors(), BaroErrors(), GpsErrors()
    assert (imu.accel_noise_mps2, imu.accel_bias_mps2) == (0.05, 1e-4)
    assert (baro.noise_m, baro.bias_m, baro.bias_tau_s, baro.scale_std) == (1.0, 0.05, 300.0, 0.0)
    assert (gps.alt_noise_m, gps.alt_bias_m, gps.vel_noise_mps, gps.vel_bias_mps) == (0.05, 1e-4, 1e-3, 1e-5)


def test_white_noise_and_bias_across_runs() -> None:
    runs, n = 4000, 50
    m = AxisErrorModel(np.random.default_rng(1), noise_std=0.05, bias_std=0.01, scale_std=0.002, shape=(runs,))
    truth = np.full((n, runs), 10.0)
    out = m.apply(truth, 0.01)
    err = out - truth
    bias_hat = err.mean(axis=0)  # per run: bias + scale * 10 + noise mean
    expected_sd = math.sqrt(0.01**2 + (0.002 * 10.0) ** 2 + 0.05**2 / n)
    assert abs(bias_hat.std() - expected_sd) < _std_tol(expected_sd, runs)
    noise = err - err.mean(axis=0)
    sd = noise.std() * math.sqrt(n / (n - 1))
    assert abs(sd - 0.05) < _std_tol(0.05, runs * (n - 1))


def test_random_walk_grows_with_time() -> None:
    runs, n, dt = 3000, 400, 0.5
    m = AxisErrorModel(np.random.default_rng(2), bias_walk_per_rts=0.01, shape=(runs,))
    m.apply(np.zeros((n, runs)), dt)
    # the first sample sees the initial (zero) bias, then n - 1 steps of dt
    expected = 0.01 * math.sqrt((n - 1) * dt)
    assert abs(m.bias.std() - expected) < _std_tol(expected, runs)


def test_single_sample_and_series_shapes() -> None:
    m = AxisErrorModel(np.random.default_rng(3), noise_std=1.0, shape=(3,))
    assert m.apply(np.zeros(3), 0.01).shape == (3,)
    assert m.apply(np.zeros((7, 3)), 0.01).shape == (7, 3)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        m.apply(np.zeros(4), 0.01)


def test_imu_model_noise_per_axis() -> None:
    imu = ImuErrorModel(ImuErrors(accel_noise_mps2=0.05, gyro_noise_radps=1e-3), np.random.default_rng(4))
    n = 20000
    a, g = imu.apply(np.zeros((n, 3)), np.zeros((n, 3)), 0.01)
    np.testing.assert_allclose(a.std(axis=0), 0.05, atol=_std_tol(0.05, n))
    np.testing.assert_allclose(g.std(axis=0), 1e-3, atol=_std_tol(1e-3, n))


def test_baro_gauss_markov_is_stationary_with_the_right_correlation() -> None:
    errors = BaroErrors(noise_m=0.0, bias_m=0.05, bias_tau_s=30.0, scale_std=0.0)
    runs, n, dt = 2000, 200, 1.0
    m = BaroErrorModel(errors, np.random.default_rng(5), shape=(runs,))
    bias = m.apply(np.zeros((n, runs)), dt)
    # stationary: the same variance at the first sample and the last
    for k in (0, n - 1):
        assert abs(bias[k].std() - 0.05) < _std_tol(0.05, runs)
    # lag-1 correlation p = exp(-T / tau)
    p = math.exp(-dt / 30.0)
    r = np.mean(bias[1:] * bias[:-1]) / np.mean(bias[:-1] ** 2)
    assert abs(r - p) < 5.0 * math.sqrt((1 - p * p) / (runs * n / 30.0))


def test_baro_white_noise_and_scale_factor() -> None:
    errors = BaroErrors(noise_m=1.0, bias_m=0.0, bias_tau_s=300.0, scale_std=1e-3)
    runs, n = 3000, 40
    m = BaroErrorModel(errors, np.random.default_rng(6), shape=(runs,))
    h = np.full((n, runs), 1000.0)
    err = m.apply(h, 0.1) - h
    per_run = err.mean(axis=0)
    expected = math.sqrt((1e-3 * 1000.0) ** 2 + 1.0 / n)
    assert abs(per_run.std() - expected) < _std_tol(expected, runs)
    resid = (err - per_run).std() * math.sqrt(n / (n - 1))
    assert abs(resid - 1.0) < _std_tol(1.0, runs * (n - 1))


def test_gps_model_statistics() -> None:
    e = GpsErrors(alt_noise_m=0.05, alt_bias_m=0.0, vel_noise_mps=1e-3, vel_bias_mps=0.0, horiz_noise_m=0.5,
                  horiz_bias_m=0.0)
    m = GpsErrorModel(e, np.random.default_rng(7))
    n = 10000
    assert abs(m.alt.apply(np.zeros(n), 0.1).std() - 0.05) < _std_tol(0.05, n)
    assert abs(m.vz.apply(np.zeros(n), 0.1).std() - 1e-3) < _std_tol(1e-3, n)
    np.testing.assert_allclose(m.horiz.apply(np.zeros((n, 2)), 0.1).std(axis=0), 0.5, atol=_std_tol(0.5, n))


def test_same_seed_same_draws() -> None:
    a = BaroErrorModel(BaroErrors(), np.random.default_rng(9)).apply(np.zeros(100), 0.1)
    b = BaroErrorModel(BaroErrors(), np.random.default_rng(9)).apply(np.zeros(100), 0.1)
    np.testing.assert_array_equal(a, b)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match=r"BaroErrors\.bias_tau_s"):
        BaroErrors(bias_tau_s=0.0)
    with pytest.raises(ValueError, match=r"ImuErrors\.accel_noise_mps2"):
        ImuErrors(accel_noise_mps2=-1.0)


def test_baro_model_one_float_at_a_time_equals_the_array_path() -> None:
    """The simulated MS5611 converts one altitude at a time as a plain float: that path must draw the
    same numbers as a one-element array, so a seeded simulation is the same either way."""
    errors = BaroErrors(bias_m=2.0, bias_tau_s=30.0, noise_m=0.4, scale_std=0.01)
    scalar = BaroErrorModel(errors, np.random.default_rng(11))
    array = BaroErrorModel(errors, np.random.default_rng(11))
    for k, dt in enumerate([0.0, 0.02, 0.02, 0.5, 0.0, 0.02]):
        h = 100.0 + 3.0 * k
        a = scalar.apply(h, dt)
        b = array.apply(np.array(h), dt)
        assert float(a) == float(b)
        assert float(scalar.bias_m) == float(array.bias_m)
