"""Tilt: the direction of local down in the body frame, propagated with the gyros and corrected by the
accelerometer (a complementary filter), so that a tilted, manoeuvring vehicle gets the right
f_D = (C_b^n f_b)_D = d · f_b (SPEC §2), with d the body-frame components of the NED down axis.

Only the third row of C_b^n is needed for the vertical channel, so the state is the unit vector d
(heading is neither needed nor observable here). Propagation: the down axis is fixed in the
navigation frame (Earth rate and transport rate, < 1e-4 rad/s, are below the gyro noise of an
MPU-6050), so in the body frame it turns as d' = d × ω. Correction: at rest or in unaccelerated
flight f_b = -g d, so d is pulled towards -f_b/|f_b| with time constant ``tau_s``, but only while
| |f_b| - g | is small; sustained horizontal accelerations (a coordinated turn) tilt the reference,
which is why the time constant is long, the gate tight, the correction off while turning, and the
Estimator switches it off while GPS velocity shows a horizontal acceleration.
"""

from __future__ import annotations

import math
from math import sqrt  # a module global: one lookup less per call on the hot path

from hilnav.atmosphere import G0_MPS2


class Tilt:
    # the constants are public: Estimator.update's IMU step writes step() out (its per-sample hot path)
    __slots__ = ("dx", "dy", "dz", "g2_m2ps4", "gate_f2_m2ps4", "gated", "k_per_s", "turn2_rad2ps2")

    def __init__(self, tau_s: float, gate_mps2: float, g_mps2: float = G0_MPS2, turn_gate_radps: float = 0.05) -> None:
        self.k_per_s = 1.0 / tau_s
        self.turn2_rad2ps2 = turn_gate_radps * turn_gate_radps
        # the accelerometer gate | |f|² - g² | < 2 g gate, its two constants computed once
        self.g2_m2ps4 = g_mps2 * g_mps2
        self.gate_f2_m2ps4 = 2.0 * g_mps2 * gate_mps2
        self.dx, self.dy, self.dz = 0.0, 0.0, 1.0
        self.gated = 0  # samples without the accelerometer correction (Estimator.all_counters: tilt_gated)

    def set_tau(self, tau_s: float) -> None:
        """The accelerometer correction's time constant from now on (the estimator shortens it for a
        while after an IMU gap, whose rotation the gyros did not see)."""
        self.k_per_s = 1.0 / tau_s

    def level(self, fx: float, fy: float, fz: float) -> None:
        """Static alignment: d = -f/|f| from the mean specific force."""
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        if n < 1e-6:
            raise ValueError("cannot level with a zero specific force")
        self.dx, self.dy, self.dz = -fx / n, -fy / n, -fz / n

    def step(self, fx: float, fy: float, fz: float, wx: float, wy: float, wz: float, dt: float,
             aid: bool = True) -> float:
        """Advance by one IMU sample; returns f_D = d · f (the down specific force, m/s²).

        ``aid`` False suppresses the accelerometer correction (the caller knows the vehicle is
        accelerating horizontally, e.g. from GPS velocity); it is also suppressed while turning
        faster than ``turn_gate_radps`` (a coordinated turn tilts the specific force)."""
        dx, dy, dz = self.dx, self.dy, self.dz
        # d' = d × ω
        ex = dx + (dy * wz - dz * wy) * dt
        ey = dy + (dz * wx - dx * wz) * dt
        ez = dz + (dx * wy - dy * wx) * dt
        fn2 = fx * fx + fy * fy + fz * fz
        if (aid and abs(fn2 - self.g2_m2ps4) < self.gate_f2_m2ps4
                and wx * wx + wy * wy + wz * wz < self.turn2_rad2ps2):
            # pull towards -f/|f| by k·dt (first order in the small angle)
            a = self.k_per_s * dt
            inv = 1.0 / sqrt(fn2)
            ex += a * (-fx * inv - ex)
            ey += a * (-fy * inv - ey)
            ez += a * (-fz * inv - ez)
        else:
            self.gated += 1
        inv = 1.0 / sqrt(ex * ex + ey * ey + ez * ez)
        ex *= inv
        ey *= inv
        ez *= inv
        self.dx, self.dy, self.dz = ex, ey, ez
        return ex * fx + ey * fy + ez * fz

    @property
    def roll_rad(self) -> float:
        return math.atan2(self.dy, self.dz)

    @property
    def pitch_rad(self) -> float:
        return math.asin(max(-1.0, min(1.0, -self.dx)))
