"""sim.livetruth: the external simulator's truth messages decoded into one type, and interpolated for the chips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.telemetry.mav import mavlink
from sim.livetruth import MIN_SPACING_S, LiveTruth, TruthSample, from_hil_state_quaternion, from_sim_state

G = 9.80665


def sim_state(alt_m: float, vd_mps: float = 0.0, fz_mps2: float = -G, lat: float = 44.8, lon: float = 20.45,
              q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)) -> mavlink.MAVLink_sim_state_message:
    return mavlink.MAVLink_sim_state_message(
        q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, 0.1, -0.2, fz_mps2, 0.01, 0.02, -0.03, lat, lon, alt_m, 0.0, 0.0,
        1.5, -0.5, vd_mps, round(lat * 1e7), round(lon * 1e7))


def hil_state(alt_m: float, vd_mps: float, fz_mps2: float, t_us: int) -> mavlink.MAVLink_hil_state_quaternion_message:
    mg = 1000.0 / G
    return mavlink.MAVLink_hil_state_quaternion_message(
        t_us, [1.0, 0.0, 0.0, 0.0], 0.01, 0.02, -0.03, round(44.8e7), round(20.45e7), round(alt_m * 1000),
        150, -50, round(vd_mps * 100), 0, 0, round(0.1 * mg), round(-0.2 * mg), round(fz_mps2 * mg))


def test_sim_state_and_hil_state_quaternion_give_the_same_truth_sample() -> None:
    a = from_sim_state(sim_state(512.25, vd_mps=-2.0, fz_mps2=-10.8), 3.0)
    b = from_hil_state_quaternion(hil_state(512.25, -2.0, -10.8, 1_000_000), 3.0)
    assert isinstance(a, TruthSample) and isinstance(b, TruthSample)
    assert a.lat_deg == pytest.approx(44.8) and a.lon_deg == pytest.approx(20.45)
    for x, y, tol in ((a.alt_msl_m, b.alt_msl_m, 1e-3), (a.lat_deg, b.lat_deg, 1e-7)):
        assert x == pytest.approx(y, abs=tol)
    np.testing.assert_allclose(a.vel_ned_mps, [1.5, -0.5, -2.0])
    np.testing.assert_allclose(b.vel_ned_mps, a.vel_ned_mps, atol=0.01)
    np.testing.assert_allclose(a.specific_force_b_mps2, [0.1, -0.2, -10.8], atol=1e-6)
    np.testing.assert_allclose(b.specific_force_b_mps2, a.specific_force_b_mps2, atol=0.01)  # 1 mG steps
    np.testing.assert_allclose(b.omega_b_radps, a.omega_b_radps, atol=1e-6)
    np.testing.assert_allclose(a.quat_nb, [1, 0, 0, 0])


@pytest.mark.parametrize("bad", [{"alt_m": math.nan}, {"alt_m": 1e6}, {"fz_mps2": 1e4}, {"q": (0.0, 0.0, 0.0, 0.0)}])
def test_an_implausible_message_is_refused_and_counted(bad: dict) -> None:
    live = LiveTruth()
    assert not live.add_message(sim_state(**{"alt_m": 500.0, **bad}), 1.0)
    assert live.counts["rejected"] == 1 and not live.started


def test_the_chips_see_the_truth_latency_s_ago_interpolated_between_messages() -> None:
    # a vehicle climbing at 2 m/s with 1 m/s² more: alt = 500 + 2 t + t²/2, messages at 100 Hz
    live = LiveTruth(latency_s=0.03)
    for k in range(150):
        t = k * 0.01
        live.add_message(sim_state(500.0 + 2 * t + t * t / 2, vd_mps=-(2 + t), fz_mps2=-(G + 1.0 + 0.1 * t)), t)
    t_chip = np.array([1.0037, 1.2, 1.4051])
    for tc in t_chip:
        tau = tc - 0.03
        assert live.altitude_m(tc) == pytest.approx(500.0 + 2 * tau + tau * tau / 2, abs=1e-4)  # float32, and h''dt²/8
        assert live.state(tc).vz_down_mps == pytest.approx(-(2 + tau), abs=1e-6)
    f, w = live.imu_truth(t_chip)
    np.testing.assert_allclose(f[:, 2], -(G + 1.0 + 0.1 * (t_chip - 0.03)), atol=1e-5)
    np.testing.assert_allclose(w, np.tile([0.01, 0.02, -0.03], (3, 1)), atol=1e-7)
    assert live.counts["extrapolated"] == 0


def test_past_the_newest_message_it_runs_on_the_velocity_for_hold_s_then_the_truth_is_lost() -> None:
    live = LiveTruth(latency_s=0.0, hold_s=0.1, timeout_s=0.25)
    live.add_message(sim_state(500.0, vd_mps=-2.0), 10.0)
    assert live.altitude_m(10.05) == pytest.approx(500.1, abs=1e-9)  # 50 ms at 2 m/s up
    assert live.altitude_m(10.5) == pytest.approx(500.2, abs=1e-9)  # held at hold_s: 0.2 m
    assert live.counts["extrapolated"] == 2 and live.counts["held_too_long"] == 1
    assert not live.lost(10.2) and live.lost(10.26)


def test_messages_read_together_keep_their_order_and_sender_time_is_followed() -> None:
    live = LiveTruth()
    for alt in (500.0, 500.1, 500.2):  # three in one read: one arrival time
        assert live.add_message(sim_state(alt), 5.0)
    assert live.counts["restamped"] == 2
    assert live.newest().t_s == pytest.approx(5.0 + 2 * MIN_SPACING_S)  # type: ignore[union-attr]
    # HIL_STATE_QUATERNION: the sender's time, moved by the smallest transport delay seen
    px4 = LiveTruth()
    px4.add_message(hil_state(500.0, 0.0, -G, 1_000_000), 7.010)  # 10 ms in transit
    px4.add_message(hil_state(500.0, 0.0, -G, 1_010_000), 7.015)  # 5 ms: the lower envelope
    px4.add_message(hil_state(500.0, 0.0, -G, 1_020_000), 7.045)  # 25 ms late: keeps its own instant
    assert [round(s.t_s, 4) for s in px4._s] == [7.010, 7.015, 7.025]
    assert not px4.add_message(sim_state(500.0), 7.05) and px4.counts["other_kind"] == 1  # one source only


def test_no_truth_yet_is_lost_and_asking_raises() -> None:
    live = LiveTruth()
    assert live.lost(0.0) and not live.started
    with pytest.raises(LookupError):
        live.altitude_m(1.0)
