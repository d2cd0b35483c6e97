"""The study's random errors: their statistics match the configured values, and the streams are per run.

Bounds are those of the estimators' own sampling distributions (about 4-5 σ of the estimate), so a
seeded test fails only if the model is wrong, not by bad luck.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.study.draws import RunDraws
from hilnav.study.errors import SensorErrors
from sim.errmodels import BaroErrors, GpsErrors, ImuErrors


def _rel_std_tol(n: int) -> float:
    # the sample standard deviation of n normal values has relative sd ≈ 1/sqrt(2n); allow 5 of them
    return 5.0 / math.sqrt(2 * n)


def test_accelerometer_noise_and_bias():
    errors = SensorErrors(imu=ImuErrors(accel_noise_mps2=0.05, accel_bias_mps2=0.02))
    d = RunDraws(errors, seed=11, runs=400)
    truth = np.full(500, 9.8)
    meas = d.accel(truth, 0.01)
    assert meas.shape == (400, 500)
    err = meas - truth
    bias = err.mean(axis=1)  # per-run constant + noise/sqrt(500)
    noise = err - bias[:, None]
    assert noise.std(ddof=1) == pytest.approx(0.05, rel=_rel_std_tol(noise.size))
    # bias across runs: var = σb² + σn²/500
    expected = math.sqrt(0.02**2 + 0.05**2 / 500)
    assert bias.std(ddof=1) == pytest.approx(expected, rel=_rel_std_tol(400))
    assert d.accel_bias_mps2 == pytest.approx(bias, abs=5 * 0.05 / math.sqrt(500))


def test_baro_white_noise_gauss_markov_bias_and_scale():
    tau_s, sigma_b = 30.0, 0.5
    errors = SensorErrors(baro=BaroErrors(noise_m=0.0, bias_m=sigma_b, bias_tau_s=tau_s, scale_std=0.0))
    runs, n, dt = 300, 600, 1.0
    d = RunDraws(errors, seed=3, runs=runs)
    truth = np.full(n, 500.0)
    bias = d.baro(truth[: n // 2], dt) - 500.0
    bias = np.hstack([bias, d.baro(truth[n // 2:], dt) - 500.0])  # in two blocks: the state carries on
    # stationary from the first sample: σ at the start and at the end
    assert bias[:, 0].std(ddof=1) == pytest.approx(sigma_b, rel=_rel_std_tol(runs))
    assert bias[:, -1].std(ddof=1) == pytest.approx(sigma_b, rel=_rel_std_tol(runs))
    # first-order Gauss–Markov: correlation exp(-lag/τ) at lag τ
    lag = int(tau_s / dt)
    rho = np.mean(bias[:, :-lag] * bias[:, lag:]) / np.mean(bias * bias)
    assert rho == pytest.approx(math.exp(-1.0), abs=0.05)
    # white noise alone: σ per sample and no correlation between samples
    d2 = RunDraws(SensorErrors(baro=BaroErrors(noise_m=1.0, bias_m=0.0)), seed=4, runs=runs)
    white = d2.baro(truth, dt) - 500.0
    assert white.std(ddof=1) == pytest.approx(1.0, rel=_rel_std_tol(white.size))
    assert abs(np.mean(white[:, 1:] * white[:, :-1])) < 5 / math.sqrt(white.size)
    # scale factor: the error grows with the altitude, S·h
    d3 = RunDraws(SensorErrors(baro=BaroErrors(noise_m=0.0, bias_m=0.0, scale_std=1e-3)), seed=5, runs=runs)
    scaled = d3.baro(np.array([100.0, 1000.0]), dt) - np.array([100.0, 1000.0])
    assert scaled[:, 1] == pytest.approx(10.0 * scaled[:, 0])
    assert (scaled[:, 1] / 1000.0).std(ddof=1) == pytest.approx(1e-3, rel=_rel_std_tol(runs))


def test_gps_altitude_and_velocity_noise_and_bias():
    errors = SensorErrors(gps=GpsErrors(alt_noise_m=0.05, alt_bias_m=0.3, vel_noise_mps=0.01, vel_bias_mps=0.2))
    runs, n = 400, 300
    d = RunDraws(errors, seed=8, runs=runs)
    alt, vz = d.gps(np.full(n, 100.0), np.full(n, -5.0), 0.1)
    for err, noise, bias in ((alt - 100.0, 0.05, 0.3), (vz + 5.0, 0.01, 0.2)):
        b = err.mean(axis=1)
        assert (err - b[:, None]).std(ddof=1) == pytest.approx(noise, rel=_rel_std_tol(err.size))
        assert b.std(ddof=1) == pytest.approx(math.sqrt(bias**2 + noise**2 / n), rel=_rel_std_tol(runs))


def test_initial_errors():
    d = RunDraws(SensorErrors(init_alt_sigma_m=2.0, init_vz_sigma_mps=0.3), seed=2, runs=2000)
    assert d.init_alt_err_m.std(ddof=1) == pytest.approx(2.0, rel=_rel_std_tol(2000))
    assert d.init_vz_err_mps.std(ddof=1) == pytest.approx(0.3, rel=_rel_std_tol(2000))
    assert abs(np.corrcoef(d.init_alt_err_m, d.init_vz_err_mps)[0, 1]) < 5 / math.sqrt(2000)


def test_a_run_draws_the_same_whatever_the_number_of_runs():
    small = RunDraws(SensorErrors(), seed=5, runs=3)
    big = RunDraws(SensorErrors(), seed=5, runs=7)
    truth = np.linspace(500.0, 510.0, 50)
    assert np.array_equal(small.accel(truth, 0.01), big.accel(truth, 0.01)[:3])
    assert np.array_equal(small.baro(truth, 0.1), big.baro(truth, 0.1)[:3])
    assert np.array_equal(small.gps(truth, truth * 0, 0.1)[0], big.gps(truth, truth * 0, 0.1)[0][:3])
    assert np.array_equal(small.init_alt_err_m, big.init_alt_err_m[:3])
    other = RunDraws(SensorErrors(), seed=6, runs=3)
    assert not np.array_equal(other.accel(truth, 0.01), RunDraws(SensorErrors(), 5, 3).accel(truth, 0.01))


def test_runs_are_independent():
    d = RunDraws(SensorErrors(), seed=9, runs=2)
    a = d.accel(np.zeros(20000), 0.01)
    assert abs(np.corrcoef(a[0], a[1])[0, 1]) < 5 / math.sqrt(20000)


def test_bad_initial_sigma_is_refused():
    with pytest.raises(ValueError, match=r"errors\.init_alt_sigma_m must be a finite number >= 0"):
        SensorErrors(init_alt_sigma_m=-1.0)


def test_the_runs_draws_are_each_runs_own_model_bit_for_bit():
    """RunDraws steps all runs' error models at once: each run's values are those of its own
    sim.errmodels model applied block by block (walk, scale, Gauss–Markov bias and white noise on)."""
    from hilnav.study.draws import _STREAMS
    from sim.errmodels import AxisErrorModel, BaroErrorModel, GpsErrorModel

    errors = SensorErrors(imu=ImuErrors(accel_noise_mps2=0.05, accel_bias_mps2=0.02, accel_bias_walk_mps2_per_rts=0.01,
                                        accel_scale_std=1e-3),
                          baro=BaroErrors(noise_m=0.5, bias_m=0.3, bias_tau_s=20.0, scale_std=1e-3))
    runs, seed = 5, 21
    d = RunDraws(errors, seed=seed, runs=runs)
    truth = np.linspace(9.0, 10.0, 30)
    alt = np.linspace(100.0, 130.0, 7)
    got = [(d.accel(truth[:13], 0.01), d.baro(alt[:3], 0.1), *d.gps(alt[:3], alt[:3] / 100, 0.1)),
           (d.accel(truth[13:], 0.01), d.baro(alt[3:], 0.1), *d.gps(alt[3:], alt[3:] / 100, 0.1))]
    for i in range(runs):
        rng = [np.random.Generator(np.random.PCG64(s))
               for s in np.random.SeedSequence(seed, spawn_key=(i,)).spawn(len(_STREAMS))]
        imu = errors.imu
        accel = AxisErrorModel(rng[1], noise_std=imu.accel_noise_mps2, bias_std=imu.accel_bias_mps2,
                               bias_walk_per_rts=imu.accel_bias_walk_mps2_per_rts, scale_std=imu.accel_scale_std)
        baro = BaroErrorModel(errors.baro, rng[2])
        gps = GpsErrorModel(errors.gps, rng[3])
        for block, (a, b) in zip(got, ((slice(0, 13), slice(0, 3)), (slice(13, 30), slice(3, 7))), strict=True):
            want = (accel.apply(truth[a], 0.01), baro.apply(alt[b], 0.1), gps.alt.apply(alt[b], 0.1),
                    gps.vz.apply(alt[b] / 100, 0.1))
            for g, w in zip(block, want, strict=True):
                assert g[i].tobytes() == w.tobytes()
