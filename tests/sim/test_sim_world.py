"""sim.world: the truth trajectory is self-consistent (derivatives, SPEC eq. 2), follows SPEC section 7,
and is deterministic given the seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.world import (
    SPEC_PULSES,
    TruthWorld,
    normal_gravity_mps2,
    vertical_profile,
)


def test_normal_gravity() -> None:
    assert float(normal_gravity_mps2(0.0, 0.0)) == pytest.approx(9.7803253359, abs=1e-10)
    assert float(normal_gravity_mps2(math.pi / 2, 0.0)) == pytest.approx(9.8321849378, abs=1e-7)
    # free-air gradient about -3.086e-6 s^-2
    dg = float(normal_gravity_mps2(0.78, 1000.0) - normal_gravity_mps2(0.78, 0.0))
    assert dg == pytest.approx(-3.086e-3, rel=0.01)


def test_vertical_profile_is_spec_section_7() -> None:
    # the closed form against a brute-force moving average of the rectangular pulses, integrated
    dt = 1e-3
    t = np.arange(0.0, 600.0, dt)
    rect = np.zeros_like(t)
    for start, length, value in SPEC_PULSES:
        rect[(t >= start) & (t < start + length)] += value
    k = round(1.0 / dt)
    c = np.concatenate([np.zeros(k), np.cumsum(rect)])
    smooth = (c[k:] - c[:-k]) / k  # trailing 1 s moving average
    v = np.cumsum(smooth) * dt
    h = 500.0 + np.cumsum(v) * dt
    h_c, v_c, a_c = vertical_profile(t)
    assert np.max(np.abs(a_c - smooth)) < 4.0 * 1.5 * dt / 1.0 + 1e-9  # one-sample edge offsets
    assert np.max(np.abs(v_c - v)) < 0.02
    assert np.max(np.abs(h_c - h)) < 0.5
    assert 307.0 < h_c.min() < 309.0 and 739.0 < h_c.max() < 741.0  # "range ~ 308-740 m"
    assert np.max(np.abs(v_c)) <= 12.0 + 1e-9


def test_default_profile_static_start_tilts_turns_climbs() -> None:
    w = TruthWorld("default3d", seed=1)
    t = np.arange(0.0, w.duration_s, 0.05)
    k = w.kinematics(t)
    still = t < 30.0
    assert np.all(np.abs(k["vel_ned_mps"][still]) < 1e-12)
    g = k["gravity_mps2"][still]
    np.testing.assert_allclose(np.linalg.norm(k["specific_force_b_mps2"][still], axis=1), g, rtol=1e-9)
    assert np.all(np.linalg.norm(k["omega_b_radps"][still], axis=1) < 1e-4)  # the Earth rate only
    roll = np.degrees(np.abs(k["roll_rad"]))
    pitch = np.degrees(np.abs(k["pitch_rad"]))
    assert 20.0 < roll.max() < 30.0 and 20.0 < pitch.max() < 30.0
    yaw_span = np.ptp(np.unwrap(k["yaw_rad"]))
    assert yaw_span > math.radians(170.0)
    assert np.ptp(k["alt_msl_m"]) > 400.0
    assert np.all(np.abs(k["vel_ned_mps"][t > 590.0]) < 1e-9)  # stopped at the end


def test_deterministic_given_the_seed() -> None:
    a, b, c = TruthWorld(seed=4), TruthWorld(seed=4), TruthWorld(seed=5)
    for t in (0.0, 133.3, 457.0):
        sa, sb = a.state(t), b.state(t)
        assert (sa.lat_deg, sa.lon_deg, sa.alt_msl_m, sa.yaw_rad) == (sb.lat_deg, sb.lon_deg, sb.alt_msl_m, sb.yaw_rad)
        np.testing.assert_array_equal(sa.specific_force_b_mps2, sb.specific_force_b_mps2)
    assert a.state(200.0).yaw_rad != c.state(200.0).yaw_rad


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qv = np.concatenate([[0.0], v])
    conj = q * np.array([1, -1, -1, -1])
    return _quat_mul(_quat_mul(q, qv), conj)[1:]


@pytest.mark.parametrize("t", [10.0, 45.3, 62.5, 124.0, 131.1, 252.0, 289.0, 433.7, 578.0])
def test_state_is_self_consistent(t: float) -> None:
    w = TruthWorld("default3d", seed=2)
    h = 1e-4
    s0, s1, sm = w.state(t), w.state(t + h), w.state(t - h)
    # velocity is the derivative of position, acceleration of velocity
    e2_s2 = 0.00669437999014 * math.sin(math.radians(s0.lat_deg)) ** 2
    rm = 6378137.0 * (1 - 0.00669437999014) / (1 - e2_s2) ** 1.5
    rn = 6378137.0 / math.sqrt(1 - e2_s2)
    vn = math.radians(s1.lat_deg - sm.lat_deg) / (2 * h) * (rm + s0.alt_msl_m)
    ve = math.radians(s1.lon_deg - sm.lon_deg) / (2 * h) * (rn + s0.alt_msl_m) * math.cos(math.radians(s0.lat_deg))
    vd = -(s1.alt_msl_m - sm.alt_msl_m) / (2 * h)
    np.testing.assert_allclose([vn, ve, vd], s0.vel_ned_mps, atol=2e-3 * max(1.0, np.abs(s0.vel_ned_mps).max()))
    np.testing.assert_allclose((s1.vel_ned_mps - sm.vel_ned_mps) / (2 * h), s0.acc_ned_mps2, atol=1e-3)
    # SPEC eq. 2 solved for f_D, with the specific force rotated into NED by the state's quaternion
    lat = math.radians(s0.lat_deg)
    v_n, v_e, _ = s0.vel_ned_mps
    f_d = _rotate(s0.quat_nb, s0.specific_force_b_mps2)[2]
    f_d_expected = (s0.acc_ned_mps2[2] + v_n**2 / (rm + s0.alt_msl_m) + v_e**2 / (rn + s0.alt_msl_m)
                    + 2 * 7.292115e-5 * v_e * math.cos(lat) - s0.gravity_mps2)
    assert abs(f_d - f_d_expected) < 1e-6
    # the body rate turns the attitude: q(t+h) = q(t) (x) [1, w_nb h / 2], w_nb = w_ib - C_n^b (w_ie + w_en)
    w_ie = 7.292115e-5 * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    w_en = np.array([v_e / (rn + s0.alt_msl_m), -v_n / (rm + s0.alt_msl_m),
                     -v_e * math.tan(lat) / (rn + s0.alt_msl_m)])
    conj = s0.quat_nb * np.array([1, -1, -1, -1])
    w_nb = s0.omega_b_radps - _rotate(conj, w_ie + w_en)
    dq = _quat_mul(conj, s1.quat_nb)  # body-frame increment from t to t + h
    np.testing.assert_allclose(2.0 * dq[1:] / h, w_nb, atol=2e-4)


def test_unknown_profile_is_refused() -> None:
    with pytest.raises(ValueError, match="default3d"):
        TruthWorld("loop-the-loop")


def test_a_profile_loads_from_toml_values() -> None:
    from hilnav.configload import from_mapping
    from sim.world import Profile

    prof = from_mapping(Profile, {"duration_s": 120, "vertical_pulses": [[35, 4, 1.0], [60, 4, -1.0]],
                                  "speed_pulses": [], "turn_pulses": []}, "sim.toml", "sim.profile")
    w = TruthWorld(prof, seed=0)
    assert prof.static_s == 35.0
    assert w.state(100.0).alt_msl_m == pytest.approx(500.0 + 4.0 * 25.0)  # 4 m/s for 25 s
    with pytest.raises(ValueError, match="duration_s"):
        Profile(duration_s=0.0)
