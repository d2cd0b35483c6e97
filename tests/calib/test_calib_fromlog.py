"""Noise identified from a log (--noise auto): recovers a simulated board's noise within 10 %."""

from __future__ import annotations

import math

import pytest

from hilnav.calib.fromlog import apply_noise, identify_log, nav_from_log
from hilnav.nav import NavConfig
from sim.errmodels import BaroErrors, GpsErrors, ImuErrors
from tests.calib.synthlog import synth_log


@pytest.mark.parametrize("seed", [1, 2])
def test_recovers_a_simulated_boards_noise_within_10_percent(seed: int) -> None:
    log = synth_log(seed=seed, imu=ImuErrors(accel_noise_mps2=0.05), baro=BaroErrors(noise_m=0.12, bias_m=0.0),
                    gps=GpsErrors(alt_noise_m=0.4, vel_noise_mps=0.15), flight_accel_noise_mps2=0.6)
    found = identify_log(log.samples)
    assert found.accel_rest_mps2 == pytest.approx(0.05, rel=0.10)
    assert found.accel_flight_mps2 == pytest.approx(0.6, rel=0.10)
    assert found.baro_noise_m == pytest.approx(0.12, rel=0.10)
    assert found.gps_alt_fix_m == pytest.approx(0.4, rel=0.10)
    assert found.gps_alt_source == "residual against the baro"
    # white GPS noise: no correlation to inflate it by
    assert found.gps_alt_corr < 1.3
    assert found.gps_vel_noise_mps == pytest.approx(0.15, rel=0.10)
    assert found.imu_rate_hz == pytest.approx(50.0) and found.baro_rate_hz == pytest.approx(10.0)


def test_correlated_gps_error_is_inflated() -> None:
    # a Gauss-Markov GPS altitude error (as a consumer receiver wanders) shows as correlation > 1
    import numpy as np

    from hilnav.calib.fromlog import correlation_factor

    rng = np.random.default_rng(3)
    p = math.exp(-0.2 / 10.0)
    x = np.zeros(3000)
    for k in range(1, x.size):
        x[k] = p * x[k - 1] + math.sqrt(1 - p * p) * rng.normal()
    # sum of rho_k = p / (1 - p) for an AR(1): sqrt(1 + 2 * 49.5) ≈ 10
    assert 6.0 < correlation_factor(x, 5.0, max_s=60.0) < 14.0
    assert correlation_factor(rng.normal(size=3000), 5.0) < 1.2


def test_nav_from_log_designs_gains_from_the_identified_noise() -> None:
    log = synth_log(seed=4, flight_accel_noise_mps2=0.5)
    configs, info = nav_from_log(log, NavConfig(), ("constant", "kalman"))
    nav = configs["constant"]
    assert isinstance(nav, NavConfig) and nav.gain_source == "manual"  # designed, then fixed
    assert nav.accel_noise_mps2 == pytest.approx(info["accel_flight_mps2"])
    assert nav.accel_rate_hz == pytest.approx(50.0)
    assert nav.baro_noise_m == pytest.approx(info["baro_noise_m"])
    # the same noise through the design code directly gives the same gains
    from hilnav.nav.design import design_gains
    from hilnav.nav.noise import NoiseModel

    g = design_gains(NoiseModel.from_nav(nav), nav.dmax_m, nav.baro_rate_hz).gains
    assert (nav.c1, nav.c2, nav.c3) == pytest.approx((g.c1, g.c2, g.c3))
    # every mode gets its own outage set by the Dmax rule
    assert nav.c1_kf == 0.0 and configs["kalman"].mode == "kalman"


def test_a_log_without_sensors_identifies_nothing_and_keeps_the_config() -> None:
    found = identify_log([])
    assert found.accel_flight_mps2 is None and found.baro_noise_m is None and found.gps_alt_noise_m is None
    nav = NavConfig()
    out = apply_noise(nav, found)
    assert out.accel_noise_mps2 == nav.accel_noise_mps2 and out.baro_noise_m == nav.baro_noise_m


def test_identified_values_are_clipped_to_their_bounds() -> None:
    log = synth_log(seed=5, baro=BaroErrors(noise_m=0.001, bias_m=0.0), flight_accel_noise_mps2=0.3)
    found = identify_log(log.samples)
    assert found.baro_noise_m == pytest.approx(0.02)
    assert any("baro_noise_m" in n and "clipped" in n for n in found.notes)


def test_the_services_alignment_identification_keeps_the_configs_accelerometer() -> None:
    from hilnav.calib.fromlog import nav_from_alignment

    log = synth_log(seed=6, duration_s=30.0, ground_s=30.0, baro=BaroErrors(noise_m=0.2, bias_m=0.0))
    nav = NavConfig()
    out, _ = nav_from_alignment(log.samples, nav)
    assert out.accel_noise_mps2 == nav.accel_noise_mps2  # the rest noise is no model of the flight's
    assert out.baro_noise_m == pytest.approx(0.2, rel=0.15)
    assert out.baro_rate_hz == pytest.approx(10.0)
    # too little to go on: the config itself
    same, _ = nav_from_alignment([], nav)
    assert (same.baro_noise_m, same.gps_alt_noise_m) == (nav.baro_noise_m, nav.gps_alt_noise_m)
