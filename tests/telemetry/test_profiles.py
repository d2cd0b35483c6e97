"""Autopilot profiles: what hilnav sends, run through each autopilot's own acceptance logic.

The two receivers below are re-implemented from the autopilots' sources (read through the public code
index, ArduPilot master and PX4 main of 2024-2025), line for line where it decides whether and how a
sample is used; they are the test's oracle, so each cites the file and function it follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from hilnav.telemetry import encode
from hilnav.telemetry.config import MavlinkConfig, StreamRates
from hilnav.telemetry.health import Health
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.state import PersistentState
from hilnav.telemetry.streams import grid_hz

SYS = 1
HOME_M = 500.0


# --- ArduPilot ---------------------------------------------------------------------------------------------

#: AP_VisualOdom parameters at their defaults: VISO_POS_M_NSE 0.2 m, VISO_QUAL_MIN 0
VISO_POS_M_NSE = 0.2
VISO_QUAL_MIN = 0


@dataclass
class ApExtNav:
    """What reaches NavEKF3 (AP_NavEKF3_Measurements.cpp NavEKF3_core::writeExtNavData)."""

    pos_ned_m: tuple[float, float, float]
    pos_err_m: float
    quat: tuple[float, float, float, float]
    vel_fused: bool


def ardupilot_handle_odometry(msg: Any) -> ApExtNav | None:
    """libraries/GCS_MAVLink/GCS_Common.cpp GCS_MAVLINK::handle_odometry, then
    libraries/AP_VisualOdom/AP_VisualOdom_MAV.cpp AP_VisualOdom_MAV::handle_pose_estimate and
    AP_NavEKF3_Measurements.cpp writeExtNavData / writeExtNavVelData."""
    # handle_odometry: "only support local FRD frame data"
    if msg.frame_id != m.MAV_FRAME_LOCAL_FRD or msg.child_frame_id != m.MAV_FRAME_BODY_FRD:
        return None
    cov = list(msg.pose_covariance)
    pos_err = ang_err = 0.0
    if not math.isnan(cov[0]):
        pos_err = float(np.cbrt(cov[0] ** 2 + cov[6] ** 2 + cov[11] ** 2))
        ang_err = float(np.cbrt(cov[15] ** 2 + cov[18] ** 2 + cov[20] ** 2))
    # handle_pose_estimate: quality below VISO_QUAL_MIN is ignored; errors constrained
    if msg.quality < VISO_QUAL_MIN:
        return None
    pos_err = min(max(pos_err, VISO_POS_M_NSE), 100.0)
    del ang_err
    pos = (float(msg.x), float(msg.y), float(msg.z))
    # writeExtNavData: "if (pos.is_nan() || isnan(posErr)) return;"
    if any(math.isnan(v) for v in pos) or math.isnan(pos_err):
        return None
    q = tuple(float(v) for v in msg.q)
    # handle_odometry rotates the body-FRD velocity by q to NED; writeExtNavVelData drops a NaN vector
    vel = (float(msg.vx), float(msg.vy), float(msg.vz))
    vel_fused = not any(math.isnan(v) for v in vel) and not any(math.isnan(v) for v in q)
    return ApExtNav(pos, pos_err, q, vel_fused)  # type: ignore[arg-type]


def ardupilot_handle_vision_position_estimate(msg: Any) -> ApExtNav | None:
    """GCS_Common.cpp GCS_MAVLINK::handle_vision_position_estimate ->
    handle_common_vision_position_estimate_data (posErr from the covariance as for ODOMETRY, the
    attitude from roll/pitch/yaw), then AP_VisualOdom_MAV::handle_pose_estimate (no quality field: 0)."""
    cov = list(msg.covariance)
    pos_err = float(np.cbrt(cov[0] ** 2 + cov[6] ** 2 + cov[11] ** 2)) if not math.isnan(cov[0]) else 0.0
    pos_err = min(max(pos_err, VISO_POS_M_NSE), 100.0)
    pos = (float(msg.x), float(msg.y), float(msg.z))
    if any(math.isnan(v) for v in pos) or math.isnan(pos_err):
        return None
    return ApExtNav(pos, pos_err, tuple(encode.tilt_quaternion(msg.roll, msg.pitch)), False)  # type: ignore[arg-type]


# --- PX4 ---------------------------------------------------------------------------------------------------

#: EKF2_EV_QMIN: its default is 0, which switches the check off (ev_control.cpp: quality_sufficient =
#: QMIN <= 0 || quality >= QMIN), so a quality -1 is fused too; docs/service.md says 1
EKF2_EV_QMIN = 1


@dataclass
class Px4Odom:
    """vehicle_odometry as published on visual_odometry (uORB), what EKF2's EV fusion reads."""

    position: tuple[float, float, float] | None
    position_variance: tuple[float, float, float]
    q: tuple[float, float, float, float] | None
    orientation_variance: tuple[float, float, float]
    velocity: tuple[float, float, float] | None
    quality: int


def px4_handle_message_odometry(msg: Any) -> Px4Odom | None:
    """src/modules/mavlink/mavlink_receiver.cpp MavlinkReceiver::handle_message_odometry: the position and
    its variances (entries 0, 6, 11) when x, y, z are finite in a local frame; the attitude and its
    variances (entries 15, 18, 20: roll, pitch, yaw) only when the quaternion is finite."""
    nan3 = (math.nan, math.nan, math.nan)
    position, variance, q, q_var = None, nan3, None, nan3
    pos = (msg.x, msg.y, msg.z)
    cov = list(msg.pose_covariance)
    if all(math.isfinite(v) for v in pos) and msg.frame_id in (
            m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_LOCAL_FRD, m.MAV_FRAME_LOCAL_ENU, m.MAV_FRAME_LOCAL_FLU):
        position = tuple(float(v) for v in pos)
        variance = (cov[0], cov[6], cov[11])  # X row 0, Y row 1, Z row 2
    if all(math.isfinite(v) for v in msg.q):
        q = tuple(float(v) for v in msg.q)
        q_var = (cov[15], cov[18], cov[20])  # roll row 3, pitch row 4, yaw row 5
    vel = (msg.vx, msg.vy, msg.vz)
    velocity = tuple(float(v) for v in vel) if all(math.isfinite(v) for v in vel) else None
    # "accept MAV_ESTIMATOR_TYPE_UNKNOWN for legacy support"; GPS, GPS_INS, LIDAR, AUTOPILOT: "unsupported"
    if msg.estimator_type not in (m.MAV_ESTIMATOR_TYPE_UNKNOWN, m.MAV_ESTIMATOR_TYPE_NAIVE,
                                  m.MAV_ESTIMATOR_TYPE_VISION, m.MAV_ESTIMATOR_TYPE_VIO):
        return None
    return Px4Odom(position, variance, q, q_var, velocity, int(msg.quality))  # type: ignore[arg-type]


def _dcm(q: Any) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _qmul(a: Any, b: Any) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def px4_ekf2_ev_height(odom: Px4Odom, ekf_q: Any = (1.0, 0.0, 0.0, 0.0), evp_noise_m: float = 0.1,
                       gps_hgt_noise_m: float | None = None, ev_qmin: int = EKF2_EV_QMIN) -> tuple[float, float] | None:
    """EKF2's external-vision height with EKF2_EV_NOISE_MD 0 (the message's variances), EKF2_EV_CTRL 2
    (no EV yaw), the EKF's own attitude ``ekf_q``. Returns (z, observation variance), None if refused.

    src/modules/ekf2/EKF/aid_sources/external_vision/: ev_control.cpp refuses a quality below
    EKF2_EV_QMIN (``ev_qmin``; only when it is > 0) and, for a finite EV quaternion, feeds the attitude error
    q_ekf * q_ev^-1 to ``_ev_q_error_filt`` (updateEvAttitudeErrorFilter; never initialised by a NaN
    quaternion). ev_height_control.cpp, without EV yaw: once that filter holds a rotation R, the position
    and its covariance are rotated, pos_cov = R diag(var) Rᵀ, and pos_cov(2,2) is raised to the larger
    of the roll and pitch variances; then variance = max(pos_cov(2,2), EKF2_EVP_NOISE², 0.01²), and
    max(., EKF2_GPS_P_NOISE²) while GPS height is fused too (``gps_hgt_noise_m``)."""
    if (ev_qmin > 0 and odom.quality < ev_qmin) or odom.position is None:
        return None
    pos = np.array(odom.position)
    cov = np.diag(odom.position_variance)
    if odom.q is not None:  # the attitude error filter holds a rotation (here: settled on this sample's)
        q_ev = np.array(odom.q) / np.linalg.norm(odom.q)
        r = _dcm(_qmul(np.asarray(ekf_q, dtype=float), q_ev * np.array([1.0, -1.0, -1.0, -1.0])))
        pos, cov = r @ pos, r @ cov @ r.T
        cov[2, 2] = max(cov[2, 2], odom.orientation_variance[0], odom.orientation_variance[1])
    var = max(float(cov[2, 2]), evp_noise_m**2, 0.01**2)
    if gps_hgt_noise_m is not None:
        var = max(var, gps_hgt_noise_m**2)
    if not (math.isfinite(var) and math.isfinite(pos[2])):
        return None
    return float(pos[2]), var


# --- the tests ---------------------------------------------------------------------------------------------


def cfg(**kw: Any) -> MavlinkConfig:
    kw.setdefault("system_id", SYS)
    return MavlinkConfig(**kw)


def navigate(r: Any, sol: Any, seconds: float, alt: float = HOME_M + 3.0, t0_s: float = 1.0) -> list[Any]:
    r.comp.publish(sol(t_s=t0_s, alt_m=HOME_M))
    out = r.tick()
    for i in range(round(seconds / 0.01)):
        r.comp.publish(sol(t_s=t0_s + (i + 1) * 0.01, alt_m=alt, alt_std_m=0.6, roll_rad=0.1, pitch_rad=-0.05))
        out.extend(r.tick())
    return out


def test_ardupilot_profile_is_accepted_with_the_height_and_its_error(rig: Any, sol: Any, pick: Any) -> None:
    r = rig(cfg(profile="ardupilot"))
    assert r.comp.rate_hz("odometry") == 30.0
    odo = pick(navigate(r, sol, 1.0), "ODOMETRY")
    assert 28 <= len(odo) <= 32  # 30 Hz of sample time
    got = ardupilot_handle_odometry(odo[-1])
    assert got is not None
    assert got.pos_ned_m[2] == pytest.approx(-3.0, abs=1e-4) and got.pos_ned_m[:2] == (0.0, 0.0)
    # one error for all axes from the cube root of the squared variances: finite, not the clamp of 100 m
    assert VISO_POS_M_NSE <= got.pos_err_m < 2.0
    assert abs(sum(v * v for v in got.quat) - 1.0) < 1e-6 and not got.vel_fused
    assert odo[-1].quality > 0 and odo[-1].reset_counter == 1


def test_ardupilot_drops_the_gcs_form(rig: Any, sol: Any, pick: Any) -> None:
    """The oracle can fail: today's ground-station ODOMETRY (LOCAL_FRD child frame, x = y = NaN) is dropped."""
    r = rig(cfg(rates=StreamRates(odometry=30.0)))
    odo = pick(navigate(r, sol, 0.2), "ODOMETRY")
    assert odo and ardupilot_handle_odometry(odo[-1]) is None
    assert px4_handle_message_odometry(odo[-1]) is None  # GPS_INS: "unsupported"


def test_ardupilot_vision_position_estimate_option(rig: Any, sol: Any, pick: Any) -> None:
    r = rig(cfg(profile="ardupilot", ardupilot_message="vision_position_estimate"))
    assert r.comp.rate_hz("vision_position_estimate") == 30.0 and r.comp.rate_hz("odometry") == 0.0
    out = navigate(r, sol, 0.5)
    vpe = pick(out, "VISION_POSITION_ESTIMATE")
    assert vpe and not pick(out, "ODOMETRY")
    got = ardupilot_handle_vision_position_estimate(vpe[-1])
    assert got is not None and got.pos_ned_m[2] == pytest.approx(-3.0, abs=1e-4)
    assert vpe[-1].roll == pytest.approx(0.1) and vpe[-1].yaw == 0.0 and vpe[-1].reset_counter == 1


def test_px4_profile_reaches_ekf2_with_the_messages_variance(rig: Any, sol: Any, pick: Any) -> None:
    r = rig(cfg(profile="px4"))
    odo = pick(navigate(r, sol, 1.0), "ODOMETRY")
    assert 28 <= len(odo) <= 32
    got = px4_handle_message_odometry(odo[-1])
    assert got is not None and got.position is not None
    assert got.velocity is None  # vz alone cannot be fused: NaN, not a made-up horizontal velocity
    assert got.position_variance[0] >= 1e5  # x = y = 0 told as unknown horizontally
    # EKF2's own tilt differs from hilnav's (roll 0.1, pitch -0.05 rad) by up to a few degrees in flight:
    # the height must be fused at σz² whatever the mismatch (issue 28: it was fused at 1e6 m²)
    for roll_deg, pitch_deg in ((0.0, 0.0), (5.73, -2.86), (6.7, -2.0), (0.0, 3.0), (-10.0, 10.0)):
        ekf_q = encode.tilt_quaternion(math.radians(roll_deg), math.radians(pitch_deg))
        z, var = px4_ekf2_ev_height(got, ekf_q) or (math.nan, math.nan)
        assert z == pytest.approx(-3.0, abs=1e-4)
        assert var == pytest.approx(0.6**2, rel=1e-5)  # σz², not EKF2_EVP_NOISE nor an attitude variance
    # the floors EKF2 puts under it, which the docs' parameters keep below σz²
    assert px4_ekf2_ev_height(got, evp_noise_m=0.8)[1] == pytest.approx(0.64)  # type: ignore[index]
    assert px4_ekf2_ev_height(got, gps_hgt_noise_m=0.7)[1] == pytest.approx(0.49)  # type: ignore[index]


def test_px4_odometry_fields_ekf2_reads(rig: Any, sol: Any, pick: Any) -> None:
    """The fields of the px4 form that decide what EKF2 does with it (the README of ../shared/px4sitl has the
    reading): q NaN, so the receiver takes no attitude variance and EKF2's EV rotation filter never starts;
    σz² at the z diagonal entry (11) of the row-major upper triangle, the x and y diagonals (0, 6) large."""
    r = rig(cfg(profile="px4"))
    (o, *_) = pick(navigate(r, sol, 0.1), "ODOMETRY")[-1:]
    assert all(math.isnan(v) for v in o.q)
    assert (o.frame_id, o.child_frame_id, o.estimator_type) == (
        m.MAV_FRAME_LOCAL_FRD, m.MAV_FRAME_LOCAL_FRD, m.MAV_ESTIMATOR_TYPE_VISION)
    assert encode.COV_DIAGONAL == (0, 6, 11, 15, 18, 20)
    assert o.pose_covariance[11] == pytest.approx(0.6**2, rel=1e-6)
    assert o.pose_covariance[0] == o.pose_covariance[6] == encode.HORIZONTAL_VARIANCE_M2
    off_diagonal = [v for i, v in enumerate(o.pose_covariance) if i not in encode.COV_DIAGONAL]
    assert off_diagonal == [0.0] * 15  # no cross-covariance moves variance between the axes
    assert (o.x, o.y) == (0.0, 0.0) and math.isnan(o.velocity_covariance[0])
    odom = px4_handle_message_odometry(o)
    assert odom is not None and odom.q is None and all(math.isnan(v) for v in odom.orientation_variance)


def test_withheld_solution_goes_out_as_failed_and_is_refused(rig: Any, sol: Any, pick: Any) -> None:
    for profile in ("px4", "ardupilot"):
        r = rig(cfg(profile=profile))
        navigate(r, sol, 0.2)
        r.comp.set_health(Health(booting=False, navigating=False, nav_lost_reason="IMU lost"))
        odo = pick(r.run(1.0), "ODOMETRY")  # no new solution: paced by the clock
        assert 25 <= len(odo) <= 32 and all(o.quality == -1 for o in odo)
        if profile == "px4":
            got = px4_handle_message_odometry(odo[-1])
            assert got is not None and px4_ekf2_ev_height(got) is None  # EKF2_EV_QMIN 1 (docs/service.md)
            assert px4_ekf2_ev_height(got, ev_qmin=0) is not None  # PX4's default 0 switches the check off
        else:
            assert ardupilot_handle_odometry(odo[-1]) is None


def test_quality_follows_the_filters_health(sol: Any) -> None:
    assert encode.quality(sol(alt_std_m=0.3)) == 100
    assert encode.quality(sol(alt_std_m=1.0)) == 50
    assert encode.quality(sol(alt_std_m=1.0, alt_innov_ratio=4.0)) == 25
    assert encode.quality(sol(alt_std_m=1e6)) == 1  # never 0 ("unknown") while navigating
    assert encode.quality(sol(alt_std_m=math.nan)) == -1


def test_tilt_quaternion_rotates_body_to_level() -> None:
    roll, pitch = 0.3, -0.2
    w, x, y, z = encode.tilt_quaternion(roll, pitch)
    # the rotation matrix of q applied to body z must equal R_y(pitch) R_x(roll) e_z
    r_q = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    r_e = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    assert np.allclose(r_q, r_e, atol=1e-12)


def test_reset_counter_counts_every_rezero_across_restarts(rig: Any, sol: Any, pick: Any, tmp_path: Any) -> None:
    seen = []
    for _ in range(3):
        r = rig(cfg(profile="px4", state_dir=str(tmp_path)))
        odo = pick(navigate(r, sol, 0.1), "ODOMETRY")
        r.comp.rezero()  # a simulator reset: the next solution is a new home
        odo += pick(navigate(r, sol, 0.1, t0_s=5.0), "ODOMETRY")
        r.comp.close()
        seen.append(sorted({o.reset_counter for o in odo}))
    assert seen == [[1, 2], [3, 4], [5, 6]]
    assert PersistentState.load(str(tmp_path)).reset_counter == 6


def test_set_message_interval_moves_the_output_grid_or_is_refused(rig: Any, sol: Any, pick: Any) -> None:
    r = rig(cfg(profile="px4"))
    assert r.comp.output_period_s() == pytest.approx(1 / 60)  # 20 Hz ALTITUDE and 30 Hz ODOMETRY: 60 Hz grid
    r.send(m.MAVLink_command_long_message(SYS, 191, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 331, 20000, 0, 0, 0, 0, 0))
    (ack,) = pick(r.tick(), "COMMAND_ACK")
    assert ack.result == m.MAV_RESULT_ACCEPTED and r.comp.rate_hz("odometry") == 50.0
    assert r.comp.output_period_s() == pytest.approx(1 / 100)  # 20 and 50 Hz: a 100 Hz grid
    r.send(m.MAVLink_command_long_message(SYS, 191, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 331, 1000, 0, 0, 0, 0, 0))
    (ack,) = pick(r.tick(), "COMMAND_ACK")  # 1000 Hz: refused, never ACKed and ignored
    assert ack.result == m.MAV_RESULT_DENIED and r.comp.rate_hz("odometry") == 50.0


def test_grid_rates() -> None:
    assert grid_hz([]) == 20.0
    assert grid_hz([20.0, 20.0]) == 20.0
    assert grid_hz([20.0, 30.0]) == 60.0
    assert grid_hz([5.0]) == 20.0
    assert grid_hz([30.0, 100.0]) == 100.0  # no common multiple within 100 Hz: the fastest
    assert grid_hz([50.0, 0.0]) == 50.0
