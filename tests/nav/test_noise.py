"""hilnav.nav.noise: the noise model is exactly the [nav] table's noise keys, validated by name."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hilnav.nav.config import NavConfig
from hilnav.nav.noise import NOISE_KEYS, NoiseModel


def test_noise_model_fields_are_exactly_the_nav_noise_keys() -> None:
    fields = tuple(f.name for f in dataclasses.fields(NoiseModel))
    assert fields == NOISE_KEYS
    nav = NavConfig()
    for k in NOISE_KEYS:
        assert hasattr(nav, k), k
        assert getattr(NoiseModel(), k) == getattr(nav, k)


def test_noise_model_refuses_bad_values_by_name() -> None:
    with pytest.raises(ValueError, match="baro_noise_m"):
        NoiseModel(baro_noise_m=0.0)
    with pytest.raises(ValueError, match="accel_noise_mps2"):
        NoiseModel(accel_noise_mps2=-1.0)
    with pytest.raises(ValueError, match="baro_bias_tau_s"):
        NoiseModel(baro_bias_tau_s=math.inf)


def test_the_velocity_random_walk_is_the_per_sample_sigma_over_root_rate() -> None:
    assert NoiseModel(accel_noise_mps2=0.2, accel_rate_hz=400.0).accel_vrw_mps_sqrt_s == pytest.approx(0.01)


def test_a_model_lays_over_a_config_and_comes_back_from_it() -> None:
    noise = NoiseModel(accel_noise_mps2=0.031, baro_noise_m=0.42, baro_bias_tau_s=120.0, gps_vel_noise_mps=0.05)
    cfg = noise.apply_to(NavConfig(mode="tanh", align_s=12.0))
    assert cfg.mode == "tanh" and cfg.align_s == 12.0 and cfg.baro_noise_m == 0.42
    assert NoiseModel.from_nav(cfg) == noise
    assert noise.nav_table() == {k: getattr(noise, k) for k in NOISE_KEYS}
