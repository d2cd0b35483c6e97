"""The 3-D truth world that drives the simulated MPU-6050, MS5611 and GPS.

Constructors and functions (the contract other packages build against)::

    TruthWorld(profile="default3d", seed=0, lat_deg=44.8, lon_deg=20.45, alt0_m=500.0)
        .state(t_s) -> TruthState                   # one instant
        .altitude_m(t_s) -> float                   # the true altitude only, fast
        .imu_truth(t_s_array) -> (f_b (n,3), omega_b (n,3))   # vectorised, body FRD, for the IMU
        .duration_s
    Profile(...)                                    # a trajectory description (frozen, TOML-loadable)
    PROFILES: dict[str, Profile]                    # "default3d", "vertical1d", "static"
    vertical_profile(t_s, pulses=SPEC_PULSES, alt0_m=500.0, smoothing_s=1.0) -> (alt_m, v_up_mps, a_up_mps2)
    isa_pressure_pa(alt_m), isa_temperature_c(alt_m)        # hilnav.atmosphere (drivers.md section 2)
    normal_gravity_mps2(lat_rad, alt_m)             # SPEC section 1 (Somigliana + height terms)

The vertical motion is SPEC section 7's acceleration pulses smoothed by a moving average, in closed
form (a trapezoid in acceleration, piecewise polynomial in velocity and altitude), so altitude,
velocity and acceleration agree exactly and ``vertical_profile`` is the 1-D Monte Carlo scenario
itself. The "default3d" profile adds a 40 s static start (alignment), a run-up to 25 m/s, coordinated
turns of 10 deg/s (bank about 24 deg) and a pitch that follows the climb angle (up to about 26 deg),
then stops at the end. The seed draws the initial heading and a small constant tilt (1 deg sigma).

Frames: NED navigation frame, FRD body frame. The specific force is the full strapdown relation
``f_n = dv_n/dt + (2 w_ie + w_en) x v_n - g_n`` (so its down component is exactly SPEC eq. 2 solved
for f_D), rotated into the body; the body rate includes the Earth rate and the transport rate.
Horizontal position is integrated on the local tangent plane and turned into latitude/longitude
with the radii at the start point (a few millimetres over the profile's few kilometres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hilnav.atmosphere import (
    A_M,
    E2,
    G0_MPS2,
    GAMMA_E_MPS2,
    K_SOMIGLIANA,
    M_RATIO,
    OMEGA_RADPS,
    F,
    isa_pressure_pa,
    isa_temperature_c,
)

FloatArray = NDArray[np.float64]

Pulse = tuple[float, float, float]  # (start_s, length_s, value)

#: SPEC section 7 vertical-acceleration pulses (start s, length s, m/s^2 up)
SPEC_PULSES: tuple[Pulse, ...] = (
    (60.0, 4.0, 1.5), (100.0, 4.0, -1.5), (160.0, 4.0, -2.5), (190.0, 4.0, 2.5),
    (250.0, 3.0, 3.0), (262.0, 3.0, -3.0), (330.0, 4.0, -1.5), (370.0, 4.0, 1.5),
    (430.0, 2.0, 4.0), (436.0, 2.0, -4.0), (480.0, 4.0, 3.0), (500.0, 4.0, -3.0),
)


def normal_gravity_mps2(lat_rad: ArrayLike, alt_m: ArrayLike) -> FloatArray:
    """SPEC section 1: Somigliana at the ellipsoid with the second-order height correction."""
    s2 = np.sin(lat_rad) ** 2
    g0 = GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    h = np.asarray(alt_m, dtype=float)
    return np.asarray(
        g0 * (1.0 - (2.0 / A_M) * (1.0 + F + M_RATIO - 2.0 * F * s2) * h
              + 3.0 * h * h / A_M**2),
        dtype=float,
    )


def earth_radii_m(lat_rad: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Meridian and transverse radii of curvature (R_M, R_N), SPEC section 1."""
    s2 = np.sin(lat_rad) ** 2
    d = 1.0 - E2 * s2
    return A_M * (1.0 - E2) / d**1.5, A_M / np.sqrt(d)


def _ramp(x: FloatArray, n: int) -> FloatArray:
    """max(x, 0)^n / n! (n >= 1), the Heaviside step for n = 0."""
    if n == 0:
        return (x >= 0.0).astype(float)
    return np.maximum(x, 0.0) ** n / math.factorial(n)


def _cube6(x: float) -> float:
    return x * x * x / 6.0 if x > 0.0 else 0.0


_CHUNK = 16384


def smoothed_pulses_orders(
    t_s: ArrayLike, pulses: tuple[Pulse, ...], smoothing_s: float, orders: tuple[int, ...]
) -> list[FloatArray]:
    """Sum of rectangular pulses through a trailing moving average of ``smoothing_s``, per order.

    order 0 is the smoothed signal (a trapezoid per pulse), 1 and 2 its first and second time
    integrals from t = -inf, -1 its time derivative (piecewise constant). All pulses and all orders
    are evaluated together, on arrays of shape ``t.shape + (n_pulses,)``.
    """
    if smoothing_s <= 0.0:
        raise ValueError(f"smoothing_s must be > 0, got {smoothing_s!r}")
    t = np.asarray(t_s, dtype=float)
    if not pulses:
        return [np.zeros(t.shape) for _ in orders]
    if t.size > _CHUNK:
        # bound the (4, chunk, n_pulses) work arrays: long series go through in pieces
        flat = t.ravel()
        parts = [smoothed_pulses_orders(flat[i : i + _CHUNK], pulses, smoothing_s, orders)
                 for i in range(0, flat.size, _CHUNK)]
        return [np.concatenate([part[j] for part in parts]).reshape(t.shape) for j in range(len(orders))]
    p = np.asarray(pulses, dtype=float)
    w = smoothing_s
    x0 = t[..., None] - p[:, 0]
    shifts = np.stack([x0, x0 - w, x0 - p[:, 1], x0 - p[:, 1] - w])
    gain = p[:, 2] / w
    out = []
    for order in orders:
        r = _ramp(shifts, order + 1)
        out.append(((r[0] - r[1] - r[2] + r[3]) * gain).sum(axis=-1))
    return out


def smoothed_pulses(t_s: ArrayLike, pulses: tuple[Pulse, ...], smoothing_s: float, order: int) -> FloatArray:
    """One order of :func:`smoothed_pulses_orders`."""
    return smoothed_pulses_orders(t_s, pulses, smoothing_s, (order,))[0]


def vertical_profile(
    t_s: ArrayLike,
    pulses: tuple[Pulse, ...] = SPEC_PULSES,
    alt0_m: float = 500.0,
    smoothing_s: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """SPEC section 7 truth: (alt_m, v_up_mps, a_up_mps2) at the times ``t_s`` (any shape)."""
    a, v, h = smoothed_pulses_orders(t_s, pulses, smoothing_s, (0, 1, 2))
    return alt0_m + h, v, a


@dataclass(frozen=True)
class Profile:
    """A trajectory: vertical, along-track and turn-rate pulses (start_s, length_s, value).

    vertical_pulses in m/s^2 up; speed_pulses in m/s^2 along the track; turn_pulses in deg/s of
    heading rate. pitch_ref_speed_mps > 0 makes the pitch follow the climb, atan(v_up / ref);
    0 keeps the vehicle level. Rolls are those of a coordinated turn, atan(v * yaw_rate / g).
    tilt_std_deg is the sigma of the constant roll/pitch offset the seed draws.
    """

    duration_s: float = 600.0
    vertical_pulses: tuple[Pulse, ...] = SPEC_PULSES
    speed_pulses: tuple[Pulse, ...] = ((40.0, 10.0, 2.5), (575.0, 10.0, -2.5))
    turn_pulses: tuple[Pulse, ...] = (
        (120.0, 9.0, 10.0), (200.0, 9.0, -10.0), (280.0, 18.0, 10.0), (400.0, 9.0, -10.0),
        (520.0, 9.0, 10.0),
    )
    smoothing_s: float = 1.0
    pitch_ref_speed_mps: float = 25.0
    tilt_std_deg: float = 1.0
    random_heading: bool = True

    def __post_init__(self) -> None:
        if self.duration_s <= 0 or self.smoothing_s <= 0 or self.pitch_ref_speed_mps < 0:
            raise ValueError("Profile: duration_s and smoothing_s must be > 0, pitch_ref_speed_mps >= 0")
        if self.tilt_std_deg < 0:
            raise ValueError("Profile: tilt_std_deg must be >= 0")

    @property
    def static_s(self) -> float:
        """Length of the motionless start (the first pulse of any kind)."""
        starts = [p[0] for p in (*self.vertical_pulses, *self.speed_pulses, *self.turn_pulses)]
        return min(starts) if starts else self.duration_s


PROFILES: dict[str, Profile] = {
    "default3d": Profile(),
    "vertical1d": Profile(speed_pulses=(), turn_pulses=(), pitch_ref_speed_mps=0.0, tilt_std_deg=0.0,
                          random_heading=False),
    "static": Profile(vertical_pulses=(), speed_pulses=(), turn_pulses=(), pitch_ref_speed_mps=0.0),
}


class ImuTruthSource(Protocol):
    """What the simulated IMU needs: specific force and body rate (FRD) at an array of times."""

    def imu_truth(self, t_s: ArrayLike) -> tuple[FloatArray, FloatArray]: ...


class AltitudeSource(Protocol):
    """What the simulated baro needs: the true altitude (m MSL) at one instant."""

    def altitude_m(self, t_s: float) -> float: ...


class TruthSource(Protocol):
    """What the simulated GPS needs: a state at one instant.

    SimGps reads only ``t_s``, ``lat_deg``, ``lon_deg``, ``alt_msl_m``, ``vel_ned_mps`` and
    ``vz_down_mps`` of it, so a lighter object with those (sim.truthcache) will do.
    """

    def state(self, t_s: float) -> TruthState: ...


@dataclass(frozen=True, eq=False)
class TruthState:
    """The vehicle at one instant. Arrays are length-3 (NED or FRD) unless noted."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_mps: FloatArray
    acc_ned_mps2: FloatArray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    quat_nb: FloatArray  # (w, x, y, z), rotates body FRD vectors into NED
    omega_b_radps: FloatArray  # body rate w.r.t. inertial space, FRD (what a gyro measures)
    specific_force_b_mps2: FloatArray  # FRD (what an accelerometer measures); level at rest: (0, 0, -g)
    gravity_mps2: float
    air_temp_c: float
    pressure_pa: float

    @property
    def vz_down_mps(self) -> float:
        return float(self.vel_ned_mps[2])


def _dcm_nb(roll: FloatArray, pitch: FloatArray, yaw: FloatArray) -> FloatArray:
    """C_b^n (n, 3, 3) from ZYX Euler angles."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    c = np.empty((*roll.shape, 3, 3))
    c[..., 0, 0] = cp * cy
    c[..., 0, 1] = sr * sp * cy - cr * sy
    c[..., 0, 2] = cr * sp * cy + sr * sy
    c[..., 1, 0] = cp * sy
    c[..., 1, 1] = sr * sp * sy + cr * cy
    c[..., 1, 2] = cr * sp * sy - sr * cy
    c[..., 2, 0] = -sp
    c[..., 2, 1] = sr * cp
    c[..., 2, 2] = cr * cp
    return c


def _quat_nb(roll: float, pitch: float, yaw: float) -> FloatArray:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


class TruthWorld:
    """A deterministic vehicle trajectory (given profile and seed) that every simulator samples."""

    _GRID_DT_S = 0.02

    def __init__(
        self,
        profile: str | Profile = "default3d",
        seed: int = 0,
        lat_deg: float = 44.8,
        lon_deg: float = 20.45,
        alt0_m: float = 500.0,
    ) -> None:
        if isinstance(profile, str):
            try:
                profile = PROFILES[profile]
            except KeyError:
                raise ValueError(
                    f"unknown truth profile {profile!r}; choose one of {', '.join(PROFILES)}"
                ) from None
        if not -89.0 <= lat_deg <= 89.0:
            raise ValueError(f"lat_deg must be within +-89 deg, got {lat_deg!r}")
        self.profile = profile
        self.seed = seed
        self.lat0_rad = math.radians(lat_deg)
        self.lon0_rad = math.radians(lon_deg)
        self.alt0_m = float(alt0_m)
        rng = np.random.default_rng(seed)
        self.heading0_rad = float(rng.uniform(0.0, 2.0 * math.pi)) if profile.random_heading else 0.0
        tilt = rng.normal(0.0, math.radians(profile.tilt_std_deg), 2) if profile.tilt_std_deg else np.zeros(2)
        self.roll0_rad, self.pitch0_rad = float(tilt[0]), float(tilt[1])
        rm, rn = earth_radii_m(self.lat0_rad)
        self._rm0 = float(rm) + self.alt0_m
        self._rn0 = float(rn) + self.alt0_m
        # horizontal position has no closed form (speed x cos(heading)): integrate on a grid once
        self._grid_t = np.arange(0.0, profile.duration_s + 2 * self._GRID_DT_S, self._GRID_DT_S)
        vn, ve = self._horizontal_velocity(self._grid_t)
        dt = self._GRID_DT_S
        self._grid_v = np.stack([vn, ve], axis=-1)
        self._grid_p = np.zeros_like(self._grid_v)
        self._grid_p[1:] = np.cumsum(0.5 * (self._grid_v[1:] + self._grid_v[:-1]) * dt, axis=0)
        self._v_end_ne = self._grid_v[-1].copy()
        # all pulses of the three kinds in one table, for one vectorised pass per call (kinematics)
        kinds = (profile.vertical_pulses, profile.speed_pulses, profile.turn_pulses)
        rows = [(start, length, value, k) for k, kind in enumerate(kinds) for start, length, value in kind]
        table = np.array([r[:3] for r in rows], dtype=float).reshape(-1, 3)
        self._pulse_start = table[:, 0]
        self._pulse_len = table[:, 1]
        self._pulse_mix = np.zeros((len(rows), 3))  # pulse -> kind, weighted by value / smoothing
        starts_v = [p[0] for p in profile.vertical_pulses]
        self._vertical_sorted = starts_v == sorted(starts_v)  # altitude_m may stop at the first not started
        for i, r in enumerate(rows):
            self._pulse_mix[i, r[3]] = r[2] / profile.smoothing_s

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    # --- closed-form pieces -----------------------------------------------------------------------
    def _speed(self, t: FloatArray, order: int) -> FloatArray:
        return smoothed_pulses(t, self.profile.speed_pulses, self.profile.smoothing_s, order)

    def _yaw(self, t: FloatArray, order: int) -> FloatArray:
        base = self.heading0_rad if order == 1 else 0.0
        return base + np.radians(smoothed_pulses(t, self.profile.turn_pulses, self.profile.smoothing_s, order))

    def _horizontal_velocity(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        v = self._speed(t, 1)
        yaw = self._yaw(t, 1)
        return v * np.cos(yaw), v * np.sin(yaw)

    def _horizontal_position(self, t: FloatArray) -> FloatArray:
        """North/east metres from the start: cubic Hermite on the grid, with the exact velocities."""
        g = self._grid_t
        tc = np.clip(t, 0.0, g[-1])
        i = np.clip(((tc - g[0]) / self._GRID_DT_S).astype(int), 0, len(g) - 2)
        h = self._GRID_DT_S
        s = ((tc - g[i]) / h)[..., None]
        p0, p1 = self._grid_p[i], self._grid_p[i + 1]
        v0, v1 = self._grid_v[i] * h, self._grid_v[i + 1] * h
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        pos = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1
        beyond = (t > g[-1])[..., None]
        return np.where(beyond, pos + (t - g[-1])[..., None] * self._v_end_ne, pos)

    def _all_pulses(self, t: FloatArray) -> FloatArray:
        """(4, n, 3): orders -1, 0, 1, 2 (index order + 1) of the vertical, speed and turn pulses."""
        out = np.zeros((4, t.shape[0], 3))
        if self._pulse_start.size == 0:
            return out
        w = self.profile.smoothing_s
        x0 = t[:, None] - self._pulse_start
        x = np.stack([x0, x0 - w, x0 - self._pulse_len, x0 - self._pulse_len - w])
        m = np.maximum(x, 0.0)
        r2 = m * m * 0.5
        sign = np.array([1.0, -1.0, -1.0, 1.0])[:, None, None]
        for k, r in enumerate(((x >= 0.0).astype(float), m, r2, r2 * m / 3.0)):
            out[k] = (r * sign).sum(axis=0) @ self._pulse_mix
        return out

    def kinematics(self, t_s: ArrayLike) -> dict[str, FloatArray]:
        """Everything at the times ``t_s`` (shape (n,)), vectorised. Keys as in TruthState."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.size > _CHUNK:
            parts = [self.kinematics(t[i : i + _CHUNK]) for i in range(0, t.size, _CHUNK)]
            return {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
        p = self.profile
        pulses = self._all_pulses(t)
        a_up, v_up, alt = pulses[1, :, 0], pulses[2, :, 0], self.alt0_m + pulses[3, :, 0]
        spd_dot, spd = pulses[1, :, 1], pulses[2, :, 1]
        yaw_acc, yaw_rate = np.radians(pulses[0, :, 2]), np.radians(pulses[1, :, 2])
        yaw = self.heading0_rad + np.radians(pulses[2, :, 2])
        cy, sy = np.cos(yaw), np.sin(yaw)
        n = t.shape[0]
        vel = np.empty((n, 3))
        vel[:, 0], vel[:, 1], vel[:, 2] = spd * cy, spd * sy, -v_up
        acc = np.empty((n, 3))
        acc[:, 0] = spd_dot * cy - spd * yaw_rate * sy
        acc[:, 1] = spd_dot * sy + spd * yaw_rate * cy
        acc[:, 2] = -a_up
        ne = self._horizontal_position(t)
        lat = self.lat0_rad + ne[:, 0] / self._rm0
        lon = self.lon0_rad + ne[:, 1] / (self._rn0 * math.cos(self.lat0_rad))
        g = normal_gravity_mps2(lat, alt)

        # attitude: coordinated-turn roll, climb-following pitch, heading along the track
        u = spd * yaw_rate / G0_MPS2
        u_dot = (spd_dot * yaw_rate + spd * yaw_acc) / G0_MPS2
        roll = self.roll0_rad + np.arctan(u)
        roll_rate = u_dot / (1.0 + u * u)
        if p.pitch_ref_speed_mps > 0.0:
            c = v_up / p.pitch_ref_speed_mps
            pitch = self.pitch0_rad + np.arctan(c)
            pitch_rate = (a_up / p.pitch_ref_speed_mps) / (1.0 + c * c)
        else:
            pitch = np.full(t.shape, self.pitch0_rad)
            pitch_rate = np.zeros(t.shape)
        c_nb = _dcm_nb(roll, pitch, yaw)

        # strapdown relations (Titterton & Weston 3.70): f_n = a_n + (2 w_ie + w_en) x v_n - g_n
        rm, rn = earth_radii_m(lat)
        w_in = np.empty((n, 3))  # w_ie + w_en
        w_in[:, 0] = OMEGA_RADPS * np.cos(lat) + vel[:, 1] / (rn + alt)
        w_in[:, 1] = -vel[:, 0] / (rm + alt)
        w_in[:, 2] = -OMEGA_RADPS * np.sin(lat) - vel[:, 1] * np.tan(lat) / (rn + alt)
        w_cor = w_in.copy()  # 2 w_ie + w_en
        w_cor[:, 0] += OMEGA_RADPS * np.cos(lat)
        w_cor[:, 2] -= OMEGA_RADPS * np.sin(lat)
        f_n = acc.copy()
        f_n[:, 0] += w_cor[:, 1] * vel[:, 2] - w_cor[:, 2] * vel[:, 1]
        f_n[:, 1] += w_cor[:, 2] * vel[:, 0] - w_cor[:, 0] * vel[:, 2]
        f_n[:, 2] += w_cor[:, 0] * vel[:, 1] - w_cor[:, 1] * vel[:, 0] - g
        f_b = np.einsum("nji,nj->ni", c_nb, f_n)  # C_n^b = (C_b^n)^T
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        omega_b = np.einsum("nji,nj->ni", c_nb, w_in)
        omega_b[:, 0] += roll_rate - yaw_rate * sp
        omega_b[:, 1] += pitch_rate * cr + yaw_rate * sr * cp
        omega_b[:, 2] += -pitch_rate * sr + yaw_rate * cr * cp
        return {
            "t_s": t, "lat_rad": lat, "lon_rad": lon, "alt_msl_m": alt, "vel_ned_mps": vel,
            "acc_ned_mps2": acc, "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": yaw,
            "omega_b_radps": omega_b, "specific_force_b_mps2": f_b, "gravity_mps2": g,
        }

    def altitude_m(self, t_s: float) -> float:
        """True altitude at one instant, in plain floats (the baro asks this at 100 Hz and more)."""
        w = self.profile.smoothing_s
        h = self.alt0_m
        for start, length, value in self.profile.vertical_pulses:
            x = t_s - start
            if x <= 0.0:  # not started: all four ramps are 0 (adding 0.0 would not change h)
                if self._vertical_sorted:
                    break
                continue
            x1, x2 = x - w, x - length
            x3 = x2 - w
            # _cube6 written out: this runs at every baro conversion
            h += (value / w) * (x * x * x / 6.0 - (x1 * x1 * x1 / 6.0 if x1 > 0.0 else 0.0)
                                - (x2 * x2 * x2 / 6.0 if x2 > 0.0 else 0.0)
                                + (x3 * x3 * x3 / 6.0 if x3 > 0.0 else 0.0))
        return h

    def imu_truth(self, t_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(specific force FRD m/s^2, body rate FRD rad/s), each (n, 3), at the times ``t_s``."""
        k = self.kinematics(t_s)
        return k["specific_force_b_mps2"], k["omega_b_radps"]

    def state(self, t_s: float) -> TruthState:
        k = self.kinematics(np.array([t_s]))
        alt = float(k["alt_msl_m"][0])
        roll, pitch, yaw = float(k["roll_rad"][0]), float(k["pitch_rad"][0]), float(k["yaw_rad"][0])
        return TruthState(
            t_s=float(t_s),
            lat_deg=math.degrees(float(k["lat_rad"][0])),
            lon_deg=math.degrees(float(k["lon_rad"][0])),
            alt_msl_m=alt,
            vel_ned_mps=k["vel_ned_mps"][0],
            acc_ned_mps2=k["acc_ned_mps2"][0],
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=math.atan2(math.sin(yaw), math.cos(yaw)),
            quat_nb=_quat_nb(roll, pitch, yaw),
            omega_b_radps=k["omega_b_radps"][0],
            specific_force_b_mps2=k["specific_force_b_mps2"][0],
            gravity_mps2=float(k["gravity_mps2"][0]),
            air_temp_c=float(isa_temperature_c(alt)),
            pressure_pa=float(isa_pressure_pa(alt)),
        )
