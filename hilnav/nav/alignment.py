"""The alignment window: what the estimator accumulates while it is not navigating (docs/estimator.md,
"Alignment"). The mean specific force and rate (level and gyro bias), the spread of |f| and the largest
rate (the still test), the baro and GPS altitudes (the datum) and the baro samples as a least-squares line
(the climb rate of an in-flight alignment without GPS). The decision to start navigating is the
Estimator's (it needs the aiding and the attitude); this class keeps the window and its statistics.
"""

from __future__ import annotations

import math

from hilnav.nav.config import NavConfig
from hilnav.samples import ImuSample


class Alignment:
    """One alignment window (:meth:`restart` opens a new one); ``first_t_s`` is the first IMU time since
    navigation last stopped (:meth:`stop`), for ``align_timeout_s``."""

    __slots__ = ("baro_n", "baro_st", "baro_sth", "baro_stt", "baro_sum", "baro_t0", "f", "first_t_s", "fmax",
                 "fmin", "gps_moving", "gps_n", "gps_sum", "n", "t0", "w", "wmax")

    def __init__(self) -> None:
        self.first_t_s = math.nan
        self.restart()

    def restart(self) -> None:
        """A new window (the vehicle moved, or no specific force): the sums start over."""
        self.n = 0
        self.t0 = math.nan
        self.f = [0.0, 0.0, 0.0]
        self.w = [0.0, 0.0, 0.0]
        self.fmin = math.inf
        self.fmax = -math.inf
        self.wmax = 0.0
        self.gps_sum = 0.0
        self.gps_n = 0
        self.baro_sum = 0.0
        self.baro_n = 0
        # the window's baro samples as a least-squares line (times from the first one, for conditioning)
        self.baro_t0 = math.nan
        self.baro_st = 0.0
        self.baro_stt = 0.0
        self.baro_sth = 0.0
        self.gps_moving = False

    def stop(self) -> None:
        """Navigation stopped: a new window, and ``align_timeout_s`` counts from the next IMU sample."""
        self.first_t_s = math.nan
        self.restart()

    def add_imu(self, s: ImuSample) -> None:
        if self.n == 0:
            self.t0 = s.t_s
            if math.isnan(self.first_t_s):
                self.first_t_s = s.t_s
        fx, fy, fz = s.ax_mps2, s.ay_mps2, s.az_mps2
        f = self.f
        w = self.w
        f[0] += fx
        f[1] += fy
        f[2] += fz
        w[0] += s.gx_radps
        w[1] += s.gy_radps
        w[2] += s.gz_radps
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        self.fmin = min(self.fmin, fn)
        self.fmax = max(self.fmax, fn)
        self.wmax = max(self.wmax, math.sqrt(s.gx_radps**2 + s.gy_radps**2 + s.gz_radps**2))
        self.n += 1

    def add_baro(self, t_s: float, alt_m: float) -> None:
        if self.baro_n == 0:
            self.baro_t0 = t_s
        tb = t_s - self.baro_t0
        self.baro_sum += alt_m
        self.baro_n += 1
        self.baro_st += tb
        self.baro_stt += tb * tb
        self.baro_sth += tb * alt_m

    def add_gps(self, alt_msl_m: float, speed2_mps2: float, still_speed_mps: float) -> None:
        """A valid fix's altitude; its speed² (of the velocity components given) marks the window moving."""
        self.gps_sum += alt_msl_m
        self.gps_n += 1
        if speed2_mps2 > still_speed_mps**2:
            self.gps_moving = True

    def still(self, cfg: NavConfig) -> bool:
        """The still test: the spread of |f| (not its value: the accelerometer scale is unknown) within
        2·still_accel_mps2, every rate below still_gyro_radps, and no GPS fix showing motion."""
        return ((self.fmax - self.fmin) < 2.0 * cfg.still_accel_mps2 and self.wmax < cfg.still_gyro_radps
                and not self.gps_moving)

    def mean_f(self) -> tuple[float, float, float]:
        n = self.n
        f = self.f
        return f[0] / n, f[1] / n, f[2] / n

    def mean_w(self) -> tuple[float, float, float]:
        n = self.n
        w = self.w
        return w[0] / n, w[1] / n, w[2] / n

    def f_norm_mean(self) -> float:
        """|Σf| / n: the mean specific force's magnitude (1e-3 or less: a free fall, a dead sensor)."""
        f = self.f
        return math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / self.n

    def baro_mean_m(self) -> float:
        return self.baro_sum / self.baro_n if self.baro_n else math.nan

    def gps_mean_m(self) -> float:
        return self.gps_sum / self.gps_n if self.gps_n else math.nan

    def baro_vz_up(self, t_last_baro_s: float, max_mps: float) -> float | None:
        """The window's baro climb rate (least-squares slope), None from fewer than 5 samples, from less
        than 1 s of them (up to ``t_last_baro_s``), or beyond ``max_mps``."""
        n = self.baro_n
        if n < 5:
            return None
        st, sh = self.baro_st, self.baro_sum
        den = n * self.baro_stt - st * st
        if not den > 0.0 or not (t_last_baro_s - self.baro_t0) >= 1.0:
            return None
        slope = (n * self.baro_sth - st * sh) / den
        return slope if abs(slope) <= max_mps else None


__all__ = ["Alignment"]
