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


#: ODOMETRY.quality: "-1 = odometry has failed, 0 = unknown/unset quality, 1 = worst quality, 100 = best"
QUALITY_FAILED = -1
#: the 1σ of the altitude at which quality is 100; it falls as 1/σ beyond (0.5 m: a baro-and-GPS fix)
QUALITY_FULL_STD_M = 0.5
#: an innovation outside 3σ (the last update's normalised innovation) halves the quality
QUALITY_INNOV_RATIO = 3.0
#: the horizontal variance sent with x = y = 0 where the autopilot takes one variance per axis (PX4):
#: (1 km)², finite so that PX4 keeps the message's variances instead of its own noise parameter
HORIZONTAL_VARIANCE_M2 = 1.0e6


def quality(sol: NavSolution) -> int:
    """ODOMETRY.quality from the filter's health: 100 at 1σ <= 0.5 m, falling as 1/σ (50 at 1 m, 10 at 5 m),
    halved while the last vertical innovation lies outside 3σ; never 0 (which means "unknown")."""
    std = sol.alt_std_m
    if not math.isfinite(std) or std <= 0.0:
        return QUALITY_FAILED
    q = 100.0 * min(1.0, QUALITY_FULL_STD_M / std)
    if sol.alt_innov_ratio > QUALITY_INNOV_RATIO:
        q *= 0.5
    return max(1, min(100, round(q)))


def tilt_quaternion(roll_rad: float, pitch_rad: float) -> list[float]:
    """The attitude quaternion (w, x, y, z; body FRD to local frame) of roll and pitch with yaw 0: the
    Z-Y-X Euler rotation with ψ = 0. Non-finite angles give the null rotation (a level vehicle)."""
    if not (math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
        return [1.0, 0.0, 0.0, 0.0]
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    cp, sp = math.cos(pitch_rad / 2.0), math.sin(pitch_rad / 2.0)
    return [cr * cp, sr * cp, cr * sp, -sr * sp]


def _covariance(z_variance: float, horizontal_variance: float = math.inf) -> list[float]:
    # Unknown states get an infinite variance rather than NaN: NaN in entry 0 would declare the
    # whole matrix unknown (ODOMETRY definition) and hide the one variance this estimator has.
    cov = [0.0] * 21
    for i in COV_DIAGONAL:
        cov[i] = math.inf
    cov[COV_DIAGONAL[0]] = cov[COV_DIAGONAL[1]] = horizontal_variance
    cov[COV_Z_INDEX] = z_variance
    return cov


def _autopilot_covariance(z_variance: float, horizontal_variance: float) -> list[float]:
    """Pose covariance for an autopilot: x, y, z variances on the diagonal, the attitude's unknown (NaN
    would void the matrix, infinity overflows float math): a large finite value, the rest 0."""
    cov = [0.0] * 21
    cov[COV_DIAGONAL[0]] = cov[COV_DIAGONAL[1]] = horizontal_variance
    cov[COV_Z_INDEX] = z_variance
    for i in COV_DIAGONAL[3:]:
        cov[i] = HORIZONTAL_VARIANCE_M2
    return cov


def odometry(sol: NavSolution, home_alt_m: float, reset_counter: int = 0) -> mavlink.MAVLink_odometry_message:
    """ODOMETRY #331 for a ground station (profile "gcs"), vertical variances at covariance[11].

    Frames: pose and velocity both MAV_FRAME_LOCAL_FRD (20), origin at home; x, y and the attitude
    unknown (NaN), their variances infinite. No autopilot takes this form: use a profile for them.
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
        quality(sol),
    )


def autopilot_odometry(
    profile: str, sol: NavSolution, home_alt_m: float, reset_counter: int, failed: bool = False
) -> mavlink.MAVLink_odometry_message:
    """ODOMETRY #331 in the form an autopilot's external-navigation input accepts (docs/service.md).

    Both: x = y = 0 (finite; the autopilot's EKF is told to use only the height), z = -(alt - home) down,
    σz² at pose_covariance[11], velocity NaN (neither can fuse a vertical velocity alone from ODOMETRY:
    both need all three components), quality from the filter's health, -1 (failed) when ``failed`` (the
    solution is withheld), reset_counter per re-zero.

    ``ardupilot`` (GCS_Common.cpp handle_odometry): frame_id LOCAL_FRD, child_frame_id BODY_FRD, one
    error for all three axes (cube root of the sum of the squared diagonal), so x and y carry σz² too
    and EK3_SRC1_POSXY must not be 6; the attitude quaternion of the tilt with yaw 0.
    ``px4`` (mavlink_receiver.cpp handle_message_odometry): estimator_type VISION (GPS_INS is refused as
    unsupported), frame LOCAL_FRD, per-axis variances, so x and y carry (1 km)² and EKF2_EV_CTRL = 2
    fuses only the vertical position; q NaN (no attitude). A finite q makes the receiver take the
    attitude variances (entries 15, 18, 20), which EKF2's EV height control (ev_height_control.cpp)
    puts under the height's variance as a floor, and it starts EKF2's EV-to-EKF rotation filter
    (ev_control.cpp updateEvAttitudeErrorFilter), which turns part of the horizontal variance into
    height variance at any tilt mismatch; with q NaN neither happens and the height is fused at σz²
    (floored at EKF2_EVP_NOISE², and at EKF2_GPS_P_NOISE² while GPS height is fused too).
    """
    z_var = sol.alt_std_m**2
    if profile == "ardupilot":
        child, horizontal = mavlink.MAV_FRAME_BODY_FRD, z_var
        q = tilt_quaternion(sol.roll_rad, sol.pitch_rad)
    elif profile == "px4":
        child, horizontal = mavlink.MAV_FRAME_LOCAL_FRD, HORIZONTAL_VARIANCE_M2
        q = [NAN, NAN, NAN, NAN]
    else:
        raise ValueError(f"no autopilot profile {profile!r}")
    return mavlink.MAVLink_odometry_message(
        time_usec(sol.t_s),
        mavlink.MAV_FRAME_LOCAL_FRD,
        child,
        0.0,
        0.0,
        -(sol.alt_m - home_alt_m),
        q,
        NAN,
        NAN,
        NAN,
        NAN,
        NAN,
        NAN,
        _autopilot_covariance(z_var, horizontal),
        [NAN] + [0.0] * 20,  # velocity unknown: NaN in entry 0 (ODOMETRY definition)
        reset_counter % 256,
        mavlink.MAV_ESTIMATOR_TYPE_VISION,
        QUALITY_FAILED if failed else quality(sol),
    )


def vision_position_estimate(
    sol: NavSolution, home_alt_m: float, reset_counter: int
) -> mavlink.MAVLink_vision_position_estimate_message:
    """VISION_POSITION_ESTIMATE #102 for ArduPilot (GCS_Common.cpp handle_vision_position_estimate):
    x = y = 0, z down from home, roll and pitch of the tilt, yaw 0, the x/y/z variances σz² (ArduPilot
    takes one error for all axes from them), reset_counter per re-zero. It has no quality field: while
    the solution is withheld nothing is sent."""
    z_var = sol.alt_std_m**2
    roll = sol.roll_rad if math.isfinite(sol.roll_rad) else 0.0
    pitch = sol.pitch_rad if math.isfinite(sol.pitch_rad) else 0.0
    return mavlink.MAVLink_vision_position_estimate_message(
        time_usec(sol.t_s), 0.0, 0.0, -(sol.alt_m - home_alt_m), roll, pitch, 0.0,
        _autopilot_covariance(z_var, z_var), reset_counter % 256,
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


def _gps_fields(fix: GpsFix) -> tuple[int, ...]:
    """The fields GPS_RAW_INT and HIL_GPS share, in their order: time_usec, fix_type, lat, lon (degE7),
    alt (mm MSL), eph, epv (DOP x 100, UINT16_MAX unknown), vel (ground speed cm/s)."""
    speed_mps = math.hypot(fix.vn_mps, fix.ve_mps)
    return (time_usec(fix.t_s), max(0, min(255, int(fix.fix_type))), _deg_e7(fix.lat_deg), _deg_e7(fix.lon_deg),
            _i32(fix.alt_msl_m * 1000.0), _u16(fix.hdop * 100.0), _u16(fix.vdop * 100.0), _u16(speed_mps * 100.0))


def gps_raw_int(fix: GpsFix) -> mavlink.MAVLink_gps_raw_int_message:
    """GPS_RAW_INT #24: alt mm MSL, eph/epv = DOP x 100, vel cm/s ground speed, v_acc mm (0 = unknown)."""
    return mavlink.MAVLink_gps_raw_int_message(
        *_gps_fields(fix),
        UINT16_MAX,  # cog unknown
        max(0, min(254, int(fix.num_sv))),
        0,
        0,
        _int_field(fix.alt_std_m * 1000.0, 0, 2**32 - 1, 0),
        _int_field(fix.vz_std_mps * 1000.0, 0, 2**32 - 1, 0),
        0,
        0,
    )


# --- HIL out: the simulated sensors for a second hilnav or an autopilot in HITL mode ----------------------

#: HIL_SENSOR.fields_updated bits (HIL_SENSOR_UPDATED_FLAGS)
HIL_IMU_FIELDS = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20
HIL_TEMPERATURE = 0x1000
HIL_BARO_FIELDS = mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT | HIL_TEMPERATURE
#: "Full reset of attitude/position/velocities/etc was performed in sim" (bit 31)
HIL_SENSOR_RESET = 1 << 31


def hil_sensor(imu: ImuSample) -> mavlink.MAVLink_hil_sensor_message:
    """HIL_SENSOR #107 of an IMU sample: body-FRD specific force m/s² and rates rad/s at its time;
    fields_updated = the six accel/gyro bits (and temperature when known)."""
    temp_ok = math.isfinite(imu.temp_c)
    return mavlink.MAVLink_hil_sensor_message(
        time_usec(imu.t_s), imu.ax_mps2, imu.ay_mps2, imu.az_mps2, imu.gx_radps, imu.gy_radps, imu.gz_radps,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, imu.temp_c if temp_ok else 0.0,
        HIL_IMU_FIELDS | (HIL_TEMPERATURE if temp_ok else 0), 0,
    )


def hil_sensor_baro(baro: BaroSample) -> mavlink.MAVLink_hil_sensor_message:
    """HIL_SENSOR #107 of a baro sample: abs_pressure hPa, pressure_alt m, temperature °C at its time."""
    return mavlink.MAVLink_hil_sensor_message(
        time_usec(baro.t_s), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        baro.pressure_pa / 100.0, 0.0, baro.alt_m, baro.temp_c, HIL_BARO_FIELDS, 0,
    )


#: HIL_GPS vn/ve/vd have no "unknown" value in the definition; hilnav sends INT16_MIN (-327.68 m/s, no
#: vehicle's) for a velocity the receiver does not give (NMEA has no vertical velocity), and reads it so
HIL_VEL_UNKNOWN = -(2**15)


def hil_gps(fix: GpsFix) -> mavlink.MAVLink_hil_gps_message:
    """HIL_GPS #113: alt mm MSL, eph/epv = DOP x 100 (UINT16_MAX unknown), velocities cm/s (vd down;
    :data:`HIL_VEL_UNKNOWN` when not known), at the fix's time."""
    return mavlink.MAVLink_hil_gps_message(
        *_gps_fields(fix),
        _i16(fix.vn_mps * 100.0, HIL_VEL_UNKNOWN),
        _i16(fix.ve_mps * 100.0, HIL_VEL_UNKNOWN),
        _i16(fix.vz_down_mps * 100.0, HIL_VEL_UNKNOWN),
        UINT16_MAX,
        max(0, min(254, int(fix.num_sv))),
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


def command_long(
    target_system: int, target_component: int, command: int, *params: float
) -> mavlink.MAVLink_command_long_message:
    """COMMAND_LONG #76 to another component: up to seven parameters, the rest 0."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(target_system, target_component, command, 0, *p[:7])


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
