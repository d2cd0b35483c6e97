"""hilnav.nav.gravity: the channel's gravity model against hilnav.atmosphere's normal gravity, the radii of
curvature, c0 and the transport terms (SPEC §1, §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.atmosphere import A_M, E2, OMEGA_RADPS, normal_gravity_mps2
from hilnav.nav.gravity import C0_PER_S2, GravityModel, radii_m


@pytest.mark.parametrize("lat_deg", [0.0, 35.0, 47.4, 89.0, -60.0])
def test_the_model_is_normal_gravity_at_every_altitude(lat_deg: float) -> None:
    gm = GravityModel.at(lat_deg)
    for alt in (-400.0, 0.0, 500.0, 12000.0):
        assert gm.g(alt) == pytest.approx(normal_gravity_mps2(math.radians(lat_deg), alt), rel=1e-12)
    alts = np.array([0.0, 1000.0, 5000.0])
    assert np.allclose(gm.g(alts), [gm.g(float(a)) for a in alts], rtol=1e-15)


def test_gravity_grows_to_the_poles_and_falls_with_height() -> None:
    assert GravityModel.at(0.0).g(0.0) == pytest.approx(9.7803253359, abs=1e-9)  # WGS-84 gamma_e
    assert GravityModel.at(90.0).g(0.0) == pytest.approx(9.8321849378, abs=1e-9)  # gamma_p
    gm = GravityModel.at(45.0)
    assert gm.g(1000.0) < gm.g(0.0)
    # -dg/dh at the ground: the local c0, close to 2 g / R0 (SPEC §1, eq. 4)
    assert gm.c0_per_s2 == pytest.approx((gm.g(-1.0) - gm.g(1.0)) / 2.0, rel=1e-6)
    assert gm.c0_per_s2 == pytest.approx(C0_PER_S2, rel=5e-3)


def test_the_radii_are_the_ellipsoids() -> None:
    rm, rn = radii_m(0.0)
    assert rn == pytest.approx(A_M) and rm == pytest.approx(A_M * (1.0 - E2))
    rm, rn = radii_m(math.pi / 2)
    assert rm == pytest.approx(rn)  # at the pole the two radii meet


def test_the_transport_terms() -> None:
    gm = GravityModel.at(0.0)
    assert gm.transport_up_mps2(0.0, 0.0, 0.0) == 0.0
    # eastwards at the equator: centripetal V_E²/(R_N+h) plus the Coriolis 2 Ω V_E cos φ
    ve = 100.0
    assert gm.transport_up_mps2(0.0, ve, 0.0) == pytest.approx(ve * ve / gm.rn_m + 2.0 * OMEGA_RADPS * ve)
    assert gm.transport_up_mps2(ve, 0.0, 1000.0) == pytest.approx(ve * ve / (gm.rm_m + 1000.0))
    assert gm.transport_up_mps2(0.0, -ve, 0.0) < gm.transport_up_mps2(0.0, ve, 0.0)  # westwards: Coriolis down
