"""Units and signs of every encoded message against hand-computed values, checked on the wire."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hilnav.samples import PHASE_ALIGN, BaroSample, GpsFix, ImuSample
from hilnav.telemetry import encode
from hilnav.telemetry.health import Health, SensorHealth
from hilnav.telemetry.mav import mavlink

HOME_M = 500.0


def wire(gcs_cls: Any, msg: Any) -> Any:
    """Pack with one MAVLink object and parse with another: what a receiver really sees."""
    tx = gcs_cls(1, 191)
    rx = gcs_cls()
    (out,) = rx.parse([tx.pack(msg)])
    return out


def test_altitude_fields(sol: Any, gcs_cls: Any) -> None:
    m = wire(gcs_cls, encode.altitude(sol(), HOME_M))
    assert m.get_type() == "ALTITUDE"
    assert m.time_usec == 10_000_000
    assert m.altitude_amsl == pytest.approx(512.25)
    assert m.altitude_monotonic == pytest.approx(498.0)
    assert m.altitude_local == pytest.approx(12.25)
    assert m.altitude_relative == pytest.approx(12.25)
    assert m.altitude_terrain < -1000.0  # "smaller than -1000: unknown"
    assert m.bottom_clearance < 0.0


def test_local_position_ned_is_down_positive(sol: Any, gcs_cls: Any) -> None:
    m = wire(gcs_cls, encode.local_position_ned(sol(), HOME_M))
    assert m.time_boot_ms == 10_000
    assert m.z == pytest.approx(-12.25)  # 12.25 m above home is z = -12.25 in NED
    assert m.vz == pytest.approx(-1.5)  # climbing at 1.5 m/s is vz_down = -1.5
    assert math.isnan(m.x) and math.isnan(m.vx)


def test_odometry_frames_and_vertical_variances(sol: Any, gcs_cls: Any) -> None:
    m = wire(gcs_cls, encode.odometry(sol(), HOME_M))
    assert (m.frame_id, m.child_frame_id) == (mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_FRAME_LOCAL_FRD)
    assert m.z == pytest.approx(-12.25)
    assert m.vz == pytest.approx(-1.5)
    assert m.pose_covariance[11] == pytest.approx(0.4**2)
    assert m.velocity_covariance[11] == pytest.approx(0.05**2)
    # entry 0 must not be NaN (that would mark the whole matrix unknown); unknown axes are infinite
    assert math.isinf(m.pose_covariance[0]) and math.isinf(m.pose_covariance[6])
    assert m.pose_covariance[1] == 0.0
    assert math.isnan(m.q[0])
    assert m.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_GPS_INS


def test_covariance_diagonal_indices() -> None:
    # row-major upper triangle of a 6x6: row r starts after 6 + 5 + ... entries
    assert encode.COV_DIAGONAL == (0, 6, 11, 15, 18, 20)
    assert encode.COV_Z_INDEX == 11


def test_estimator_status_flags(sol: Any, gcs_cls: Any) -> None:
    m = wire(gcs_cls, encode.estimator_status(sol()))
    assert m.flags == mavlink.ESTIMATOR_VELOCITY_VERT | mavlink.ESTIMATOR_POS_VERT_ABS == 36
    assert m.pos_vert_ratio == pytest.approx(0.3)
    assert m.pos_vert_accuracy == pytest.approx(0.4)
    assert wire(gcs_cls, encode.estimator_status(sol(phase=PHASE_ALIGN))).flags == 0


def test_global_position_int_integer_units(sol: Any, gcs_cls: Any) -> None:
    m = wire(gcs_cls, encode.global_position_int(sol(), HOME_M))
    assert (m.lat, m.lon) == (452_500_000, -75_000_000)
    assert m.alt == 512_250  # mm MSL
    assert m.relative_alt == 12_250  # mm above home
    assert m.vz == -150  # cm/s, down positive
    assert m.hdg == 65535  # unknown
    unknown = wire(gcs_cls, encode.global_position_int(sol(lat_deg=math.nan, lon_deg=math.nan), HOME_M))
    assert (unknown.lat, unknown.lon) == (0, 0)


def test_vfr_hud_climb_is_up_positive(sol: Any, gcs_cls: Any) -> None:
    m = wire(gcs_cls, encode.vfr_hud(sol()))
    assert m.alt == pytest.approx(512.25)
    assert m.climb == pytest.approx(1.5)


def test_named_values_carry_gains(sol: Any, gcs_cls: Any) -> None:
    msgs = [wire(gcs_cls, m) for m in encode.named_value_floats(sol())]
    values = {m.name: m.value for m in msgs}
    assert values["C1"] == pytest.approx(0.04)
    assert values["C2"] == pytest.approx(8e-4)
    assert values["C3"] == pytest.approx(1.25e-6)
    assert values["VZ_STD"] == pytest.approx(0.05)
    assert values["GPS_VALID"] == 1.0
    assert all(len(name) <= 10 for name in values)


def test_raw_streams(gcs_cls: Any) -> None:
    p = wire(gcs_cls, encode.scaled_pressure(BaroSample(t_s=2.5, pressure_pa=95461.3, temp_c=23.45, alt_m=500.0)))
    assert p.press_abs == pytest.approx(954.613, abs=1e-3)  # hPa
    assert p.temperature == 2345  # cdegC
    assert p.time_boot_ms == 2500
    imu = wire(gcs_cls, encode.highres_imu(ImuSample(3.0, 0.1, -0.2, -9.81, 0.01, 0.02, -0.03, temp_c=31.0)))
    assert imu.zacc == pytest.approx(-9.81)
    assert imu.zgyro == pytest.approx(-0.03)
    assert imu.fields_updated == 0x3F | 0x1000
    assert wire(gcs_cls, encode.highres_imu(ImuSample(3.0, 0, 0, -9.81, 0, 0, 0))).fields_updated == 0x3F
    fix = GpsFix(t_s=4.0, fix_type=3, alt_msl_m=512.3, vn_mps=3.0, ve_mps=4.0, num_sv=9, hdop=0.9, alt_std_m=1.5)
    g = wire(gcs_cls, encode.gps_raw_int(fix))
    assert (g.fix_type, g.alt, g.vel, g.eph, g.satellites_visible, g.v_acc) == (3, 512_300, 500, 90, 9, 1500)
    assert (g.lat, g.lon) == (0, 0)  # NaN position: "no position"
    assert g.epv == 65535  # VDOP unknown


def test_heartbeat_identity(gcs_cls: Any) -> None:
    onboard = wire(gcs_cls, encode.heartbeat("onboard", mavlink.MAV_STATE_ACTIVE))
    assert (onboard.type, onboard.autopilot, onboard.system_status) == (18, 8, 4)
    bench = wire(gcs_cls, encode.heartbeat("bench", mavlink.MAV_STATE_BOOT))
    assert (bench.type, bench.autopilot, bench.system_status) == (0, 0, 1)


def test_sys_status_bitmaps(gcs_cls: Any) -> None:
    h = Health(
        imu=SensorHealth(True, True, True, 3),
        baro=SensorHealth(True, True, False, 70000),
        gps=SensorHealth(False, False, False),
        navigating=True,
        booting=False,
    )
    m = wire(gcs_cls, encode.sys_status(h, errors_comm=5, drop_rate_comm_pct=1.5))
    ahrs = mavlink.MAV_SYS_STATUS_AHRS
    assert m.onboard_control_sensors_present == 0x3 | 0x8 | ahrs
    assert m.onboard_control_sensors_enabled == 0x3 | 0x8 | ahrs
    assert m.onboard_control_sensors_health == 0x3 | ahrs
    assert (m.errors_count1, m.errors_count2, m.errors_comm, m.drop_rate_comm) == (3, 65535, 5, 150)
    assert (m.voltage_battery, m.current_battery, m.battery_remaining) == (65535, -1, -1)


def test_system_status_from_health() -> None:
    ok = SensorHealth(True, True, True)
    assert Health().system_status == mavlink.MAV_STATE_BOOT
    fine = Health(imu=ok, baro=ok, gps=ok, navigating=True, booting=False)
    assert fine.system_status == mavlink.MAV_STATE_ACTIVE
    lost_gps = Health(imu=ok, baro=ok, gps=SensorHealth(True, True, False), navigating=True, booting=False)
    assert lost_gps.system_status == mavlink.MAV_STATE_CRITICAL
    gone_baro = Health(imu=ok, baro=SensorHealth(False, True, False), gps=ok, navigating=True, booting=False)
    assert gone_baro.system_status == mavlink.MAV_STATE_CRITICAL
    withheld = Health(imu=ok, baro=ok, gps=ok, navigating=True, booting=False, nav_lost_reason="baro stale")
    assert withheld.system_status == mavlink.MAV_STATE_CRITICAL
    disabled_gps = Health(imu=ok, baro=ok, gps=SensorHealth(True, False, False), navigating=True, booting=False)
    assert disabled_gps.system_status == mavlink.MAV_STATE_ACTIVE


def test_out_of_range_values_are_clamped_not_raised(sol: Any, gcs_cls: Any) -> None:
    wild = sol(alt_m=1e12, vz_down_mps=-1e9, lat_deg=1e9, t_s=-5.0)
    g = wire(gcs_cls, encode.global_position_int(wild, HOME_M))
    assert g.alt == 2**31 - 1 and g.vz == -(2**15) and g.time_boot_ms == 0
    inf = wire(gcs_cls, encode.global_position_int(sol(alt_m=math.inf, vz_down_mps=math.nan), HOME_M))
    assert inf.alt == 2**31 - 1 and inf.vz == 0
    assert encode.time_boot_ms(2**32 / 1000.0 + 1.0) == 1000  # wraps as uint32, like the definition
