"""The vehicle's true motion from an external simulator, as the truth the chip models sample.

``hilnav --sim --sim-truth URL`` drives the register-level MPU-6050, MS5611 and GPS models from a
simulator's own vehicle (ArduPilot SITL, PX4 SIH) instead of a built-in profile. The MAVLink side
(the link, the stream request) is the rig's (:mod:`hilnav.service.simrig`); this module is the pure part:

* :func:`from_sim_state` (ArduPilot's SIM_STATE #108) and :func:`from_hil_state_quaternion` (PX4's
  HIL_STATE_QUATERNION #115) turn one message into a :class:`TruthSample`, the one internal type;
* :class:`LiveTruth` keeps the recent samples and answers what the chip models ask, with the same
  methods as :class:`sim.world.TruthWorld`: ``imu_truth(t_array)`` (body FRD specific force and rate),
  ``altitude_m(t)`` and ``state(t)`` (position and NED velocity for the receiver).

Timing. SIM_STATE carries no time: a sample is stamped with its arrival on the rig's clock
(messages read together, e.g. after the loop was busy, :data:`MIN_SPACING_S` apart in their order). A message
with the sender's time (HIL_STATE_QUATERNION's ``time_usec``) is stamped with the sender's time moved
onto the rig's clock by the smallest arrival-minus-sender offset seen over the last
:data:`OFFSET_WINDOW_S` (the lower envelope of the transport delay, so a late datagram keeps its own
instant). The chips look at the truth ``latency_s`` in the past (the truth for a sample at ``t`` is the
vehicle at ``t - latency_s``), so that a sample's instant always lies between two received messages
and is interpolated linearly, every vector component on its own. Past the newest message (a late
datagram) the newest rate and specific force are held and the position and altitude run on along
the newest velocity, for at most ``hold_s`` (counted in ``extrapolated``); beyond that the truth is
*lost* (:meth:`LiveTruth.lost`): the rig takes the chips off the bus, so the service sees its sensors
disappear rather than a vehicle that froze.
"""

from __future__ import annotations

import math
import threading
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilnav.atmosphere import G0_MPS2
from sim.px4truth import Px4GroundTruth
from sim.world import FloatArray, earth_radii_m

#: the sender-to-rig clock offset is the smallest seen over this long (it follows a drifting clock)
OFFSET_WINDOW_S = 10.0
#: messages without the sender's time read together are stamped at least this far apart (module doc)
MIN_SPACING_S = 0.002
#: messages kept (at 100 Hz, 2 s: far more than any latency or hold)
BUFFER_LEN = 200
#: plausibility of what a simulator sends (outside: a broken sender, the message is refused and counted)
MAX_ACCEL_MPS2 = 16 * G0_MPS2 * 2
MAX_RATE_RADPS = math.radians(4000.0)
MAX_SPEED_MPS = 400.0
MIN_ALT_M, MAX_ALT_M = -1000.0, 50000.0


@dataclass(frozen=True)
class TruthSample:
    """The vehicle at one instant, from whichever simulator: arrays length 3, NED or body FRD."""

    t_s: float  # on the rig's clock
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_mps: FloatArray
    specific_force_b_mps2: FloatArray  # what an accelerometer measures: level at rest (0, 0, -g)
    omega_b_radps: FloatArray  # what a gyro measures (the simulators leave out the Earth rate)
    quat_nb: FloatArray  # (w, x, y, z), body FRD into NED


def _checked(lat_deg: float, lon_deg: float, alt_m: float, vel: FloatArray, f_b: FloatArray,
             w_b: FloatArray, q: FloatArray, t_s: float) -> TruthSample | None:
    ok = (math.isfinite(lat_deg) and abs(lat_deg) <= 90.0 and math.isfinite(lon_deg) and abs(lon_deg) <= 180.0
          and math.isfinite(alt_m) and MIN_ALT_M <= alt_m <= MAX_ALT_M
          and bool(np.all(np.isfinite(vel))) and float(np.max(np.abs(vel))) <= MAX_SPEED_MPS
          and bool(np.all(np.isfinite(f_b))) and float(np.max(np.abs(f_b))) <= MAX_ACCEL_MPS2
          and bool(np.all(np.isfinite(w_b))) and float(np.max(np.abs(w_b))) <= MAX_RATE_RADPS
          and bool(np.all(np.isfinite(q))) and abs(float(np.linalg.norm(q)) - 1.0) < 0.1)
    if not ok:
        return None
    return TruthSample(t_s, lat_deg, lon_deg, alt_m, vel, f_b, w_b, q / np.linalg.norm(q))


def from_sim_state(msg: Any, t_s: float) -> TruthSample | None:
    """SIM_STATE #108 (ArduPilot SITL, SIM::sim_state_send): q1..q4 the attitude (w first), xacc/yacc/zacc
    the body specific force in m/s² (SITL's accelerometer truth: -g on z level at rest), x/y/zgyro the
    body rates in rad/s, lat/lon in degrees (float; lat_int/lon_int in degE7 when sent), alt in m MSL,
    vn/ve/vd in m/s. None when a value is not plausible."""
    lat_i, lon_i = int(getattr(msg, "lat_int", 0) or 0), int(getattr(msg, "lon_int", 0) or 0)
    lat = lat_i / 1e7 if lat_i else float(msg.lat)
    lon = lon_i / 1e7 if lon_i else float(msg.lon)
    return _checked(lat, lon, float(msg.alt),
                    np.array([msg.vn, msg.ve, msg.vd], dtype=float),
                    np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float),
                    np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float),
                    np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float), t_s)


def from_hil_state_quaternion(msg: Any, t_s: float) -> TruthSample | None:
    """HIL_STATE_QUATERNION #115 (PX4 from its ground-truth topics): attitude_quaternion (w, x, y, z),
    roll/pitch/yawspeed body rates in rad/s, lat/lon in degE7, alt in mm MSL, vx/vy/vz the NED ground
    speed in cm/s, xacc/yacc/zacc the body acceleration in mG, read as the specific force (the HIL
    convention: what an accelerometer measures). None when a value is not plausible."""
    mg = G0_MPS2 / 1000.0
    return _checked(int(msg.lat) / 1e7, int(msg.lon) / 1e7, int(msg.alt) / 1000.0,
                    np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0,
                    np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * mg,
                    np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float),
                    np.array(list(msg.attitude_quaternion), dtype=float), t_s)


#: message type -> (decoder, whether it carries the sender's time in time_usec)
DECODERS = {"SIM_STATE": (from_sim_state, False), "HIL_STATE_QUATERNION": (from_hil_state_quaternion, True)}
MESSAGE_IDS = {"SIM_STATE": 108, "HIL_STATE_QUATERNION": 115}


class PositionVelocity:
    """What the receiver model reads of a state (sim.gps: lat, lon, alt, NED velocity)."""

    __slots__ = ("alt_msl_m", "lat_deg", "lon_deg", "t_s", "vel_ned_mps")

    def __init__(self, t_s: float, lat_deg: float, lon_deg: float, alt_msl_m: float, vel: FloatArray) -> None:
        self.t_s, self.lat_deg, self.lon_deg, self.alt_msl_m, self.vel_ned_mps = t_s, lat_deg, lon_deg, alt_msl_m, vel

    @property
    def vz_down_mps(self) -> float:
        return float(self.vel_ned_mps[2])


class LiveTruth:
    """The recent truth samples (appended from the loop, read by the I2C worker: behind a lock)."""

    def __init__(self, *, latency_s: float = 0.03, hold_s: float = 0.1, timeout_s: float = 0.25) -> None:
        if not (0.0 <= latency_s <= 1.0 and 0.0 <= hold_s <= timeout_s <= 10.0):
            raise ValueError("LiveTruth: need 0 <= latency_s <= 1 and 0 <= hold_s <= timeout_s <= 10")
        self.latency_s, self.hold_s, self.timeout_s = latency_s, hold_s, timeout_s
        self._lock = threading.Lock()
        self._t: deque[float] = deque(maxlen=BUFFER_LEN)
        self._s: deque[TruthSample] = deque(maxlen=BUFFER_LEN)
        self._offsets: deque[tuple[float, float]] = deque()  # (arrival, arrival - sender time)
        self._px4 = Px4GroundTruth()
        self.kind: str | None = None  # the first message type accepted: the source from then on
        self.last_arrival_s = -math.inf
        #: accepted, rejected (implausible), out_of_order, other_kind (a second simulator), extrapolated
        #: (samples asked past the newest message), held_too_long (asked past hold_s: the newest held)
        self.counts: Counter[str] = Counter()

    # --- input (the loop) -----------------------------------------------------------------------
    def add_message(self, msg: Any, arrival_s: float) -> bool:
        """One received message of a known kind; True when it was accepted."""
        kind = msg.get_type()
        if kind not in DECODERS:
            return False
        if self.kind is None:
            self.kind = kind
        elif kind != self.kind:
            self.counts["other_kind"] += 1
            return False
        decode, timed = DECODERS[kind]
        if kind == "HIL_STATE_QUATERNION":  # sim.px4truth: PX4 v1.16 sends time_usec 0 and no specific force
            sender_us = int(msg.time_usec)
            if sender_us:
                t = self._sender_time(sender_us / 1e6, arrival_s)
            else:
                t = arrival_s if not self._t else max(arrival_s, self._t[-1] + MIN_SPACING_S)
            f = self._px4.decode(msg, t)
            s = None if f is None else _checked(f["lat_deg"], f["lon_deg"], f["alt_msl_m"], f["vel_ned_mps"],
                                                f["specific_force_b_mps2"], f["omega_b_radps"], f["quat_nb"], f["t_s"])
            if s is None:
                self.counts["rejected"] += 1
                return False
            return self.add(s, arrival_s)
        if timed:
            t = self._sender_time(int(msg.time_usec) / 1e6, arrival_s)
        else:
            # several read at once (the loop was busy, or they shared a datagram) share one arrival:
            # each keeps its order, MIN_SPACING_S after the one before (counted)
            t = arrival_s
            if self._t and t < self._t[-1] + MIN_SPACING_S:
                t = self._t[-1] + MIN_SPACING_S
                self.counts["restamped"] += 1
        try:
            s = decode(msg, t)
        except (TypeError, ValueError, OverflowError):
            s = None
        if s is None:
            self.counts["rejected"] += 1
            return False
        return self.add(s, arrival_s)

    def _sender_time(self, sender_s: float, arrival_s: float) -> float:
        off = self._offsets
        off.append((arrival_s, arrival_s - sender_s))
        while off and off[0][0] < arrival_s - OFFSET_WINDOW_S:
            off.popleft()
        return sender_s + min(o for _, o in off)

    def add(self, s: TruthSample, arrival_s: float) -> bool:
        with self._lock:
            if self._t and s.t_s <= self._t[-1]:
                self.counts["out_of_order"] += 1
                return False
            self._t.append(s.t_s)
            self._s.append(s)
            self.last_arrival_s = arrival_s
        self.counts["accepted"] += 1
        return True

    # --- state ----------------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return bool(self._t)

    def lost(self, now_s: float) -> bool:
        """No message for longer than ``timeout_s`` (or none yet)."""
        return now_s - self.last_arrival_s > self.timeout_s

    def newest(self) -> TruthSample | None:
        with self._lock:
            return self._s[-1] if self._s else None

    # --- what the chips ask ---------------------------------------------------------------------
    def _bracket(self, tau: float) -> tuple[TruthSample, TruthSample, float]:
        """(a, b, w): the truth at ``tau`` is a + w (b - a); w > 1 past the newest (extrapolation)."""
        t, s = self._t, self._s
        if not t:
            raise LookupError("no truth received yet")
        if tau >= t[-1] or len(t) == 1:
            return s[-1], s[-1], 0.0
        if tau <= t[0]:
            return s[0], s[0], 0.0
        # deque has no bisect: search from the newest end, where the chips ask
        i = len(t) - 1
        while t[i - 1] > tau:
            i -= 1
        a, b = s[i - 1], s[i]
        return a, b, (tau - a.t_s) / (b.t_s - a.t_s)

    def _ahead_s(self, tau: float) -> float:
        """How far ``tau`` lies past the newest sample (0 inside), capped at ``hold_s`` and counted."""
        ahead = tau - self._t[-1]
        if ahead <= 0.0:
            return 0.0
        self.counts["extrapolated"] += 1
        if ahead > self.hold_s:
            self.counts["held_too_long"] += 1
            return self.hold_s
        return ahead

    def imu_truth(self, t_s: Any) -> tuple[FloatArray, FloatArray]:
        """(specific force, body rate) FRD (n, 3) at the chip instants ``t_s`` (see the module doc)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float)) - self.latency_s
        f = np.empty((t.size, 3))
        w = np.empty((t.size, 3))
        with self._lock:
            for k, tau in enumerate(t.tolist()):
                a, b, x = self._bracket(tau)
                if x:
                    f[k] = a.specific_force_b_mps2 + x * (b.specific_force_b_mps2 - a.specific_force_b_mps2)
                    w[k] = a.omega_b_radps + x * (b.omega_b_radps - a.omega_b_radps)
                else:
                    self._ahead_s(tau)
                    f[k], w[k] = a.specific_force_b_mps2, a.omega_b_radps
        return f, w

    def _position(self, t_s: float) -> tuple[float, float, float, FloatArray]:
        tau = t_s - self.latency_s
        with self._lock:
            a, b, x = self._bracket(tau)
            if x:
                return (a.lat_deg + x * (b.lat_deg - a.lat_deg), a.lon_deg + x * (b.lon_deg - a.lon_deg),
                        a.alt_msl_m + x * (b.alt_msl_m - a.alt_msl_m),
                        a.vel_ned_mps + x * (b.vel_ned_mps - a.vel_ned_mps))
            dt = self._ahead_s(tau) if tau > a.t_s else 0.0
        v = a.vel_ned_mps
        if not dt:
            return a.lat_deg, a.lon_deg, a.alt_msl_m, v
        rm, rn = earth_radii_m(math.radians(a.lat_deg))
        lat = a.lat_deg + math.degrees(v[0] * dt / (float(rm) + a.alt_msl_m))
        lon = a.lon_deg + math.degrees(v[1] * dt / ((float(rn) + a.alt_msl_m) * math.cos(math.radians(a.lat_deg))))
        return lat, lon, a.alt_msl_m - v[2] * dt, v

    def altitude_m(self, t_s: float) -> float:
        return self._position(t_s)[2]

    def state(self, t_s: float) -> PositionVelocity:
        lat, lon, alt, v = self._position(t_s)
        return PositionVelocity(t_s, lat, lon, alt, np.array(v, dtype=float))


__all__ = ["DECODERS", "MESSAGE_IDS", "LiveTruth", "PositionVelocity", "TruthSample", "from_hil_state_quaternion",
           "from_sim_state"]
