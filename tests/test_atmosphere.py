"""hilnav.atmosphere: the ISA troposphere and normal gravity that the driver, the simulators and the
estimator share (drivers.md section 2, SPEC section 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav import atmosphere as atm
from sim.world import normal_gravity_mps2 as sim_normal_gravity_mps2


def test_isa_vectors() -> None:
    # drivers.md section 2 (geopotential altitudes)
    for p_pa, h_m in ((89874.6, 1000.0), (54019.9, 5000.0), (22632.1, 11000.0), (100009.0, 110.13)):
        assert abs(float(atm.isa_altitude_m(p_pa)) - h_m) < 0.02
        assert abs(atm.pressure_altitude_m(p_pa) - h_m) < 0.02
        assert abs(float(atm.isa_pressure_pa(h_m)) - p_pa) < 0.3
    assert float(atm.isa_pressure_pa(0.0)) == 101325.0
    assert atm.isa_temperature_c(0.0) == pytest.approx(15.0) and atm.isa_temperature_c(1000.0) == pytest.approx(8.5)


def test_the_exponent_and_scale_are_the_datasheet_ones() -> None:
    # drivers.md section 2 writes them rounded: 1 / 5.25588 and 44330.77 m
    assert pytest.approx(0.190263, abs=1e-6) == atm.ISA_EXPONENT
    assert pytest.approx(44330.77, abs=0.01) == atm.ISA_SCALE_M


def test_pressure_altitude_inverts_the_pressure_and_refuses_nonsense() -> None:
    h = np.linspace(-400.0, 10000.0, 57)
    back = np.array([atm.pressure_altitude_m(float(p)) for p in atm.isa_pressure_pa(h)])
    assert np.max(np.abs(back - h)) < 1e-8
    assert np.allclose(atm.isa_altitude_m(atm.isa_pressure_pa(h)), h, rtol=0, atol=1e-8)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="pressure must be positive"):
            atm.pressure_altitude_m(bad)


def test_a_float_stays_a_float() -> None:
    assert type(atm.isa_pressure_pa(100.0)) is float and type(atm.isa_temperature_c(100.0)) is float
    assert atm.isa_pressure_pa(np.array([0.0, 100.0])).shape == (2,)


def test_normal_gravity_is_somigliana_and_the_simulators_agree() -> None:
    assert atm.normal_gravity_mps2(0.0) == pytest.approx(atm.GAMMA_E_MPS2, abs=1e-12)
    assert atm.normal_gravity_mps2(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-7)
    for lat, alt in ((0.3, 0.0), (0.78, 1000.0), (1.2, -50.0)):
        assert float(sim_normal_gravity_mps2(lat, alt)) == pytest.approx(atm.normal_gravity_mps2(lat, alt), rel=1e-15)
