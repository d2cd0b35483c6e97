"""The estimator's time base and sample gating: what the sensors can report at all, whether a baro or GPS
sample is on the IMU's clock and in order, the aiding sensors' measured rates and the timeouts that
follow them, and the detection of an IMU clock that was reset or jumped.

Pure state machines on sample times; the :class:`~hilnav.nav.estimator.Estimator` counts what they refuse.
"""

from __future__ import annotations

import collections
import math

from hilnav.atmosphere import G0_MPS2
from hilnav.samples import GpsFix

# --- what the sensors can report at all (a value beyond is a corrupted sample, not a measurement) ---
# MPU-6050 product specification §6.1/§6.2: full scale ±16 g and ±2000 °/s per axis (squared norms: the
# Estimator's IMU step compares against them inline, its hot path)
A2_MAX = 3.0 * (16.0 * G0_MPS2) ** 2
W2_MAX = 3.0 * math.radians(2000.0) ** 2
# MS5611-01BA03 operating range 10-1200 mbar: the ISA pressure altitude of 1200 mbar is -1.45 km and of
# 10 mbar 31 km (a margin either side)
BARO_ALT_MIN_M, BARO_ALT_MAX_M = -1500.0, 32000.0
# u-blox M8 operational limits (altitude 50 km, velocity 500 m/s); below the Dead Sea with a margin
GPS_ALT_MIN_M, GPS_ALT_MAX_M = -1000.0, 50000.0
GPS_SPEED_MAX_MPS = 500.0
# a baro or GPS sample stamped this far ahead of the newest IMU sample (or behind it) is refused: its clock
# is not the IMU's (one such sample would otherwise make every later one look as if it went backwards)
MAX_LEAD_S = 2.0
MAX_LAG_S = 5.0
# an IMU time base that jumps (a clock reset, a corrupted stamp): this many consecutive refused samples
# that advance among themselves at IMU rate are the new time base; navigation re-initialises on it
CLOCK_RUN = 20
# rate-aware timeouts: 2.5 measured periods (median of the last intervals), floored by the config, capped
PERIOD_FACTOR = 2.5
GPS_TIMEOUT_MAX_S = 5.0
BARO_INTERVAL_MAX_S = 2.0
_GPS_INTERVAL_MAX_S = 10.0


def on_imu_clock(t_s: float, t_imu_s: float | None) -> bool:
    """A baro/GPS sample time on the IMU's clock: finite, not far ahead of or behind the newest IMU time."""
    if not -1e300 < t_s < 1e300:
        return False
    return t_imu_s is None or (t_imu_s - MAX_LAG_S <= t_s <= t_imu_s + MAX_LEAD_S)


def baro_ok(alt_m: float, t_s: float, t_imu_s: float | None) -> bool:
    """A pressure altitude the MS5611 can report, stamped on the IMU's clock (:func:`on_imu_clock`'s
    test, written out: the baro's rate makes it the aiding's hot path)."""
    return (BARO_ALT_MIN_M <= alt_m <= BARO_ALT_MAX_M and -1e300 < t_s < 1e300
            and (t_imu_s is None or t_imu_s - MAX_LAG_S <= t_s <= t_imu_s + MAX_LEAD_S))


def gps_fix_ok(f: GpsFix, t_imu_s: float | None) -> bool:
    """Every value of a fix within what a receiver can report (NaN = not given is allowed where the
    receiver may omit it: position, velocity, accuracies), stamped on the IMU's clock."""
    if not (GPS_ALT_MIN_M <= f.alt_msl_m <= GPS_ALT_MAX_M) or not on_imu_clock(f.t_s, t_imu_s):
        return False
    lat, lon, vn, ve, vd = f.lat_deg, f.lon_deg, f.vn_mps, f.ve_mps, f.vz_down_mps
    v = GPS_SPEED_MAX_MPS
    # x != x: NaN, allowed (not given); anything else must be inside the limits (inf is not)
    return ((lat != lat or -90.0 <= lat <= 90.0) and (lon != lon or -180.0 <= lon <= 180.0)
            and (vn != vn or -v <= vn <= v) and (ve != ve or -v <= ve <= v) and (vd != vd or -v <= vd <= v)
            and (f.alt_std_m != f.alt_std_m or 0.0 <= f.alt_std_m < 1e6)
            and (f.vz_std_mps != f.vz_std_mps or 0.0 <= f.vz_std_mps < 1e6))


class Period:
    """The median of a sensor's last nine sample intervals (dropouts longer than ``max_s`` left out),
    recomputed every fifth interval (it follows a rate change within a few samples, at a fraction of the
    cost per sample)."""

    __slots__ = ("intervals", "max_s", "n", "period_s", "t_last")

    def __init__(self, max_s: float) -> None:
        self.intervals: collections.deque[float] = collections.deque(maxlen=9)
        self.max_s = max_s
        self.t_last = math.nan
        self.period_s = math.nan
        self.n = 0

    def add(self, t_s: float) -> tuple[float, bool]:
        """Take a sample time: (the interval since the previous one, nan for the first; whether
        ``period_s`` changed)."""
        d = t_s - self.t_last
        self.t_last = t_s
        if 0.0 < d <= self.max_s:
            self.intervals.append(d)
            self.n += 1
            if self.n < 9 or self.n % 5 == 0:
                iv = sorted(self.intervals)
                self.period_s = iv[len(iv) // 2]
                return d, True
        return d, False


def _scaled(p: Period, floor_s: float, cap_s: float) -> float:
    scaled = PERIOD_FACTOR * p.period_s if math.isfinite(p.period_s) else 0.0
    return max(floor_s, min(scaled, cap_s))


class AidingClock:
    """The baro's and GPS's sample times on the IMU's clock: each sensor's newest accepted time (a sample
    not newer is refused: a duplicate or reordered), its measured rate, and what follows from the rate:
    how long GPS stays valid after a fix (``gps_timeout_s``) and the longest interval one baro correction
    spans (``baro_cap_s``), both 2.5 measured periods floored by the config and capped."""

    __slots__ = ("baro_cap_s", "baro_floor_s", "baro_period", "gps_floor_s", "gps_period", "gps_timeout_s",
                 "gps_valid_until", "t_baro", "t_gps", "t_gps_valid")

    def __init__(self, gps_timeout_s: float, max_baro_interval_s: float) -> None:
        self.gps_floor_s = gps_timeout_s
        self.baro_floor_s = max_baro_interval_s
        self.gps_timeout_s = gps_timeout_s
        self.baro_cap_s = max_baro_interval_s
        self.t_gps_valid = -math.inf  # the newest valid fix's time
        self.gps_valid_until = -math.inf  # t_gps_valid + gps_timeout_s: GPS is valid at t <= this
        self.t_baro: float | None = None
        self.t_gps: float | None = None
        self.gps_period = Period(_GPS_INTERVAL_MAX_S)
        self.baro_period = Period(BARO_INTERVAL_MAX_S)

    def set_floors(self, gps_timeout_s: float, max_baro_interval_s: float) -> None:
        """New configured floors (a live reconfiguration): the timeouts follow at once."""
        self.gps_floor_s = gps_timeout_s
        self.baro_floor_s = max_baro_interval_s
        self._retime_gps()
        self._retime_baro()

    def void(self) -> None:
        """The IMU's clock was reset: the times and rates measured on the old one mean nothing (the
        timeouts in force stay until the new rates are measured)."""
        self.t_baro = None
        self.t_gps = None
        self.t_gps_valid = -math.inf
        self.gps_valid_until = -math.inf
        self.gps_period = Period(_GPS_INTERVAL_MAX_S)
        self.baro_period = Period(BARO_INTERVAL_MAX_S)

    def gps_in_order(self, t_s: float) -> bool:
        return self.t_gps is None or t_s > self.t_gps

    def take_baro(self, t_s: float) -> float | None:
        """A baro sample at t_s: the interval since the previous one (nan for the first), or None when
        it is not newer than the previous one (a duplicate or reordered: refused, nothing changes)."""
        t_prev = self.t_baro
        if t_prev is not None and not t_s > t_prev:
            return None
        self.t_baro = t_s
        dt, changed = self.baro_period.add(t_s)
        if changed:
            self._retime_baro()
        return dt

    def take_gps(self, t_s: float) -> bool:
        """An accepted valid fix at t_s: whether it follows an outage (or is the first), i.e. whether
        the interval since the previous one exceeded the timeout in force until now."""
        self.t_gps = t_s
        dt, _ = self.gps_period.add(t_s)
        resumed = not dt <= self.gps_timeout_s
        self.t_gps_valid = max(self.t_gps_valid, t_s)
        self._retime_gps()
        return resumed

    def _retime_gps(self) -> None:
        self.gps_timeout_s = _scaled(self.gps_period, self.gps_floor_s, GPS_TIMEOUT_MAX_S)
        self.gps_valid_until = self.t_gps_valid + self.gps_timeout_s

    def _retime_baro(self) -> None:
        self.baro_cap_s = _scaled(self.baro_period, self.baro_floor_s, BARO_INTERVAL_MAX_S)


class ClockWatch:
    """Tells a new IMU time base from refused samples: :data:`CLOCK_RUN` consecutive refused samples that
    advance among themselves by at most ``max_gap_s`` each (a clock reset, or a jump too long to coast)."""

    __slots__ = ("at", "n", "t")

    def __init__(self) -> None:
        self.t = math.nan  # the candidate's newest time
        self.n = 0  # its run length
        self.at = -1  # the IMU sample count at the candidate's last sample (a run is consecutive)

    def refused(self, t_s: float, n_imu: int, max_gap_s: float) -> bool:
        """A refused IMU sample at t_s, the ``n_imu``-th: True when it completes a run (the new time base
        is t_s; the run starts over)."""
        if self.n and self.at == n_imu - 1 and self.t < t_s <= self.t + max_gap_s:
            self.n += 1
        else:
            self.n = 1 if -1e300 < t_s < 1e300 else 0
        self.t = t_s
        self.at = n_imu
        if self.n < CLOCK_RUN:
            return False
        self.n = 0
        return True


__all__ = ["A2_MAX", "BARO_ALT_MAX_M", "BARO_ALT_MIN_M", "CLOCK_RUN", "GPS_ALT_MAX_M", "GPS_ALT_MIN_M",
           "GPS_SPEED_MAX_MPS", "MAX_LAG_S", "MAX_LEAD_S", "W2_MAX", "AidingClock", "ClockWatch", "Period",
           "baro_ok", "gps_fix_ok", "on_imu_clock"]
