"""PX4's true vehicle state as the truth the simulated chips sample: HIL_STATE_QUATERNION #115.

PX4 streams HIL_STATE_QUATERNION from its ``*_groundtruth`` topics when asked (SET_MESSAGE_INTERVAL; with
SIH they are the simulator's own state). What PX4 v1.16 puts in it (``mavlink/streams/
HIL_STATE_QUATERNION.hpp``, and measured on ../shared/px4sitl at 100 Hz through a 5 m take-off):

* ``attitude_quaternion`` (w, x, y, z), body FRD into NED; ``rollspeed``/``pitchspeed``/``yawspeed`` the
  body rates in rad/s; ``lat``/``lon`` in degE7; ``alt`` in mm MSL; ``vx``/``vy``/``vz`` the NED velocity
  in cm/s;
* ``time_usec`` is 0: the message carries no sender time, so a sample is stamped with its arrival;
* ``xacc``/``yacc``/``zacc`` are the NED *kinematic* acceleration in m/s² cast to an integer (only -1, 0
  and 1 through the take-off; 0 at rest), not the specific force in mG the message definition
  describes. They are not used: the specific force is made from the velocity's derivative,
  f_b = C_nbᵀ (dv_n/dt − g_n), with g_n the normal gravity of :func:`sim.world.normal_gravity_mps2`
  (the same model the chips' world uses, so the estimator recovers dv_n/dt).

The derivative is a backward difference over :data:`BASELINE_S` of *message* time: the sender paces
the stream on its own clock, so the k-th message is taken to be k periods after the first, the period
being the mean arrival interval over the last :data:`PERIOD_WINDOW` messages (arrivals come in bursts
when either process is descheduled; one interval is no measure of the sender's time), and the period
asked for (``rate_hz``) until :data:`PERIOD_MIN_MESSAGES` have come. In SITL the measured one is the
better: PX4's clock, which paces the stream, runs 1-5 % slower than real time on a loaded host. The
velocity's 1 cm/s quantum over 0.05 s gives 0.2 m/s² steps, which integrate back to the velocity
itself (within 1 cm/s): the chips' velocity does not wander. The acceleration lags the velocity by
half the baseline (25 ms). A gap longer than :data:`GAP_S` (PX4 restarted, the link was down) starts
the history again, and the first message after it has zero acceleration.

:class:`Px4GroundTruth` is the adapter: ``decode(msg, arrival_s)`` gives the fields of a truth sample
(the names of ``sim.livetruth.TruthSample``) or None for a message that is not plausible.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from sim.world import FloatArray, normal_gravity_mps2

#: the velocity's derivative is taken over this much message time (5 messages at 100 Hz)
BASELINE_S = 0.05
#: the sender's period is the mean arrival interval over this many messages, once there are this many
PERIOD_WINDOW = 100
PERIOD_MIN_MESSAGES = 50
#: no message for longer than this: the history starts again
GAP_S = 0.5
#: plausibility: faster than this, or a quaternion this far from unit length, is a broken sender
MAX_SPEED_MPS = 400.0
MAX_QUAT_NORM_ERROR = 0.1


def dcm_nb(q: FloatArray) -> FloatArray:
    """C_nb (body FRD -> NED) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


class Px4GroundTruth:
    """See the module docstring. One instance per truth stream (it keeps the recent velocities)."""

    def __init__(self, rate_hz: float = 100.0, baseline_s: float = BASELINE_S) -> None:
        if not 1.0 <= rate_hz <= 1000.0:
            raise ValueError(f"Px4GroundTruth: rate_hz must be within 1..1000 Hz, got {rate_hz!r}")
        if not 0.0 < baseline_s <= 1.0:
            raise ValueError(f"Px4GroundTruth: baseline_s must be within (0, 1] s, got {baseline_s!r}")
        self.nominal_period_s = 1.0 / rate_hz
        self.baseline_s = baseline_s
        self._arrivals: deque[float] = deque(maxlen=PERIOD_WINDOW + 1)
        self._vel: deque[FloatArray] = deque(maxlen=PERIOD_WINDOW + 1)
        #: rejected (not plausible), restarts (a gap restarted the history)
        self.counts = {"rejected": 0, "restarts": 0}

    def period_s(self) -> float:
        """The sender's period as estimated now (the one asked for until PERIOD_MIN_MESSAGES came)."""
        a = self._arrivals
        if len(a) < PERIOD_MIN_MESSAGES or a[-1] <= a[0]:
            return self.nominal_period_s
        return (a[-1] - a[0]) / (len(a) - 1)

    def decode(self, msg: Any, arrival_s: float) -> dict[str, Any] | None:
        """The truth sample's fields for one HIL_STATE_QUATERNION received at ``arrival_s`` (seconds)."""
        try:
            q = np.array(list(msg.attitude_quaternion), dtype=float)
            vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0
            omega = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
            lat_deg, lon_deg, alt_m = int(msg.lat) / 1e7, int(msg.lon) / 1e7, int(msg.alt) / 1000.0
        except (AttributeError, TypeError, ValueError, OverflowError):
            self.counts["rejected"] += 1
            return None
        norm = float(np.linalg.norm(q))
        if not (np.all(np.isfinite(q)) and abs(norm - 1.0) < MAX_QUAT_NORM_ERROR and np.all(np.isfinite(omega))
                and abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0 and float(np.max(np.abs(vel))) <= MAX_SPEED_MPS):
            self.counts["rejected"] += 1
            return None
        q = q / norm
        if self._arrivals and not 0.0 <= arrival_s - self._arrivals[-1] <= GAP_S:
            self._arrivals.clear()
            self._vel.clear()
            self.counts["restarts"] += 1
        self._arrivals.append(arrival_s)
        self._vel.append(vel)
        accel_n = np.zeros(3)
        if len(self._vel) >= 2:
            period = self.period_s()
            back = min(max(1, round(self.baseline_s / period)), len(self._vel) - 1)
            accel_n = (vel - self._vel[-1 - back]) / (back * period)
        g_n = np.array([0.0, 0.0, float(normal_gravity_mps2(math.radians(lat_deg), alt_m))])
        f_b = dcm_nb(q).T @ (accel_n - g_n)
        return {"t_s": arrival_s, "lat_deg": lat_deg, "lon_deg": lon_deg, "alt_msl_m": alt_m, "vel_ned_mps": vel,
                "specific_force_b_mps2": f_b, "omega_b_radps": omega, "quat_nb": q}
