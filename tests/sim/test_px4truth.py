"""PX4's HIL_STATE_QUATERNION as chip truth (sim.px4truth): specific force from the velocity, in the body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.telemetry.mav import mavlink
from sim.px4truth import Px4GroundTruth, dcm_nb
from sim.world import _quat_nb, normal_gravity_mps2

LAT, LON, ALT = 47.3977432, 8.5455942, 489.4
G = float(normal_gravity_mps2(math.radians(LAT), ALT))


def hsq(vel_ned_mps=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), alt_m=ALT, rates=(0.0, 0.0, 0.0)):  # type: ignore[no-untyped-def]
    """What PX4 v1.16 sends: time_usec 0, velocity in whole cm/s, the acceleration fields as integers."""
    v = [round(x * 100.0) for x in vel_ned_mps]
    return mavlink.MAVLink_hil_state_quaternion_message(
        0, list(q), *rates, round(LAT * 1e7), round(LON * 1e7), round(alt_m * 1000.0), *v, 0, 0, 0, 0, 0)


def test_level_at_rest_reads_minus_g_and_ignores_the_acceleration_fields() -> None:
    d = Px4GroundTruth()
    for k in range(20):
        s = d.decode(hsq(), k * 0.01)
    assert s is not None
    assert s["specific_force_b_mps2"] == pytest.approx([0.0, 0.0, -G], abs=1e-9)
    assert (s["lat_deg"], s["lon_deg"], s["alt_msl_m"], s["t_s"]) == pytest.approx((LAT, LON, ALT, 0.19))


def test_tilted_at_rest_rotates_gravity_into_the_body() -> None:
    pitch = math.radians(10.0)
    q = _quat_nb(0.0, pitch, math.radians(30.0))
    d = Px4GroundTruth()
    for k in range(20):
        s = d.decode(hsq(q=tuple(q)), k * 0.01)
    assert s is not None
    assert s["specific_force_b_mps2"] == pytest.approx([G * math.sin(pitch), 0.0, -G * math.cos(pitch)], abs=1e-6)
    assert dcm_nb(q) @ s["specific_force_b_mps2"] == pytest.approx([0.0, 0.0, -G], abs=1e-6)


@pytest.mark.parametrize("burst", [1, 5])
def test_a_climb_integrates_back_to_its_velocity(burst: int) -> None:
    """1 m/s² up for 2 s, then steady: the specific force is -(g + 1) while accelerating, and its
    integral is the velocity (to its 1 cm/s quantum), also when messages arrive in bursts of 5."""
    d = Px4GroundTruth()
    rng = np.random.default_rng(3)
    dt, f_z, v_true = 0.01, [], []
    for k in range(400):
        t = k * dt
        vz = -min(t, 2.0)  # NED: up is negative
        arrival = (k // burst) * burst * dt + 0.002 * (k % burst) + rng.uniform(0.0, 0.001)
        s = d.decode(hsq((0.0, 0.0, vz)), arrival)
        assert s is not None
        f_z.append(s["specific_force_b_mps2"][2])
        v_true.append(vz)
    f = np.array(f_z)
    assert np.median(f[50:190]) == pytest.approx(-(G + 1.0), abs=0.05)
    assert np.median(f[260:]) == pytest.approx(-G, abs=1e-6)
    v_int = np.cumsum((f + G) * dt)  # what an IMU integrating the specific force plus gravity gets
    assert np.abs(v_int - np.array(v_true)).max() < 0.05


def test_a_gap_restarts_and_nonsense_is_refused() -> None:
    d = Px4GroundTruth()
    for k in range(10):
        d.decode(hsq((0.0, 0.0, -1.0)), k * 0.01)
    s = d.decode(hsq((0.0, 0.0, 0.0)), 5.0)  # 5 s later, stopped: no acceleration made of the gap
    assert s is not None and d.counts["restarts"] == 1
    assert s["specific_force_b_mps2"] == pytest.approx([0.0, 0.0, -G])
    assert d.decode(hsq(q=(0.5, 0.0, 0.0, 0.0)), 5.01) is None  # not a unit quaternion
    assert d.decode(hsq(q=(math.nan, 0.0, 0.0, 0.0)), 5.02) is None
    assert d.counts["rejected"] == 2
    with pytest.raises(ValueError, match="baseline_s"):
        Px4GroundTruth(baseline_s=0.0)
    with pytest.raises(ValueError, match="rate_hz"):
        Px4GroundTruth(rate_hz=0.0)
