"""hilnav.calib.model: a noise model read from a TOML file (errors that name the problem), and a design
made from one."""

from __future__ import annotations

import json

import pytest

from hilnav.calib.model import design_from_file, load_noise
from hilnav.configload import ConfigError, dumps_toml, from_mapping, read_toml
from hilnav.nav.config import NavConfig
from hilnav.nav.design import as_json, describe
from hilnav.nav.noise import NoiseModel


def test_noise_toml_round_trip(tmp_path) -> None:
    noise = NoiseModel(accel_noise_mps2=0.031, accel_rate_hz=200.0, accel_bias_rw_mps2_sqrt_s=3e-5,
                       baro_noise_m=0.42, baro_bias_sigma_m=0.2, baro_bias_tau_s=120.0,
                       gps_alt_noise_m=0.8, gps_vel_noise_mps=0.05)
    path = tmp_path / "noise.toml"
    path.write_text(dumps_toml({"nav": noise.nav_table()}), encoding="utf-8")
    assert load_noise(path) == noise
    # the service reads the same table directly
    cfg = from_mapping(NavConfig, read_toml(path)["nav"], str(path), "nav")
    assert NoiseModel.from_nav(cfg) == noise
    assert noise.apply_to(NavConfig(mode="tanh")).baro_noise_m == 0.42


def test_load_noise_errors_name_the_problem(tmp_path) -> None:
    no_nav = tmp_path / "a.toml"
    no_nav.write_text("[other]\nx = 1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[nav\]"):
        load_noise(no_nav)
    typo = tmp_path / "b.toml"
    typo.write_text("[nav]\nbaro_noise = 1.0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"nav\.baro_noise"):
        load_noise(typo)
    with pytest.raises(ConfigError, match="not found"):
        load_noise(tmp_path / "missing.toml")




def test_describe_and_json(tmp_path) -> None:
    path = tmp_path / "noise.toml"
    path.write_text(dumps_toml({"nav": NoiseModel(baro_noise_m=0.5).nav_table()}), encoding="utf-8")
    d = design_from_file(path)
    assert d.noise.baro_noise_m == 0.5
    text = describe(d)
    assert "verdict: stable" in text and "C1 = " in text and "sinh" in text
    data = json.loads(json.dumps(as_json(d)))
    assert data["stable"] is True
    assert data["gains"]["c1"] == pytest.approx(d.gains.c1)
    assert set(data["kf"]) == {"tanh", "sinh"}
    assert len(data["poles"]) == 3
