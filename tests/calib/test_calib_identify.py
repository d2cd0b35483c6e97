"""Noise identification (hilnav.calib.allan, hilnav.calib.identify, ``hilnav calibrate``).

Ground truth: the simulator's sensor error models (sim.errmodels) on the simulator's static truth,
with their configured values; identification must recover them within its confidence intervals.
The tests use 99 % intervals so that each check's false-alarm rate is 1 % by construction; the
seeds are fixed, so the outcome is deterministic.
"""

from __future__ import annotations

import json
import math

import allantools
import numpy as np
import pytest

from hilnav.calib.allan import (
    BIAS_INSTABILITY_FACTOR,
    Interval,
    Readout,
    allan_deviation,
    bias_instability_readout,
    fit_terms,
    gauss_markov,
    gm_allan_variance,
    rate_random_walk_readout,
    white_noise_readout,
)
from hilnav.calib.identify import identify_baro, identify_gps, identify_imu, identify_static
from hilnav.cmd.calibrate import capture_sim_static
from hilnav.configload import from_mapping
from hilnav.nav.config import NavConfig
from hilnav.nav.noise import NoiseModel
from hilnav.samples import BaroSample, ImuSample
from sim.errmodels import BaroErrorModel, BaroErrors, GpsErrorModel, GpsErrors, ImuErrorModel, ImuErrors
from sim.world import TruthWorld
from tests.importgraph import imports, is_in, modules, top

CONF = 0.99


def inside(truth: float, iv: Interval | Readout) -> bool:
    return iv.lo <= truth <= iv.hi


# ------------------------------------------------------------------ the Allan tools
def test_allan_curve_is_allantools_oadev_with_chi_square_intervals() -> None:
    rng = np.random.default_rng(11)
    x = rng.normal(0.0, 0.3, 20000)
    c = allan_deviation(x, 50.0, confidence=CONF)
    _taus, adev, _, _ = allantools.oadev(x, rate=50.0, data_type="freq", taus=c.taus_s)
    np.testing.assert_allclose(c.adev, adev, rtol=1e-12)
    assert np.all(c.adev_lo < c.adev) and np.all(c.adev < c.adev_hi)
    # white noise: AVAR(τ₀) = σ², and N = σ / √f inside its interval; no floor, no random walk
    w = white_noise_readout(c, "u")
    assert w.resolved and inside(0.3 / math.sqrt(50.0), w)
    assert not bias_instability_readout(c, "u").resolved
    assert not rate_random_walk_readout(c, "u").resolved


def test_readouts_of_a_random_walk_and_a_flicker_floor() -> None:
    rng = np.random.default_rng(3)
    rate, n = 100.0, 200_000
    k = 2e-3
    x = rng.normal(0.0, 0.01, n) + np.cumsum(rng.normal(0.0, k / math.sqrt(rate), n))
    c = allan_deviation(x, rate, confidence=CONF)
    kr = rate_random_walk_readout(c, "u")
    assert kr.resolved and inside(k, kr)
    b = bias_instability_readout(c, "u")
    assert b.resolved  # the curve's minimum is flat
    assert b.value == pytest.approx(float(np.min(c.adev)) / BIAS_INSTABILITY_FACTOR)
    fit = fit_terms(c, ("white", "flicker", "rrw"))
    assert fit.rrw == pytest.approx(k, rel=0.25)
    assert fit.white_sigma == pytest.approx(0.01, rel=0.02)


def test_gauss_markov_generator_and_allan_variance_closed_form() -> None:
    rng = np.random.default_rng(5)
    dt, sigma, tau = 0.1, 0.5, 20.0
    x = gauss_markov(rng, 400_000, dt, sigma, tau)
    assert np.std(x) == pytest.approx(sigma, rel=0.05)
    lag = int(tau / dt)
    assert np.corrcoef(x[:-lag], x[lag:])[0, 1] == pytest.approx(math.exp(-1.0), abs=0.03)
    c = allan_deviation(x, 1.0 / dt, confidence=CONF)
    model = np.sqrt(gm_allan_variance(c.taus_s, sigma, tau, dt))
    ok = (c.adev_lo <= model) & (model <= c.adev_hi)
    assert np.mean(ok) > 0.9, list(zip(c.taus_s, c.adev, model))
    # the discrete form tends to the continuous one once τ spans many samples; at τ = dt it is 3/2 of it
    cont = gm_allan_variance(c.taus_s, sigma, tau)
    disc = gm_allan_variance(c.taus_s, sigma, tau, dt)
    assert disc[0] / cont[0] == pytest.approx(1.5, rel=1e-2)
    assert disc[-1] / cont[-1] == pytest.approx(1.0, rel=1e-3)
    # and it is exact against the autocovariance sum for a few m
    p = math.exp(-dt / tau)
    for m in (1, 2, 3, 7, 40):
        i = np.arange(2 * m)
        w = np.concatenate([-np.ones(m), np.ones(m)]) / m
        exact = 0.5 * w @ (sigma**2 * p ** np.abs(i[:, None] - i[None, :])) @ w
        assert gm_allan_variance(np.array([m * dt]), sigma, tau, dt)[0] == pytest.approx(exact, rel=1e-9)


# ------------------------------------------------------------------ recovery of the simulator's values
def test_imu_identification_recovers_the_simulator() -> None:
    errors = ImuErrors(accel_noise_mps2=0.05, accel_bias_walk_mps2_per_rts=2e-4,
                       gyro_noise_radps=8.7e-4, gyro_bias_walk_radps_per_rts=1e-5)
    rate = 100.0
    t = np.arange(0.0, 1800.0, 1.0 / rate)
    f_b, w_b = TruthWorld("static", seed=2).imu_truth(t)
    acc, gyr = ImuErrorModel(errors, np.random.default_rng(21)).apply(f_b, w_b, 1.0 / rate)
    rep = identify_imu(t, acc, gyr, np.random.default_rng(1), CONF, bootstrap_runs=20)
    assert rep.timing.rate_hz == 100.0
    assert rep.specific_force_mps2 == pytest.approx(9.806, abs=0.01)
    fit = rep.vertical_fit
    assert inside(errors.accel_noise_mps2, fit.white_sigma), fit.white_sigma
    assert fit.rrw.resolved and inside(errors.accel_bias_walk_mps2_per_rts, fit.rrw), fit.rrw
    for ax in rep.accel:
        assert inside(errors.accel_noise_mps2 / math.sqrt(rate), ax.white), (ax.name, ax.white)
    for ax in rep.gyro:
        assert inside(errors.gyro_noise_radps / math.sqrt(rate), ax.white), (ax.name, ax.white)


def test_baro_identification_recovers_the_simulator() -> None:
    errors = BaroErrors(noise_m=1.0, bias_m=0.3, bias_tau_s=300.0)
    rate = 10.0
    n = int(4 * 3600 * rate)
    alt = BaroErrorModel(errors, np.random.default_rng(8)).apply(np.full(n, 500.0), 1.0 / rate)
    rep = identify_baro(np.arange(n) / rate, alt, np.random.default_rng(2), CONF, bootstrap_runs=20)
    e = rep.estimate
    assert e.fit.gm_resolved and e.gm_sigma.resolved
    assert inside(errors.noise_m, e.white_sigma), e.white_sigma
    assert inside(errors.bias_m, e.gm_sigma), e.gm_sigma
    assert inside(errors.bias_tau_s, e.gm_tau_s), e.gm_tau_s
    # the autocorrelation cross-check agrees (no interval: a loose bound)
    ac = rep.autocorrelation
    assert ac.sigma == pytest.approx(errors.bias_m, rel=0.3)
    assert errors.bias_tau_s / 2.5 < ac.tau_s < 2.5 * errors.bias_tau_s


def test_table1_baro_bias_is_resolved_from_a_long_recording() -> None:
    """Table 1's bias (0.05 m under 1 m of white noise) is hard to see: it needs hours."""
    errors = BaroErrors()
    rate = 10.0
    n = int(3 * 3600 * rate)
    alt = BaroErrorModel(errors, np.random.default_rng(4)).apply(np.full(n, 500.0), 1.0 / rate)
    e = identify_baro(np.arange(n) / rate, alt, np.random.default_rng(3), CONF, bootstrap_runs=20).estimate
    assert inside(errors.noise_m, e.white_sigma)
    assert inside(errors.bias_m, e.gm_sigma) and inside(errors.bias_tau_s, e.gm_tau_s)


def test_gps_identification_recovers_the_simulator() -> None:
    errors = GpsErrors()
    rate = 10.0
    n = 12000
    gps = GpsErrorModel(errors, np.random.default_rng(6))
    alt = gps.alt.apply(np.full(n, 500.0), 0.1)
    vz = gps.vz.apply(np.zeros(n), 0.1)
    rep = identify_gps(np.arange(n) / rate, alt, vz, CONF)
    assert inside(errors.alt_noise_m, rep.alt_noise_m)
    assert rep.vz_noise_mps is not None and inside(errors.vel_noise_mps, rep.vz_noise_mps)
    no_vz = identify_gps(np.arange(n) / rate, alt, None, CONF)
    assert no_vz.vz_noise_mps is None


# ------------------------------------------------------------------ the whole, from samples
def test_identify_static_from_a_simulator_capture() -> None:
    samples = capture_sim_static(4.0, seed=3)
    base = NoiseModel(accel_bias_sigma_mps2=2e-3, accel_bias_rw_mps2_sqrt_s=3e-5)
    rep = identify_static(samples, base, np.random.default_rng(0), CONF, bootstrap_runs=5)
    for key in ("accel_noise_mps2", "accel_rate_hz", "baro_noise_m", "gps_alt_noise_m", "gps_vel_noise_mps"):
        assert key in rep.identified
    assert "accel_bias_sigma_mps2" in rep.kept
    assert rep.noise.accel_bias_sigma_mps2 == 2e-3  # kept from the base
    assert rep.noise.accel_rate_hz == 100.0
    assert rep.noise.accel_noise_mps2 == pytest.approx(0.05, rel=0.03)
    assert rep.noise.baro_noise_m == pytest.approx(1.0, rel=0.05)
    # four minutes cannot show a 300 s bias: it is kept and said so
    assert "baro_bias_tau_s" in rep.kept and any("baro Gauss" in n for n in rep.notes)
    # the section the service reads
    text = rep.nav_toml()
    import tomllib

    nav = from_mapping(NavConfig, tomllib.loads(text)["nav"], "<calibrate>", "nav")
    assert NoiseModel.from_nav(nav) == rep.noise
    summary = rep.summary()
    assert "accel_vertical" in summary and "(measured)" in summary and "(kept)" in summary
    data = json.loads(json.dumps(rep.as_json()))
    assert set(data) >= {"noise", "imu", "baro", "gps", "identified", "kept", "notes"}


def test_identify_static_tolerates_gaps_nan_and_foreign_items() -> None:
    samples = [s for s in capture_sim_static(1.5, seed=1) if not isinstance(s, BaroSample)]
    imu = [s for s in samples if isinstance(s, ImuSample)]
    holed = [s for i, s in enumerate(imu) if not 3000 <= i < 3500]  # a 5 s gap
    holed[10] = ImuSample(holed[10].t_s, math.nan, 0.0, -9.8, 0.0, 0.0, 0.0)
    holed.insert(20, holed[19])  # a repeated sample time
    gps = [s for s in samples if not isinstance(s, ImuSample)]
    gps = [x for s in gps for x in (s, s)]  # NMEA: GGA and RMC of one epoch, the same time
    rep = identify_static([*holed, *gps, "not a sample"], rng=np.random.default_rng(0), bootstrap_runs=3)
    assert rep.imu is not None and rep.imu.timing.gaps == 1  # the hole (the dropped NaN is one interval)
    assert rep.imu.timing.n_samples == len(holed) - 2
    assert rep.imu.timing.rate_hz == pytest.approx(100.0, rel=2e-4)  # one doubled interval (the NaN)
    assert rep.gps is not None and rep.gps.timing.n_samples == len(gps) // 2
    assert rep.baro is None and "baro_noise_m" in rep.kept
    assert any("IMU: dropped 1 samples with non-finite values and 1 with a repeated" in n for n in rep.notes)
    assert any(f"GPS: dropped 0 samples with non-finite values and {len(gps) // 2}" in n for n in rep.notes)


def test_identification_errors_say_what_to_do() -> None:
    with pytest.raises(ValueError, match="no IMU, baro or valid GPS samples"):
        identify_static([])
    short = [ImuSample(0.01 * i, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0) for i in range(500)]
    with pytest.raises(ValueError, match="at least 30 s"):
        identify_static(short)
    with pytest.raises(ValueError, match="increase strictly"):
        identify_baro(np.array([0.0, 1.0, 1.0, 2.0]), np.zeros(4))


def test_calib_package_keeps_the_dependency_direction() -> None:
    """hilnav.calib is a library: it may use hilnav.nav, but never the drivers, the simulators or the
    daemon (only hilnav/cmd wires those in, ARCHITECTURE.md)."""
    mods = modules(("hilnav",))
    calib = {n: p for n, p in mods.items() if is_in(n, "hilnav.calib")}
    assert len(calib) >= 8
    for name, path in calib.items():
        for m in imports(name, path):
            assert top(m) not in ("drivers", "sim", "smbus2", "serial"), (name, m)
            assert not (is_in(m, "hilnav.daemon") or is_in(m, "hilnav.cmd")), (name, m)
