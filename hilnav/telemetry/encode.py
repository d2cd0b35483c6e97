"""NavSolution, samples and health -> MAVLink 2 message objects. Pure: no sockets, no clock, no state.

Units and signs are those of the message definitions (pymavlink common.xml; summary in
reference/mavlink.md §2): NED velocities are down-positive, VFR_HUD.climb and altitudes up-positive,
integer fields in mm, cm/s, degE7, cdeg. A value the vehicle does not know goes out as the field's
documented "unknown" value where the definition has one, NaN in float fields otherwise.

Times: ``t_s`` of a sample/solution is seconds on the monotonic clock the sources stamp with (boot
relative on Linux, virtual time in simulation); it becomes ``time_usec`` and ``time_boot_ms`` unchanged,
so a receiver on the same clock can measure latency.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hilnav.samples import PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution
from hilnav.telemetry.health import Health
from hilnav.telemetry.mav import mavlink

NAN = math.nan
UINT16_MAX = 0xFFFF
#: ALTITUDE.altitude_terrain: "values smaller than -1000 should be interpreted as unknown"
ALTITUDE_TERRAIN_UNKNOWN_M = -1001.0
#: ALTITUDE.bottom_clearance: "a negative value indicates no measurement available"
BOTTOM_CLEARANCE_NONE_M = -1.0
#: MAV_PARAM_TYPE_REAL32, the only parameter type used (mavlink.md §1: integer types are mis-encoded by GCSs)
PARAM_TYPE_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
#: index of the z (and vz) variance in a row-major upper triangle of a 6x6 covariance: rows 0 and 1 hold
#: 6 + 5 entries, so the diagonal of row 2 is entry 11 (ODOMETRY pose_covariance / velocity_covariance)
COV_Z_INDEX = 11
#: the diagonal entries of such a triangle: row r starts at 6r - r(r-1)/2
COV_DIAGONAL = tuple(6 * r - r * (r - 1) // 2 for r in range(6))


# --- field helpers -----------------------------------------------------------------------------------


def time_usec(t_s: float) -> int:
    """Sample time as a uint64 microsecond count (never negative)."""
    if not math.isfinite(t_s) or t_s <= 0.0:
        return 0
    return min(round(t_s * 1e6), 2**64 - 1)


def time_boot_ms(t_s: float) -> int:
    """Sample time as the uint32 millisecond count of *_boot_ms fields (wraps after 49.7 days, as defined)."""
    if not math.isfinite(t_s) or t_s <= 0.0:
        return 0
    return int(t_s * 1000.0) % 2**32


def _int_field(value: float, lo: int, hi: int, unknown: int) -> int:
    """Round into an integer field's range; NaN becomes the field's "unknown" value."""
    if not math.isfinite(value):
        if math.isnan(value):
            return unknown
        return hi if value > 0 else lo
    return max(lo, min(hi, round(value)))


def _i32(value: float, unknown: int = 0) -> int:
    return _int_field(value, -(2**31), 2**31 - 1, unknown)


def _i16(value: float, unknown: int = 0) -> int:
    return _int_field(value, -(2**15), 2**15 - 1, unknown)


def _u16(value: float, unknown: int = UINT16_MAX) -> int:
    return _int_field(value, 0, UINT16_MAX, unknown)


def _deg_e7(deg: float) -> int:
    # lat = lon = 0 is the definitions' "no position"
    return _i32(deg * 1e7, unknown=0) if math.isfinite(deg) else 0


def is_navigating(sol: NavSolution) -> bool:
    """A solution that may be streamed as the vehicle's altitude: in the nav phase and finite."""
    return sol.phase == PHASE_NAV and math.isfinite(sol.alt_m) and math.isfinite(sol.vz_down_mps)


# --- identity and health -----------------------------------------------------------------------------


def heartbeat(identity: str, system_status: int) -> mavlink.MAVLink_heartbeat_message:
    """HEARTBEAT #0. Onboard: ONBOARD_CONTROLLER + AUTOPILOT_INVALID, so no ground station mistakes it
    for a vehicle (mavlink.md §6.2). Bench: GENERIC type + GENERIC autopilot, so a ground station does."""
    if identity == "bench":
        mav_type, autopilot = mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_GENERIC
    else:
        mav_type, autopilot = mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID
    return mavlink.MAVLink_heartbeat_message(mav_type, autopilot, 0, 0, system_status, 3)


def sys_status(health: Health, errors_comm: int, drop_rate_comm_pct: float) -> mavlink.MAVLink_sys_status_message:
    """SYS_STATUS #1: sensor bitmaps; errors_count1..3 = IMU, baro, GPS error counts; no battery."""
    present, enabled, healthy = health.sensor_bitmaps()
    return mavlink.MAVLink_sys_status_message(
        present,
        enabled,
        healthy,
        0,  # load: not measured
        UINT16_MAX,  # voltage_battery: not sent by this component
        -1,  # current_battery: not measured
        -1,  # battery_remaining: not measured
        _u16(drop_rate_comm_pct * 100.0, unknown=0),  # c%
        _u16(errors_comm, unknown=0),
        _u16(health.imu.error_count, unknown=0),
        _u16(health.baro.error_count, unknown=0),
        _u16(health.gps.error_count, unknown=0),
        0,
    )


# --- the vertical solution ---------------------------------------------------------------------------


def altitude(sol: NavSolution, home_alt_m: float) -> mavlink.MAVLink_altitude_message:
    """ALTITUDE #141: amsl = fused altitude, monotonic = raw baro altitude (never reset), local and
    relative = above home (the first navigating altitude); no terrain or clearance knowledge."""
    rel = sol.alt_m - home_alt_m
    return mavlink.MAVLink_altitude_message(
        time_usec(sol.t_s),
        sol.baro_alt_m,
        sol.alt_m,
        rel,
        rel,
        ALTITUDE_TERRAIN_UNKNOWN_M,
        BOTTOM_CLEARANCE_NONE_M,
    )


def local_position_ned(sol: NavSolution, home_alt_m: float) -> mavlink.MAVLink_local_position_ned_message:
    """LOCAL_POSITION_NED #32, origin at home: z = -(alt - home) (down), vz = vz_down; x, y unknown."""
    return mavlink.MAVLink_local_position_ned_message(
        time_boot_ms(sol.t_s), NAN, NAN, -(sol.alt_m - home_alt_m), NAN, NAN, sol.vz_down_mps
    )


def _covariance(z_variance: float) -> list[float]:
    # Unknown states get an infinite variance rather than NaN: NaN in entry 0 would declare the
    # whole matrix unknown (ODOMETRY definition) and hide the one variance this estimator has.
    cov = [0.0] * 21
    for i in COV_DIAGONAL:
        cov[i] = math.inf
    cov[COV_Z_INDEX] = z_variance
    return cov


def odometry(sol: NavSolution, home_alt_m: float, reset_counter: int = 0) -> mavlink.MAVLink_odometry_message:
    """ODOMETRY #331 with the vertical variances at pose_covariance[11] / velocity_covariance[11].

    Frames: pose and velocity both MAV_FRAME_LOCAL_FRD (20), origin at home. The vertical axis of FRD
    is the down axis of NED; heading is unknown here, hence FRD rather than NED, and the velocity is
    in the same local frame because a body-frame velocity needs the horizontal velocity and yaw this
    component does not have. PX4 takes it (EKF2_EV_CTRL bit 2, vertical position); ArduPilot's ExtNav
    accepts only child frame BODY_FRD and will ignore it (mavlink.md §3).
    """
    return mavlink.MAVLink_odometry_message(
        time_usec(sol.t_s),
        mavlink.MAV_FRAME_LOCAL_FRD,
        mavlink.MAV_FRAME_LOCAL_FRD,
        NAN,
        NAN,
        -(sol.alt_m - home_alt_m),
        [NAN, NAN, NAN, NAN],  # q[0] NaN: no attitude (yaw unknown)
        NAN,
        NAN,
        sol.vz_down_mps,
        NAN,
        NAN,
        NAN,
        _covariance(sol.alt_std_m**2),
        _covariance(sol.vz_std_mps**2),
        reset_counter % 256,
        mavlink.MAV_ESTIMATOR_TYPE_GPS_INS,
        0,  # quality: unknown
    )


def estimator_status(sol: NavSolution) -> mavlink.MAVLink_estimator_status_message:
    """ESTIMATOR_STATUS #230: only the vertical channel is estimated; unused ratios are 0 (as PX4 sends
    for unused aiding sources) and the horizontal accuracy NaN."""
    flags = 0
    if is_navigating(sol):
        flags = mavlink.ESTIMATOR_VELOCITY_VERT | mavlink.ESTIMATOR_POS_VERT_ABS
    return mavlink.MAVLink_estimator_status_message(
        time_usec(sol.t_s), flags, 0.0, 0.0, sol.alt_innov_ratio, 0.0, 0.0, 0.0, NAN, sol.alt_std_m
    )


#: NAMED_VALUE_FLOAT diagnostics (names <= 10 chars): gains in force (1/s, 1/s², 1/s³), biases, the
#: innovation ratio, the vertical-velocity 1σ (no default stream carries it otherwise) and GPS validity
NAMED_VALUES: tuple[tuple[str, str], ...] = (
    ("C1", "c1"),
    ("C2", "c2"),
    ("C3", "c3"),
    ("ACC_BIAS", "accel_bias_mps2"),
    ("BARO_BIAS", "baro_bias_m"),
    ("ALT_INNOV", "alt_innov_ratio"),
    ("ALT_STD", "alt_std_m"),
    ("VZ_STD", "vz_std_mps"),
    ("GPS_VALID", "gps_valid"),
)


def named_value_floats(sol: NavSolution) -> list[mavlink.MAVLink_named_value_float_message]:
    """NAMED_VALUE_FLOAT #251, one message per entry of :data:`NAMED_VALUES`."""
    t_ms = time_boot_ms(sol.t_s)
    return [
        mavlink.MAVLink_named_value_float_message(t_ms, name.encode("ascii"), float(getattr(sol, attr)))
        for name, attr in NAMED_VALUES
    ]


def global_position_int(sol: NavSolution, home_alt_m: float) -> mavlink.MAVLink_global_position_int_message:
    """GLOBAL_POSITION_INT #33: alt mm MSL, relative_alt mm above home, vz cm/s down; no heading."""
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms(sol.t_s),
        _deg_e7(sol.lat_deg),
        _deg_e7(sol.lon_deg),
        _i32(sol.alt_m * 1000.0),
        _i32((sol.alt_m - home_alt_m) * 1000.0),
        0,
        0,
        _i16(sol.vz_down_mps * 100.0),
        UINT16_MAX,
    )


def vfr_hud(sol: NavSolution) -> mavlink.MAVLink_vfr_hud_message:
    """VFR_HUD #74: alt m MSL, climb m/s up-positive (= -vz_down, as ArduPilot sends it)."""
    return mavlink.MAVLink_vfr_hud_message(0.0, 0.0, 0, 0, sol.alt_m, -sol.vz_down_mps)


# --- raw sensor streams ------------------------------------------------------------------------------


def scaled_pressure(baro: BaroSample) -> mavlink.MAVLink_scaled_pressure_message:
    """SCALED_PRESSURE #29: press_abs hPa, temperature cdegC; no differential sensor."""
    return mavlink.MAVLink_scaled_pressure_message(
        time_boot_ms(baro.t_s), baro.pressure_pa / 100.0, 0.0, _i16(baro.temp_c * 100.0), 0
    )


# HIGHRES_IMU_UPDATED_FLAGS: accel x/y/z, gyro x/y/z, temperature
_HIGHRES_IMU_FIELDS = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20
_HIGHRES_IMU_TEMPERATURE = 0x1000


def highres_imu(imu: ImuSample) -> mavlink.MAVLink_highres_imu_message:
    """HIGHRES_IMU #105: body-frame specific force m/s² and rates rad/s; fields_updated says which are real."""
    fields = _HIGHRES_IMU_FIELDS | (_HIGHRES_IMU_TEMPERATURE if math.isfinite(imu.temp_c) else 0)
    return mavlink.MAVLink_highres_imu_message(
        time_usec(imu.t_s),
        imu.ax_mps2,
        imu.ay_mps2,
        imu.az_mps2,
        imu.gx_radps,
        imu.gy_radps,
        imu.gz_radps,
        NAN,
        NAN,
        NAN,
        NAN,
        NAN,
        NAN,
        imu.temp_c if math.isfinite(imu.temp_c) else 0.0,
        fields,
        0,
    )


def gps_raw_int(fix: GpsFix) -> mavlink.MAVLink_gps_raw_int_message:
    """GPS_RAW_INT #24: alt mm MSL, eph/epv = DOP x 100, vel cm/s ground speed, v_acc mm (0 = unknown)."""
    speed_mps = math.hypot(fix.vn_mps, fix.ve_mps)
    return mavlink.MAVLink_gps_raw_int_message(
        time_usec(fix.t_s),
        max(0, min(255, int(fix.fix_type))),
        _deg_e7(fix.lat_deg),
        _deg_e7(fix.lon_deg),
        _i32(fix.alt_msl_m * 1000.0),
        _u16(fix.hdop * 100.0),
        _u16(fix.vdop * 100.0),
        _u16(speed_mps * 100.0),
        UINT16_MAX,  # cog unknown
        max(0, min(254, int(fix.num_sv))),
        0,
        0,
        _int_field(fix.alt_std_m * 1000.0, 0, 2**32 - 1, 0),
        _int_field(fix.vz_std_mps * 1000.0, 0, 2**32 - 1, 0),
        0,
        0,
    )


# --- protocol replies --------------------------------------------------------------------------------


def param_value(param_id: str, value: float, count: int, index: int) -> mavlink.MAVLink_param_value_message:
    """PARAM_VALUE #22, always REAL32."""
    return mavlink.MAVLink_param_value_message(param_id.encode("ascii"), value, PARAM_TYPE_REAL32, count, index)


def command_ack(
    command: int, result: int, target_system: int, target_component: int
) -> mavlink.MAVLink_command_ack_message:
    """COMMAND_ACK #77 addressed to the sender of the command."""
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


def message_interval(message_id: int, interval_us: int) -> mavlink.MAVLink_message_interval_message:
    """MESSAGE_INTERVAL #244: interval µs, -1 = not sent."""
    return mavlink.MAVLink_message_interval_message(message_id, interval_us)


def timesync_reply(request_ts1: int, own_ns: int) -> mavlink.MAVLink_timesync_message:
    """TIMESYNC #111 answer: tc1 = our clock in ns, ts1 mirrors the request."""
    return mavlink.MAVLink_timesync_message(own_ns, request_ts1)


def mission_count_empty(
    target_system: int, target_component: int, mission_type: int
) -> mavlink.MAVLink_mission_count_message:
    """MISSION_COUNT #44 with count 0: the bench vehicle has no mission (ends QGC's connect sequence fast)."""
    return mavlink.MAVLink_mission_count_message(target_system, target_component, 0, mission_type)


def autopilot_version(uid: int) -> mavlink.MAVLink_autopilot_version_message:
    """AUTOPILOT_VERSION #148: capabilities float parameters, MAVLink 2, message intervals."""
    caps = (
        mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    )
    zeros8: Sequence[int] = [0] * 8
    return mavlink.MAVLink_autopilot_version_message(caps, 0, 0, 0, 0, zeros8, zeros8, zeros8, 0, 0, uid)
