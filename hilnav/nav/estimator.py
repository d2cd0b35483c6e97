"""The Estimator: samples in, NavSolutions out. Pure: no I/O, no clock, no logging per sample.

Regimes (the paper's): *initialisation* — static alignment while the vehicle is still (level from the
mean specific force, gyro bias from the mean rate, baro datum against GPS), or, when the vehicle is not
still and the baro is present with GPS or a known datum (a restart in flight, after an IMU gap), in-flight
alignment within ``inflight_align_s`` (tilt from a short accelerometer average, large 1σ) — then
*navigation*: tilt from the gyros corrected by the accelerometer, f_D into the vertical channel, the
damping loop on each baro sample, the EKF update on each valid GPS fix (K = 0, i.e. no update, while GPS
is invalid).

Nothing raises out of :meth:`Estimator.update` for any sample (docs/estimator.md, "Faults"):

* every input is validated — non-finite values, values outside what the sensors can report (MPU-6050
  full scale, MS5611 pressure range, u-blox operational limits), time going backwards, duplicates, a
  sample stamped far from the IMU's time — and refused and counted (``imu_bad``, ``imu_dt_bad``,
  ``baro_bad``, ``gps_bad``);
* an internal numerical fault — a non-finite or runaway state, a covariance that is not positive
  definite, a non-positive innovation variance, an exception from the arithmetic — is repaired at once
  (covariance floored, innovation variance floored at the measurement noise, the state re-initialised
  from the aiding available) and counted; NavSolution carries ``inputs_rejected``, ``repairs`` and
  ``degraded``.

Samples must come in time order per sensor. Baro and GPS samples are fused at their own time against
the INS altitude of that instant, from a short history (SPEC §6 [A]) that moves with every correction.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence

import numpy as np

from hilnav.nav.attitude import Tilt
from hilnav.nav.config import NavConfig
from hilnav.nav.vertical import VerticalChannel, consider_var, var_at
from hilnav.samples import PHASE_ALIGN, PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution, builder

_HIST = 512  # INS history ring (≥ 0.5 s at 1 kHz)
_new_solution = builder(NavSolution)  # NavSolution(...) without the frozen __init__'s cost

# --- what the sensors can report at all (a value beyond is a corrupted sample, not a measurement) ---
_G = 9.80665
# MPU-6050 product specification §6.1/§6.2: full scale ±16 g and ±2000 °/s per axis
_A2_MAX = 3.0 * (16.0 * _G) ** 2
_W2_MAX = 3.0 * math.radians(2000.0) ** 2
# MS5611-01BA03 operating range 10-1200 mbar: the ISA pressure altitude of 1200 mbar is -1.45 km and of
# 10 mbar 31 km (a margin either side)
_BARO_ALT_MIN_M, _BARO_ALT_MAX_M = -1500.0, 32000.0
# u-blox M8 operational limits (altitude 50 km, velocity 500 m/s); below the Dead Sea with a margin
_GPS_ALT_MIN_M, _GPS_ALT_MAX_M = -1000.0, 50000.0
_GPS_SPEED_MAX_MPS = 500.0
# a baro or GPS sample stamped this far ahead of the newest IMU sample (or behind it) is refused: its clock
# is not the IMU's (one such sample would otherwise make every later one look as if it went backwards)
_MAX_LEAD_S = 2.0
_MAX_LAG_S = 5.0
# an IMU time base that jumps (a clock reset, a corrupted stamp): this many consecutive refused samples
# that advance among themselves at IMU rate are the new time base; navigation re-initialises on it
_CLOCK_RUN = 20
# rate-aware timeouts: 2.5 measured periods (median of the last intervals), floored by the config, capped
_PERIOD_FACTOR = 2.5
_GPS_TIMEOUT_MAX_S = 5.0
_BARO_INTERVAL_MAX_S = 2.0
# a state this far off is a runaway, not an estimate (repaired: re-initialised from the aiding)
#: after a coasted IMU gap: the tilt's accelerometer correction runs with this time constant (s) for this
#: long (s). 200 Hz samples over 1 s average a 0.6 m/s² vibration down to ~0.2° of tilt noise
_TILT_REGAIN_TAU_S = 1.0
_TILT_REGAIN_S = 3.0
_H_LIMIT_M = 100000.0
_V_LIMIT_MPS = 2000.0
_AB_LIMIT_MPS2 = 50.0
_BB_LIMIT_M = 10000.0

_REJECT_KEYS = ("imu_bad", "imu_dt_bad", "baro_bad", "gps_bad")
_REPAIR_KEYS = ("state_repairs", "cov_repairs", "exceptions")  # + the channel's innov_var_floored
# what the gates did (not faults: how the filter met its measurements)
_GATE_KEYS = ("gate_resets", "baro_bias_resets", "vel_resets")


def fault_summary(counters: dict[str, int]) -> dict[str, int]:
    """From :meth:`Estimator.all_counters`: the totals ``inputs_rejected`` and ``repairs``, each repair
    kind and each refused input kind, the re-initialisations and the gate re-acquisitions (what replay
    and the service report per mode)."""
    keys = ("inputs_rejected", "repairs", *_REPAIR_KEYS, "innov_var_floored", *_REJECT_KEYS, "reinits",
            "imu_clock_resets", "imu_gap_reinits", "gps_acc_floored", *_GATE_KEYS)
    return {k: int(counters.get(k, 0)) for k in keys}


def _pd(p: Sequence[float]) -> bool:
    """Whether the 4×4 covariance (10 unique entries) is positive definite and finite: an LDLᵀ
    factorisation whose pivots are all above a relative round-off margin."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
    if not (p00 > 0.0 and p11 > 0.0 and p22 > 0.0 and p33 > 0.0):  # also catches NaN
        return False
    if not (p00 + p11 + p22 + p33 < math.inf):
        return False
    eps = 1e-12
    l10 = p01 / p00
    l20 = p02 / p00
    l30 = p03 / p00
    d1 = p11 - l10 * p01
    if not d1 > eps * p11:
        return False
    e21 = p12 - l20 * p01
    e31 = p13 - l30 * p01
    l21 = e21 / d1
    l31 = e31 / d1
    d2 = p22 - l20 * p02 - l21 * e21
    if not d2 > eps * p22:
        return False
    e32 = p23 - l30 * p02 - l31 * e21
    l32 = e32 / d2
    d3 = p33 - l30 * p03 - l31 * e31 - l32 * e32
    return bool(d3 > eps * p33)


def _repaired_cov(p: Sequence[float], p0: Sequence[float]) -> list[float]:
    """A positive definite covariance near ``p``: symmetric by construction (10 entries); the diagonal
    floored at 1e-9 of the initial variances ``p0``, the correlations' eigenvalues floored at 1e-6; a
    non-finite one is replaced by the initial diagonal."""
    if not all(math.isfinite(x) for x in p):
        return [p0[0], 0.0, 0.0, 0.0, p0[1], 0.0, 0.0, p0[2], 0.0, p0[3]]
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
    m = np.array([[p00, p01, p02, p03], [p01, p11, p12, p13], [p02, p12, p22, p23], [p03, p13, p23, p33]])
    d = np.sqrt(np.maximum(np.diag(m), 1e-9 * np.asarray(p0, dtype=float)))
    c = m / np.outer(d, d)
    np.fill_diagonal(c, 1.0)
    w, v = np.linalg.eigh(c)
    c = (v * np.maximum(w, 1e-6)) @ v.T
    m = c * np.outer(d, d)
    return [float(m[0, 0]), float(m[0, 1]), float(m[0, 2]), float(m[0, 3]), float(m[1, 1]), float(m[1, 2]),
            float(m[1, 3]), float(m[2, 2]), float(m[2, 3]), float(m[3, 3])]


class _Period:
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


class Estimator:
    """One vertical-channel navigation filter for the service and replay."""

    def __init__(self, cfg: NavConfig | None = None) -> None:
        self.cfg = cfg or NavConfig()
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "baro", "gps", "imu_bad", "imu_dt_bad", "imu_gaps", "baro_bad", "gps_nofix", "gps_bad",
                "gps_acc_floored", "align_restarts", "align_forced", "align_inflight", "datum_late",
                "tilt_held", "reinits", "imu_clock_resets", "imu_gap_reinits", "aiding_held", *_REPAIR_KEYS,
            ),
            0,
        )
        self.phase = PHASE_ALIGN
        self.vc: VerticalChannel | None = None
        self.tilt = Tilt(self.cfg.tilt_tau_s, self.cfg.tilt_gate_mps2, turn_gate_radps=self.cfg.tilt_turn_gate_radps)
        self.gyro_bias = (0.0, 0.0, 0.0)
        # how navigation last started: "static" (still for align_s: tilt and gyro bias from the means),
        # "forced" (align_timeout_s of motion), "in flight" (moving, with GPS and baro: large 1σ, no gyro
        # bias), "reinitialised" (from the aiding after a fault); "" while aligning the first time
        self.aligned_by = ""
        self.datum_m = 0.0  # GPS altitude minus baro pressure altitude
        self.datum_known = False
        self.lat_deg = self.cfg.lat_deg
        self.lon_deg = math.nan
        self._lat_used = self.cfg.lat_deg
        self._max_gap_s = self.cfg.max_imu_gap_s
        self._t_imu: float | None = None
        self._t_baro: float | None = None
        self._t_gps: float | None = None  # the newest valid fix's time (duplicates and reordering refused)
        self._t_gps_valid = -math.inf
        self._gps_timeout_s = self.cfg.gps_timeout_s
        self._gps_valid_until = -math.inf  # _t_gps_valid + _gps_timeout_s: gps_valid is t <= this
        self._gps_period = _Period(10.0)
        self._baro_period = _Period(_BARO_INTERVAL_MAX_S)
        self._baro_cap_s = self.cfg.max_baro_interval_s
        self._baro_alt_m = math.nan
        self._t_baro_ok = -math.inf  # the newest accepted baro sample, for re-initialisation
        self._fix: GpsFix | None = None  # the newest valid fix, for alignment and re-initialisation
        self._cand_t = math.nan  # a new IMU time base being confirmed (_CLOCK_RUN)
        self._cand_n = 0
        self._cand_at = -1  # the IMU sample count at the candidate's last sample (a run is consecutive)
        self._t_repair = -math.inf
        self._hist_t = [0.0] * _HIST
        self._hist_h = [0.0] * _HIST
        self._hist_v = [0.0] * _HIST
        self._hist_i = 0
        self._hist_n = 0
        # the history stores h - _off_h (v - _off_v): a correction shifts the whole history in O(1)
        self._off_h = 0.0
        self._off_v = 0.0
        self._n_imu = 0
        self._vel_hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=64)
        self._tilt_hold_until = -math.inf
        # after a coasted IMU gap the tilt is re-learnt fast from the accelerometer until then (_TILT_REGAIN)
        self._tilt_fast_until = math.inf
        self._a_first_t = math.nan
        # the baro offset and the accelerometer error the channel had learnt when navigation last stopped (an
        # IMU gap too long to coast): the in-flight restart keeps â, and a restart from the baro alone (no GPS
        # to learn the offset again) keeps the offset with the datum (docs/estimator.md, In-flight alignment)
        self._prev_bb = 0.0
        self._prev_ab = 0.0
        # replay's covariance snapshots (raw_state): one per change of P, by identity
        self._snaps: list[tuple[float, ...]] = []
        self._snap_of: object = None
        self._vc_counts: dict[str, int] | None = None
        self._reset_align()

    # ------------------------------------------------------------------ public
    def step(self, sample: ImuSample | BaroSample | GpsFix) -> NavSolution | None:
        """Consume one sample; a NavSolution after each IMU sample once navigating, else None."""
        if self.update(sample):
            return self.solution()
        return None

    def update(self, sample: ImuSample | BaroSample | GpsFix) -> bool:
        """Consume one sample without building a solution; True when a new solution is available
        (only ever after an IMU sample). Never raises for a sample's content (refused and counted, or
        a repaired fault); TypeError for an object that is not a sample at all (a caller's bug)."""
        kind = type(sample)
        if kind is not ImuSample:
            if kind is BaroSample:
                try:
                    self._baro(sample)  # type: ignore[arg-type]
                except Exception:  # nothing escapes: counted and repaired
                    self._fault("exceptions")
            elif kind is GpsFix:
                try:
                    self._gps(sample)  # type: ignore[arg-type]
                except Exception:
                    self._fault("exceptions")
            else:
                raise TypeError(f"Estimator.step takes ImuSample, BaroSample or GpsFix, not {kind.__name__}")
            return False
        # the IMU step, inline: the per-sample hot path (hilnav bench)
        s: ImuSample = sample  # type: ignore[assignment]
        try:
            self._n_imu += 1
            t_prev = self._t_imu
            t = s.t_s
            ax, ay, az = s.ax_mps2, s.ay_mps2, s.az_mps2
            gx, gy, gz = s.gx_radps, s.gy_radps, s.gz_radps
            # within full scale; a NaN or an infinity fails the comparison too
            if not (ax * ax + ay * ay + az * az <= _A2_MAX and gx * gx + gy * gy + gz * gz <= _W2_MAX):
                self.counters["imu_bad"] += 1
                return False
            if t_prev is None:
                if not -1e300 < t < 1e300:
                    self.counters["imu_bad"] += 1
                    return False
            elif not t_prev < t < 1e300:  # duplicate, out of order, or not a time (also catches NaN, inf)
                return self._imu_time_refused(s)
            vc = self.vc
            if vc is None:
                self._t_imu = t
                self._align_imu(s)
                vc = self.vc
                if vc is None:
                    return False
            elif t - t_prev > self._max_gap_s:  # type: ignore[operator]
                if t - t_prev > self.cfg.max_coast_s:  # type: ignore[operator]
                    return self._imu_time_refused(s)
                self._t_imu = t
                # samples lost: what happened in the gap is unknown, and holding this one sample over it would
                # integrate its vibration into metres per second. Coast instead: no acceleration over the gap
                # (the covariance takes an unknown acceleration over the gap), attitude from this sample on.
                self.counters["imu_gaps"] += 1
                self.tilt.step(ax, ay, az, 0.0, 0.0, 0.0, 0.0, False)
                # the gyros did not see the gap's rotation: the tilt is re-learnt from the accelerometer with a
                # short time constant for a while (its gates still hold it while the vehicle accelerates)
                self.tilt.set_tau(_TILT_REGAIN_TAU_S)
                self._tilt_fast_until = t + _TILT_REGAIN_S
                vc.coast(t - t_prev, self.cfg.gap_accel_sigma_mps2)  # type: ignore[operator]
                self._check()
                vc = self.vc
                if vc is None:
                    return False
            else:
                self._t_imu = t
                dt = t - t_prev  # type: ignore[operator]
                bx, by, bz = self.gyro_bias
                # (the state's own health is checked after every baro/GPS update and coast: from validated
                # inputs and a bounded dt, this step cannot make it non-finite)
                vc.propagate(-self.tilt.step(ax, ay, az, gx - bx, gy - by, gz - bz, dt, t >= self._tilt_hold_until), dt)
                if t >= self._tilt_fast_until:
                    self.tilt.set_tau(self.cfg.tilt_tau_s)
                    self._tilt_fast_until = math.inf
            # the INS history, for fusing baro and GPS at their own sample times
            i = self._hist_i
            self._hist_t[i] = t
            self._hist_h[i] = vc.h - self._off_h
            self._hist_v[i] = vc.v - self._off_v
            self._hist_i = i + 1 if i + 1 < _HIST else 0
            if self._hist_n < _HIST:
                self._hist_n += 1
            return True
        except Exception:
            self._fault("exceptions")
            return self.vc is not None and self._t_imu == s.t_s

    @property
    def gps_valid(self) -> bool:
        t = self._t_imu
        return t is not None and t <= self._gps_valid_until

    @property
    def gps_timeout_s(self) -> float:
        """GPS is invalid when the newest valid fix is older than this: 2.5 periods of the receiver's
        measured rate, never below ``cfg.gps_timeout_s``, at most 5 s."""
        return self._gps_timeout_s

    @property
    def baro_interval_cap_s(self) -> float:
        """The longest interval one baro correction of the loop spans: 2.5 measured baro periods, never
        below ``cfg.max_baro_interval_s``, at most 2 s."""
        return self._baro_cap_s

    @property
    def degraded(self) -> bool:
        t = self._t_imu
        return t is not None and t - self._t_repair < self.cfg.degraded_hold_s

    def solution(self) -> NavSolution:
        vc = self.vc
        if vc is None or self._t_imu is None:
            raise RuntimeError("no solution before the alignment has finished")
        if not (-_H_LIMIT_M < vc.h < _H_LIMIT_M and -_V_LIMIT_MPS < vc.v < _V_LIMIT_MPS):
            self._check()  # a state broken from outside since the last update: re-initialised from the aiding
            vc = self.vc
            if vc is None:
                raise RuntimeError("no solution: a broken state without aiding restarted the alignment")
        tilt = self.tilt
        gps_valid = self._t_imu <= self._gps_valid_until
        if vc.t_s == vc.t_cov_s:  # just updated: P is at the output instant
            pr = vc.p
            add_h, add_v = consider_var(vc.t_s - vc.t_gps_s, pr["cons_h2"], pr["cons_tau"], pr["cons_v2"])
            var_h, var_v = vc.P[0] + add_h, vc.P[4] + add_v
        else:
            var_h, var_v = vc.output_var()
        if not (var_h > 0.0 and var_v > 0.0):  # only a covariance broken from outside gets here: repair it
            self.counters["cov_repairs"] += 1
            self._t_repair = self._t_imu
            vc.P = _repaired_cov(vc.P, vc.p["p0"])
            var_h, var_v = vc.output_var()
            if not (var_h > 0.0 and var_v > 0.0):
                vc.P = _repaired_cov([math.nan] * 10, vc.p["p0"])
                vc.t_cov_s = vc.t_s
                var_h, var_v = vc.output_var()
        c = self.counters
        vcc = vc.counts
        return _new_solution(
            t_s=self._t_imu,
            alt_m=vc.h,
            vz_down_mps=-vc.v,
            alt_std_m=math.sqrt(var_h),
            vz_std_mps=math.sqrt(var_v),
            mode=self.cfg.mode,
            phase=self.phase,
            gps_valid=gps_valid,
            accel_bias_mps2=vc.ab,
            baro_bias_m=vc.bb,
            baro_alt_m=self._baro_alt_m + self.datum_m,
            lat_deg=self.lat_deg,
            lon_deg=self.lon_deg,
            roll_rad=tilt.roll_rad,
            pitch_rad=tilt.pitch_rad,
            alt_innov_ratio=vc.baro_ratio if not gps_valid else vc.gps_ratio,
            c1=vc.c1_eff,
            c2=vc.c2_eff,
            c3=vc.c3_eff,
            inputs_rejected=c["imu_bad"] + c["imu_dt_bad"] + c["baro_bad"] + c["gps_bad"],
            repairs=c["state_repairs"] + c["cov_repairs"] + c["exceptions"] + vcc["innov_var_floored"],
            degraded=self._t_imu - self._t_repair < self.cfg.degraded_hold_s,
        )

    def raw_state(self) -> tuple[float, float, float, float, float, float, float]:
        """What the core of :meth:`solution` is computed from, as a plain tuple, for callers that keep
        every step (replay): (t_s, h, v_up, covariance snapshot index, GPS valid until, baro_alt_m,
        datum_m). :meth:`state_columns` turns a run of them into the solution's numbers at once; here
        only a changed covariance is copied (by identity: every update makes a new P list), which is
        what makes it cheap. Call it only after :meth:`update` returned True."""
        vc = self.vc
        p = vc.P  # type: ignore[union-attr]
        if p is not self._snap_of:
            self._snap_of = p
            pr = vc.p  # type: ignore[union-attr]
            self._snaps.append((vc.t_cov_s, vc.c0, p[0], p[1], p[2], p[4], p[5], p[7],  # type: ignore[union-attr]
                                pr["qa"], pr["qab"], pr["beta_a"], vc.t_gps_s,  # type: ignore[union-attr]
                                pr["cons_h2"], pr["cons_tau"], pr["cons_v2"]))
        return (self._t_imu, vc.h, vc.v, float(len(self._snaps) - 1),  # type: ignore[return-value,union-attr]
                self._gps_valid_until, self._baro_alt_m, self.datum_m)

    def state_columns(self, raw: Sequence[float]) -> tuple[np.ndarray, ...]:
        """:meth:`raw_state` tuples, concatenated in one flat sequence (``list.extend``: no tuple is
        kept, so the cyclic GC has nothing to look at), as the columns (t_s, alt_m, vz_down_mps,
        alt_std_m, vz_std_mps, gps_valid, baro_alt_m): bit for bit the numbers of :meth:`solution` at
        those steps (numpy's float64 arithmetic and sqrt round as Python's floats do, and the 1σ is
        propagated to each step by the same :func:`~hilnav.nav.vertical.var_at`)."""
        t, h, v, k, valid_until, baro, datum = np.fromiter(raw, float, len(raw)).reshape(-1, 7).T
        if t.size:
            sn = np.array(self._snaps, dtype=float)[k.astype(np.intp)].T
            t_cov, c0, p00, p01, p02, p11, p12, p22, qa, qab, ba, t_gps, cons_h2, cons_tau, cons_v2 = sn
            var_h, var_v = var_at(p00, p01, p02, p11, p12, p22, t - t_cov, c0, qa, qab, ba)
            add_h, add_v = consider_var(t - t_gps, cons_h2, cons_tau, cons_v2)
            var_h, var_v = var_h + add_h, var_v + add_v
        else:
            var_h = var_v = np.zeros(0)
        return (t.copy(), h.copy(), -v, np.sqrt(var_h), np.sqrt(var_v), t <= valid_until, baro + datum)

    def all_counters(self) -> dict[str, int]:
        """The estimator's counters and the vertical channel's (gate rejections, resets), with the
        totals ``inputs_rejected`` and ``repairs`` that NavSolution carries."""
        out = dict(self.counters)
        out["imu"] = self._n_imu
        if self._vc_counts is not None:
            out.update({k: int(v) for k, v in self._vc_counts.items()})
        out["tilt_gated"] = self.tilt.gated
        out["inputs_rejected"] = sum(out[k] for k in _REJECT_KEYS)
        out["repairs"] = sum(out[k] for k in _REPAIR_KEYS) + out.get("innov_var_floored", 0)
        return out

    def reconfigure(self, cfg: NavConfig) -> None:
        """Take new gains/mode live (a ground station's PARAM_SET). NavConfig validates stability, so
        an unstable set never gets here: constructing it raised ValueError naming the condition."""
        self.cfg = cfg
        self._max_gap_s = cfg.max_imu_gap_s
        self._update_gps_timeout()
        self._update_baro_cap()
        if self.vc is not None:
            old = self.vc
            new = VerticalChannel.single(cfg, old.h, old.v, self._lat_used)
            new.ab, new.bb, new.P, new.t_s, new.t_cov_s = old.ab, old.bb, list(old.P), old.t_s, old.t_cov_s
            new.transport_up_mps2 = old.transport_up_mps2
            new._run_n, new._run_t0, new._run_m0, new._run_meas = old._run_n, old._run_t0, old._run_m0, old._run_meas
            new.counts = old.counts
            self.vc = new

    def reinitialise(self, reason: str = "requested") -> bool:
        """Re-initialise navigation in flight from the aiding available now (the service calls this after
        a fault; the estimator itself after a runaway state or a clock jump): altitude from the newest
        valid GPS fix if GPS is valid, else from the newest baro sample with the datum (learnt from GPS
        and baro together when it was not known); vertical velocity from the fix when it has one, else 0;
        the covariance back to the in-flight alignment's large 1σ; tilt and gyro bias kept. Without any
        aiding navigation stops and alignment starts over (True only if navigating afterwards). Counted
        (``reinits``); ``degraded`` is set for ``degraded_hold_s``."""
        self.counters["reinits"] += 1
        self._t_repair = self._t_imu if self._t_imu is not None else -math.inf
        t = self._t_imu
        if t is None or not self._start_from_aiding(t, keep_state=True):
            self._back_to_alignment()
            return False
        del reason  # for the caller's log; the estimator logs nothing
        self.aligned_by = "reinitialised"
        return True

    # ------------------------------------------------------------------ faults
    def _fault(self, key: str) -> None:
        """Count an internal fault and repair it: re-initialise from the aiding (never raises)."""
        self.counters[key] += 1
        try:
            self.reinitialise(key)
        except Exception:
            self._back_to_alignment()

    def _check(self) -> None:
        """After an update: a non-finite or runaway state is re-initialised; a covariance that is not
        positive definite (round-off after many updates, a near-singular P) is repaired."""
        vc = self.vc
        if vc is None:
            return
        if not (-_H_LIMIT_M < vc.h < _H_LIMIT_M and -_V_LIMIT_MPS < vc.v < _V_LIMIT_MPS
                and -_AB_LIMIT_MPS2 < vc.ab < _AB_LIMIT_MPS2 and -_BB_LIMIT_M < vc.bb < _BB_LIMIT_M):
            self._fault("state_repairs")
            return
        if not _pd(vc.P):
            self.counters["cov_repairs"] += 1
            self._t_repair = self._t_imu if self._t_imu is not None else -math.inf
            vc.P = _repaired_cov(vc.P, vc.p["p0"])

    def _imu_time_refused(self, s: ImuSample) -> bool:
        """An IMU sample whose time does not follow the previous one (backwards, a duplicate, or a jump
        beyond ``max_coast_s``): refused and counted. A run of _CLOCK_RUN such samples that advance among
        themselves at IMU rate is a new time base (a clock reset): adopted, navigation re-initialised."""
        self.counters["imu_dt_bad"] += 1
        t = s.t_s
        if self._cand_n and self._cand_at == self._n_imu - 1 and self._cand_t < t <= self._cand_t + self._max_gap_s:
            self._cand_n += 1
        else:
            self._cand_n = 1 if -1e300 < t < 1e300 else 0
        self._cand_t = t
        self._cand_at = self._n_imu
        if self._cand_n < _CLOCK_RUN:
            return False
        self._cand_n = 0
        t_old = self._t_imu
        self._t_imu = t
        self._hist_n = 0
        if t_old is not None and t > t_old:
            # a gap longer than max_coast_s: too long to coast; the other sensors' clocks still hold. The
            # baro and GPS samples of the gap were refused as ahead of the IMU's clock, so the re-initialisation
            # finds no recent aiding and navigation aligns again, which levels the attitude: re-initialising
            # with the attitude from before a long gap diverged on a real flight (docs/estimator.md)
            self.counters["imu_gap_reinits"] += 1
            self._t_repair = t
            if self.vc is not None:
                self.reinitialise("imu gap")
            return False
        # the clock went back (a reset): the other sensors' times and the rates measured on the old one are void
        self.counters["imu_clock_resets"] += 1
        self._t_baro = None
        self._t_gps = None
        self._t_baro_ok = -math.inf
        self._t_gps_valid = -math.inf
        self._gps_valid_until = -math.inf
        self._gps_period = _Period(10.0)
        self._baro_period = _Period(_BARO_INTERVAL_MAX_S)
        self._fix = None
        self._t_repair = t
        self._back_to_alignment()
        return False

    def _back_to_alignment(self) -> None:
        vc = self.vc
        if vc is not None:
            self._prev_bb = vc.bb if -_BB_LIMIT_M < vc.bb < _BB_LIMIT_M else 0.0
            self._prev_ab = vc.ab if -_AB_LIMIT_MPS2 < vc.ab < _AB_LIMIT_MPS2 else 0.0
        self.vc = None
        self.phase = PHASE_ALIGN
        self._hist_n = 0
        self._a_first_t = math.nan
        self._reset_align()

    # ------------------------------------------------------------------ alignment
    def _reset_align(self) -> None:
        self._a_n = 0
        self._a_t0 = math.nan
        self._a_f = [0.0, 0.0, 0.0]
        self._a_w = [0.0, 0.0, 0.0]
        self._a_fmin = math.inf
        self._a_fmax = -math.inf
        self._a_wmax = 0.0
        self._a_gps_sum = 0.0
        self._a_gps_n = 0
        self._a_baro_sum = 0.0
        self._a_baro_n = 0
        # the window's baro samples as a least-squares line (times from the first one, for conditioning):
        # the vertical velocity of an in-flight alignment without GPS
        self._a_baro_t0 = math.nan
        self._a_baro_st = 0.0
        self._a_baro_stt = 0.0
        self._a_baro_sth = 0.0
        self._a_gps_moving = False

    def _align_imu(self, s: ImuSample) -> None:
        if self._a_n == 0:
            self._a_t0 = s.t_s
            if math.isnan(self._a_first_t):
                self._a_first_t = s.t_s
        fx, fy, fz = s.ax_mps2, s.ay_mps2, s.az_mps2
        f = self._a_f
        w = self._a_w
        f[0] += fx
        f[1] += fy
        f[2] += fz
        w[0] += s.gx_radps
        w[1] += s.gy_radps
        w[2] += s.gz_radps
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        self._a_fmin = min(self._a_fmin, fn)
        self._a_fmax = max(self._a_fmax, fn)
        self._a_wmax = max(self._a_wmax, math.sqrt(s.gx_radps**2 + s.gy_radps**2 + s.gz_radps**2))
        self._a_n += 1
        cfg = self.cfg
        # The still test compares the spread of |f| (not its value: the accelerometer scale is unknown)
        still = (self._a_fmax - self._a_fmin) < 2.0 * cfg.still_accel_mps2 and self._a_wmax < cfg.still_gyro_radps
        still = still and not self._a_gps_moving
        elapsed = s.t_s - self._a_t0
        if (not still and cfg.inflight_align_s > 0 and elapsed >= cfg.inflight_align_s
                and self._inflight_aiding(s.t_s)):
            # in-flight alignment (a restart in the air): the vehicle moves and the aiding is here;
            # waiting for stillness (or align_timeout_s) would leave it without a solution for a minute
            n = self._a_n
            if math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / n < 1e-3:
                self.counters["align_restarts"] += 1
                self._reset_align()
                return
            self.tilt.level(f[0] / n, f[1] / n, f[2] / n)
            if self._start_from_aiding(s.t_s, keep_state=False, baro_vz_up_mps=self._window_baro_vz_up()):
                self.counters["align_inflight"] += 1
                self.aligned_by = "in flight"
                return
        if elapsed < cfg.align_s:
            return
        forced = not still and (s.t_s - self._a_first_t) >= cfg.align_timeout_s
        if not still and not forced:
            self.counters["align_restarts"] += 1
            self._reset_align()
            return
        n = self._a_n
        f_up = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / n
        if f_up < 1e-3:  # no specific force at all (a free fall, a dead sensor): no tilt from it
            self.counters["align_restarts"] += 1
            self._reset_align()
            return
        if forced:
            self.counters["align_forced"] += 1
        self.aligned_by = "forced" if forced else "static"
        self.tilt.level(f[0] / n, f[1] / n, f[2] / n)
        if still:  # a moving vehicle's mean rate is not a bias
            self.gyro_bias = (w[0] / n, w[1] / n, w[2] / n)
        self._start_navigation(s.t_s, f_up if still else None)

    def _start_navigation(self, t_s: float, f_up_still_mps2: float | None) -> None:
        baro = self._a_baro_sum / self._a_baro_n if self._a_baro_n else math.nan
        gps = self._a_gps_sum / self._a_gps_n if self._a_gps_n else math.nan
        if math.isfinite(gps) and math.isfinite(baro):
            self.datum_m = gps - baro
            self.datum_known = True
            h0 = gps
        elif math.isfinite(gps):
            h0 = gps
        elif math.isfinite(baro):
            h0 = baro + self.datum_m  # datum 0 until the first fix (then shifted, counted as datum_late)
        else:
            h0 = 0.0
        self._lat_used = self.lat_deg
        self.vc = VerticalChannel.single(self.cfg, h0, 0.0, self.lat_deg)
        if f_up_still_mps2 is not None:
            # at rest the up specific force must equal g: what it lacks or exceeds is the vertical
            # accelerometer error (bias and scale along gravity), observable only now; it starts the
            # compensator state â, which the loop and the EKF then track (real IMUs are off by 0.1-0.3 m/s²)
            self.vc.ab = f_up_still_mps2 - float(self.vc.grav.g(h0))
            if not -_AB_LIMIT_MPS2 < self.vc.ab < _AB_LIMIT_MPS2:
                self.vc.ab = 0.0
        self._start_vc(t_s)

    def _start_vc(self, t_s: float) -> None:
        vc = self.vc
        assert vc is not None
        vc.t_s = t_s
        vc.t_cov_s = t_s
        # one set of gate and repair counts over every (re)start of the channel
        if self._vc_counts is None:
            self._vc_counts = vc.counts
        else:
            vc.counts = self._vc_counts
        self._hist_n = 0
        self._off_h = 0.0
        self._off_v = 0.0
        self.phase = PHASE_NAV

    def _aiding_now(self, t_s: float) -> tuple[float | None, float | None, float | None]:
        """(altitude, vertical velocity up, altitude 1σ) of the newest valid fix if GPS is valid at t_s."""
        f = self._fix
        if f is None or not t_s <= self._gps_valid_until or not abs(t_s - f.t_s) <= _MAX_LAG_S:
            return None, None, None
        vz = -f.vz_down_mps if math.isfinite(f.vz_down_mps) else None
        sig = f.alt_std_m if math.isfinite(f.alt_std_m) else None
        return f.alt_msl_m, vz, sig

    def _recent_baro(self, t_s: float) -> bool:
        return math.isfinite(self._baro_alt_m) and abs(t_s - self._t_baro_ok) <= max(1.0, 2.0 * self._baro_cap_s)

    def _inflight_aiding(self, t_s: float) -> bool:
        """Whether an in-flight alignment may start at t_s: a recent baro sample, and GPS valid or the baro
        datum known (learnt against GPS before: after an IMU gap the GPS may take seconds to come back, and
        the baro with that datum is an AMSL altitude already)."""
        return self._recent_baro(t_s) and (self.datum_known or self._aiding_now(t_s)[0] is not None)

    def _window_baro_vz_up(self) -> float | None:
        """The alignment window's baro climb rate (least-squares slope), None from fewer than 5 samples
        or less than 1 s of them."""
        n = self._a_baro_n
        if n < 5:
            return None
        st, sh = self._a_baro_st, self._a_baro_sum
        den = n * self._a_baro_stt - st * st
        if not den > 0.0 or not (self._t_baro_ok - self._a_baro_t0) >= 1.0:
            return None
        slope = (n * self._a_baro_sth - st * sh) / den
        return slope if abs(slope) <= _GPS_SPEED_MAX_MPS else None

    def _start_from_aiding(self, t_s: float, keep_state: bool, baro_vz_up_mps: float | None = None) -> bool:
        """Navigation (re)started at t_s from the newest aiding, with the in-flight 1σ (False: none).
        Without GPS: the altitude from the baro, the datum and the baro offset learnt before (kept), the
        vertical velocity ``baro_vz_up_mps`` (the alignment window's baro slope) or 0."""
        cfg = self.cfg
        gps_alt, gps_vz, gps_sig = self._aiding_now(t_s)
        baro_ok = self._recent_baro(t_s)
        old = self.vc
        bb = 0.0
        if gps_alt is not None:
            if baro_ok:
                self.datum_m = gps_alt - self._baro_alt_m
                self.datum_known = True
            h0 = gps_alt
            sig_h = max(cfg.inflight_alt_sigma_m, gps_sig or 0.0)
        elif baro_ok:
            # the baro's offset against GPS (bb) as learnt before: what the baro measures is h + bb
            bb = old.bb if old is not None else self._prev_bb
            if not -_BB_LIMIT_M < bb < _BB_LIMIT_M:
                bb = 0.0
            h0 = self._baro_alt_m + self.datum_m - bb
            sig_h = cfg.inflight_alt_sigma_m
        else:
            return False
        if gps_vz is not None and abs(gps_vz) <= _GPS_SPEED_MAX_MPS:
            v0 = gps_vz
        elif gps_alt is None and baro_vz_up_mps is not None:
            v0 = baro_vz_up_mps
        else:
            v0 = 0.0
        sig_v = cfg.inflight_vz_sigma_mps
        ab = 0.0
        if keep_state and old is not None and -_AB_LIMIT_MPS2 < old.ab < _AB_LIMIT_MPS2:
            ab = old.ab
        elif old is None:
            ab = self._prev_ab
        vc = VerticalChannel.single(cfg, h0, v0, self.lat_deg)
        vc.ab = ab
        vc.bb = bb
        sig_a = cfg.inflight_accel_sigma_mps2
        vc.P = [sig_h * sig_h, 0.0, 0.0, 0.0, sig_v * sig_v, 0.0, 0.0, sig_a * sig_a, 0.0, vc.P[9]]
        if old is not None:
            vc.transport_up_mps2 = old.transport_up_mps2 if math.isfinite(old.transport_up_mps2) else 0.0
        self._lat_used = self.lat_deg
        self.vc = vc
        self._start_vc(t_s)
        if not all(math.isfinite(x) for x in (self.tilt.dx, self.tilt.dy, self.tilt.dz)):
            self.tilt.dx, self.tilt.dy, self.tilt.dz = 0.0, 0.0, 1.0
        return True

    # ------------------------------------------------------------------ per sensor
    def _at(self, t: float) -> tuple[float, float] | tuple[None, None]:
        """INS altitude and velocity at time t, interpolated from the history (moved by every correction
        since); None if t is newer than the newest IMU sample (then the current state is the best there is)."""
        n = self._hist_n
        if n == 0:
            return None, None
        ht, hh, hv = self._hist_t, self._hist_h, self._hist_v
        j = (self._hist_i - 1) % _HIST
        if t >= ht[j]:
            return None, None
        oh, ov = self._off_h, self._off_v
        for _ in range(n - 1):
            k = (j - 1) % _HIST
            if ht[k] <= t:
                w = (t - ht[k]) / (ht[j] - ht[k])
                return hh[k] + w * (hh[j] - hh[k]) + oh, hv[k] + w * (hv[j] - hv[k]) + ov
            j = k
        return hh[j] + oh, hv[j] + ov  # older than the history: the oldest we have

    def _imu_stale(self, t_s: float) -> bool:
        """Whether a baro/GPS sample at t_s is newer than the newest IMU sample by more than
        ``max_imu_gap_s`` (the IMU is late or lost): the INS has no state at that time, and fusing it
        against the stale one would read the vehicle's motion since as a velocity and accelerometer-bias
        error (a 3 s IMU loss climbing at 6 m/s: â off by 1 m/s², v by 5 m/s after the gap). Kept for
        alignment and re-initialisation (the newest values), not fused; counted (``aiding_held``)."""
        t = self._t_imu
        if t is not None and t_s - t > self._max_gap_s:
            self.counters["aiding_held"] += 1
            return True
        return False

    def _time_ok(self, t_s: float) -> bool:
        """A baro/GPS sample time on the IMU's clock: finite, not far ahead of or behind the IMU."""
        if not -1e300 < t_s < 1e300:
            return False
        t = self._t_imu
        return t is None or (t - _MAX_LAG_S <= t_s <= t + _MAX_LEAD_S)

    def _update_gps_timeout(self) -> None:
        p = self._gps_period.period_s
        scaled = _PERIOD_FACTOR * p if math.isfinite(p) else 0.0
        self._gps_timeout_s = max(self.cfg.gps_timeout_s, min(scaled, _GPS_TIMEOUT_MAX_S))
        self._gps_valid_until = self._t_gps_valid + self._gps_timeout_s

    def _update_baro_cap(self) -> None:
        p = self._baro_period.period_s
        scaled = _PERIOD_FACTOR * p if math.isfinite(p) else 0.0
        self._baro_cap_s = max(self.cfg.max_baro_interval_s, min(scaled, _BARO_INTERVAL_MAX_S))

    def _baro(self, s: BaroSample) -> None:
        self.counters["baro"] += 1
        alt = s.alt_m
        t_s = s.t_s
        t_imu = self._t_imu
        if not (_BARO_ALT_MIN_M <= alt <= _BARO_ALT_MAX_M and -1e300 < t_s < 1e300) or (
                t_imu is not None and not t_imu - _MAX_LAG_S <= t_s <= t_imu + _MAX_LEAD_S):
            self.counters["baro_bad"] += 1  # not a pressure altitude, or not on the IMU's clock (_time_ok)
            return
        t_prev = self._t_baro
        if t_prev is not None and not t_s > t_prev:
            self.counters["baro_bad"] += 1
            return
        self._t_baro = t_s
        self._baro_alt_m = alt
        self._t_baro_ok = t_s
        dt, changed = self._baro_period.add(t_s)
        if changed:
            self._update_baro_cap()
        vc = self.vc
        if vc is None:
            if self._a_baro_n == 0:
                self._a_baro_t0 = t_s
            tb = t_s - self._a_baro_t0
            self._a_baro_sum += alt
            self._a_baro_n += 1
            self._a_baro_st += tb
            self._a_baro_stt += tb * tb
            self._a_baro_sth += tb * alt
            return
        if self._imu_stale(t_s):
            return
        if not dt > 0:
            dt = 0.0
        h_at, _ = self._at(t_s)
        h_before, v_before = vc.h, vc.v
        vc.baro_update(alt + self.datum_m, dt, self.gps_valid, h_at, self._baro_cap_s,
                       resumed=dt > self._baro_cap_s)
        self._off_h += vc.h - h_before
        self._off_v += vc.v - v_before
        self._check()

    def _horizontal_accel_gate(self, f: GpsFix) -> None:
        """Hold off the accelerometer tilt correction while GPS velocity shows a horizontal acceleration
        (the accelerometer then does not point along gravity). Velocities about 1 s apart, and a gate never
        below 3σ of their difference's noise, keep the receiver's velocity noise from holding it."""
        if not (math.isfinite(f.vn_mps) and math.isfinite(f.ve_mps)):
            return
        hist = self._vel_hist
        hist.append((f.t_s, f.vn_mps, f.ve_mps))
        while len(hist) > 2 and f.t_s - hist[1][0] >= 1.0:
            hist.popleft()
        t0, vn0, ve0 = hist[0]
        span = f.t_s - t0
        if span >= 0.5:
            a_h = math.hypot(f.vn_mps - vn0, f.ve_mps - ve0) / span
            # the difference of two fixes' velocities carries their noise, √2·σ_v per axis, so the gate is
            # never below 3σ of that over the span: a receiver with 0.15 m/s of velocity noise (the corpus's)
            # would otherwise hold the correction off at nearly every fix, unaccelerated or not
            sigma_v = max(self.cfg.gps_vel_noise_mps, f.vz_std_mps if math.isfinite(f.vz_std_mps) else 0.0)
            if a_h > max(self.cfg.tilt_accel_gate_mps2, 3.0 * math.sqrt(2.0) * sigma_v / span):
                self._tilt_hold_until = f.t_s + 2.0
                self.counters["tilt_held"] += 1

    def _gps_fix_ok(self, f: GpsFix) -> bool:
        """Every value of a fix within what a receiver can report (NaN = not given is allowed where the
        receiver may omit it: position, velocity, accuracies)."""
        if not (_GPS_ALT_MIN_M <= f.alt_msl_m <= _GPS_ALT_MAX_M) or not self._time_ok(f.t_s):
            return False
        lat, lon, vn, ve, vd = f.lat_deg, f.lon_deg, f.vn_mps, f.ve_mps, f.vz_down_mps
        v = _GPS_SPEED_MAX_MPS
        # x != x: NaN, allowed (not given); anything else must be inside the limits (inf is not)
        return ((lat != lat or -90.0 <= lat <= 90.0) and (lon != lon or -180.0 <= lon <= 180.0)
                and (vn != vn or -v <= vn <= v) and (ve != ve or -v <= ve <= v) and (vd != vd or -v <= vd <= v)
                and (f.alt_std_m != f.alt_std_m or 0.0 <= f.alt_std_m < 1e6)
                and (f.vz_std_mps != f.vz_std_mps or 0.0 <= f.vz_std_mps < 1e6))

    def _gps(self, f: GpsFix) -> None:
        self.counters["gps"] += 1
        if not f.valid:
            self.counters["gps_nofix"] += 1
            return
        if not self._gps_fix_ok(f) or (self._t_gps is not None and not f.t_s > self._t_gps):
            self.counters["gps_bad"] += 1
            return
        self._t_gps = f.t_s
        if math.isfinite(f.lat_deg) and math.isfinite(f.lon_deg):
            self.lat_deg, self.lon_deg = f.lat_deg, f.lon_deg
        dt, _ = self._gps_period.add(f.t_s)
        resumed = not dt <= self._gps_timeout_s  # a fix after an outage (or the first): a fresh gate run
        self._fix = f
        self._t_gps_valid = max(self._t_gps_valid, f.t_s)
        self._update_gps_timeout()
        vc = self.vc
        if vc is None:
            self._a_gps_sum += f.alt_msl_m
            self._a_gps_n += 1
            speed2 = sum(x * x for x in (f.vn_mps, f.ve_mps, f.vz_down_mps) if math.isfinite(x))
            if speed2 > self.cfg.still_gps_speed_mps**2:
                self._a_gps_moving = True
            return
        if abs(self.lat_deg - self._lat_used) > 0.1:
            self._lat_used = self.lat_deg
            vc.set_latitude(self.lat_deg)
            self._snap_of = None  # c0 changed: a new covariance snapshot for replay
        vc.set_horizontal_velocity(f.vn_mps, f.ve_mps)
        self._horizontal_accel_gate(f)
        if self._imu_stale(f.t_s):
            return
        if not self.datum_known and math.isfinite(self._baro_alt_m):
            # no fix during alignment: the baro datum is learnt at the first one
            self.datum_m = f.alt_msl_m - self._baro_alt_m
            self.datum_known = True
            vc.shift_altitude(self.datum_m)
            self._off_h += self.datum_m
            self.counters["datum_late"] += 1
        cfg = self.cfg
        alt_sig = vz_sig = None
        if cfg.use_receiver_accuracy:
            if math.isfinite(f.alt_std_m):
                alt_sig = f.alt_std_m
                if alt_sig < cfg.gps_alt_noise_floor_m:
                    self.counters["gps_acc_floored"] += 1  # UBX vAcc = 0: floored in gps_update
            if math.isfinite(f.vz_std_mps):
                vz_sig = f.vz_std_mps
        vz_up = -f.vz_down_mps if math.isfinite(f.vz_down_mps) else None
        h_at, v_at = self._at(f.t_s)
        h_before, v_before = vc.h, vc.v
        vc.gps_update(f.alt_msl_m, vz_up, alt_sig, vz_sig, h_at, v_at, resumed=resumed)
        self._off_h += vc.h - h_before
        self._off_v += vc.v - v_before
        self._check()
