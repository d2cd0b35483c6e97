"""The Estimator: samples in, NavSolutions out. Pure: no I/O, no clock, no logging per sample.

Regimes (the paper's): *initialisation* — static alignment while the vehicle is still (level from the
mean specific force, gyro bias from the mean rate, baro datum against GPS) — then *navigation*:
tilt from the gyros corrected by the accelerometer, f_D into the vertical channel, the damping loop on
each baro sample, the EKF update on each valid GPS fix (K = 0, i.e. no update, while GPS is invalid).

Samples must come in time order per sensor; an IMU sample that is older than or as old as the previous
one is dropped and counted (replayed logs have duplicates). Baro and GPS samples are fused at their
own time against the INS altitude of that instant, from a short history (SPEC §6 [A]).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence

import numpy as np

from hilnav.nav.attitude import Tilt
from hilnav.nav.config import NavConfig
from hilnav.nav.vertical import VerticalChannel
from hilnav.samples import PHASE_ALIGN, PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution, builder

_HIST = 512  # INS history ring (≥ 0.5 s at 1 kHz)
_new_solution = builder(NavSolution)  # NavSolution(...) without the frozen __init__'s cost


class Estimator:
    """One vertical-channel navigation filter for the service and replay."""

    def __init__(self, cfg: NavConfig | None = None) -> None:
        self.cfg = cfg or NavConfig()
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "baro", "gps", "imu_dt_bad", "imu_gaps", "baro_bad", "gps_nofix", "gps_bad",
                "align_restarts", "align_forced", "datum_late", "tilt_held",
            ),
            0,
        )
        self.phase = PHASE_ALIGN
        self.vc: VerticalChannel | None = None
        self.tilt = Tilt(self.cfg.tilt_tau_s, self.cfg.tilt_gate_mps2, turn_gate_radps=self.cfg.tilt_turn_gate_radps)
        self.gyro_bias = (0.0, 0.0, 0.0)
        self.datum_m = 0.0  # GPS altitude minus baro pressure altitude
        self.datum_known = False
        self.lat_deg = self.cfg.lat_deg
        self.lon_deg = math.nan
        self._lat_used = self.cfg.lat_deg
        self._max_gap_s = self.cfg.max_imu_gap_s
        self._t_imu: float | None = None
        self._t_baro: float | None = None
        self._t_gps_valid = -math.inf
        self._baro_alt_m = math.nan
        self._hist_t = [0.0] * _HIST
        self._hist_h = [0.0] * _HIST
        self._hist_v = [0.0] * _HIST
        self._hist_i = 0
        self._hist_n = 0
        self._n_imu = 0
        self._vel_hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=64)
        self._tilt_hold_until = -math.inf
        self._a_first_t = math.nan
        self._reset_align()

    # ------------------------------------------------------------------ public
    def step(self, sample: ImuSample | BaroSample | GpsFix) -> NavSolution | None:
        """Consume one sample; a NavSolution after each IMU sample once navigating, else None."""
        if self.update(sample):
            return self.solution()
        return None

    def update(self, sample: ImuSample | BaroSample | GpsFix) -> bool:
        """Consume one sample without building a solution; True when a new solution is available
        (only ever after an IMU sample)."""
        if type(sample) is not ImuSample:
            kind = type(sample)
            if kind is BaroSample:
                self._baro(sample)  # type: ignore[arg-type]
            elif kind is GpsFix:
                self._gps(sample)  # type: ignore[arg-type]
            else:
                raise TypeError(f"Estimator.step takes ImuSample, BaroSample or GpsFix, not {kind.__name__}")
            return False
        # the IMU step, inline: the per-sample hot path (hilnav bench); plain attribute counters
        s = sample
        self._n_imu += 1
        t_prev = self._t_imu
        t = s.t_s
        if t_prev is not None and not t > t_prev:  # duplicate or out of order (also catches NaN)
            self.counters["imu_dt_bad"] += 1
            return False
        self._t_imu = t
        vc = self.vc
        if vc is None:
            self._align_imu(s)
            vc = self.vc
            if vc is None:
                return False
        elif t - t_prev > self._max_gap_s:  # type: ignore[operator]
            # samples lost: what happened in the gap is unknown, and holding this one sample over it would
            # integrate its vibration into metres per second. Coast instead: no acceleration over the gap
            # (the covariance takes an unknown acceleration over the gap), attitude from this sample on.
            self.counters["imu_gaps"] += 1
            self.tilt.step(s.ax_mps2, s.ay_mps2, s.az_mps2, 0.0, 0.0, 0.0, 0.0, False)
            vc.coast(t - t_prev, self.cfg.gap_accel_sigma_mps2)  # type: ignore[operator]
        else:
            dt = t - t_prev  # type: ignore[operator]
            bx, by, bz = self.gyro_bias
            vc.propagate(-self.tilt.step(
                s.ax_mps2, s.ay_mps2, s.az_mps2, s.gx_radps - bx, s.gy_radps - by, s.gz_radps - bz, dt,
                t >= self._tilt_hold_until,
            ), dt)
        # the INS history, for fusing baro and GPS at their own sample times
        i = self._hist_i
        self._hist_t[i] = t
        self._hist_h[i] = vc.h
        self._hist_v[i] = vc.v
        self._hist_i = i + 1 if i + 1 < _HIST else 0
        if self._hist_n < _HIST:
            self._hist_n += 1
        return True

    @property
    def gps_valid(self) -> bool:
        t = self._t_imu
        return t is not None and (t - self._t_gps_valid) <= self.cfg.gps_timeout_s

    def solution(self) -> NavSolution:
        vc = self.vc
        if vc is None or self._t_imu is None:
            raise RuntimeError("no solution before the alignment has finished")
        tilt = self.tilt
        gps_valid = self.gps_valid
        return _new_solution(
            t_s=self._t_imu,
            alt_m=vc.h,
            vz_down_mps=-vc.v,
            alt_std_m=math.sqrt(vc.P[0]),
            vz_std_mps=math.sqrt(vc.P[4]),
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
        )

    def raw_state(self) -> tuple[float, float, float, float, float, float, float, float]:
        """What the core of :meth:`solution` is computed from, as a plain tuple, for callers that keep
        every step (replay): (t_s, h, v_up, P00, P11, t of the last valid fix, baro_alt_m, datum_m).
        :meth:`state_columns` turns a run of them into the solution's numbers at once; here nothing is
        computed, which is what makes it cheap. Call it only after :meth:`update` returned True."""
        vc = self.vc
        p = vc.P  # type: ignore[union-attr]
        return (self._t_imu, vc.h, vc.v, p[0], p[4], self._t_gps_valid,  # type: ignore[return-value,union-attr]
                self._baro_alt_m, self.datum_m)

    def state_columns(self, raw: Sequence[float]) -> tuple[np.ndarray, ...]:
        """:meth:`raw_state` tuples, concatenated in one flat sequence (``list.extend``: no tuple is
        kept, so the cyclic GC has nothing to look at), as the columns (t_s, alt_m, vz_down_mps,
        alt_std_m, vz_std_mps, gps_valid, baro_alt_m): bit for bit the numbers of :meth:`solution` at
        those steps (numpy's float64 negation, subtraction, addition and sqrt round as Python's floats
        do). The GPS timeout is the current config's (replay never reconfigures)."""
        t, h, v, p00, p11, t_gps, baro, datum = np.fromiter(raw, float, len(raw)).reshape(-1, 8).T
        return (t.copy(), h.copy(), -v, np.sqrt(p00), np.sqrt(p11), (t - t_gps) <= self.cfg.gps_timeout_s,
                baro + datum)

    def all_counters(self) -> dict[str, int]:
        """The estimator's counters and the vertical channel's (gate rejections, resets)."""
        out = dict(self.counters)
        out["imu"] = self._n_imu
        if self.vc is not None:
            out.update({k: int(v) for k, v in self.vc.counts.items()})
        out["tilt_gated"] = self.tilt.gated
        return out

    def reconfigure(self, cfg: NavConfig) -> None:
        """Take new gains/mode live (a ground station's PARAM_SET). NavConfig validates stability, so
        an unstable set never gets here: constructing it raised ValueError naming the condition."""
        self.cfg = cfg
        self._max_gap_s = cfg.max_imu_gap_s
        if self.vc is not None:
            old = self.vc
            new = VerticalChannel.single(cfg, old.h, old.v, self._lat_used)
            new.ab, new.bb, new.P, new.t_s, new.t_cov_s = old.ab, old.bb, list(old.P), old.t_s, old.t_cov_s
            new.transport_up_mps2 = old.transport_up_mps2
            new._last_baro_ok_s, new._last_gps_ok_s = old._last_baro_ok_s, old._last_gps_ok_s
            new.counts = old.counts
            self.vc = new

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
        if s.t_s - self._a_t0 < cfg.align_s:
            return
        # The still test compares the spread of |f| (not its value: the accelerometer scale is unknown)
        still = (self._a_fmax - self._a_fmin) < 2.0 * cfg.still_accel_mps2 and self._a_wmax < cfg.still_gyro_radps
        forced = not still and (s.t_s - self._a_first_t) >= cfg.align_timeout_s
        if not still and not forced:
            self.counters["align_restarts"] += 1
            self._reset_align()
            return
        if forced:
            self.counters["align_forced"] += 1
        n = self._a_n
        self.tilt.level(f[0] / n, f[1] / n, f[2] / n)
        f_up = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / n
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
            h0 = baro  # datum 0 until the first fix (then shifted, counted as datum_late)
        else:
            h0 = 0.0
        self._lat_used = self.lat_deg
        self.vc = VerticalChannel.single(self.cfg, h0, 0.0, self.lat_deg)
        if f_up_still_mps2 is not None:
            # at rest the up specific force must equal g: what it lacks or exceeds is the vertical
            # accelerometer error (bias and scale along gravity), observable only now; it starts the
            # compensator state â, which the loop and the EKF then track (real IMUs are off by 0.1-0.3 m/s²)
            self.vc.ab = f_up_still_mps2 - float(self.vc.grav.g(h0))
        self.vc.t_s = t_s
        self.vc.t_cov_s = t_s
        self.vc._last_baro_ok_s = t_s
        self.vc._last_gps_ok_s = t_s
        self.phase = PHASE_NAV

    # ------------------------------------------------------------------ per sensor
    def _at(self, t: float) -> tuple[float, float] | tuple[None, None]:
        """INS altitude and velocity at time t, interpolated from the history; None if t is newer
        than the newest IMU sample (then the current state is the best there is)."""
        n = self._hist_n
        if n == 0:
            return None, None
        ht, hh, hv = self._hist_t, self._hist_h, self._hist_v
        j = (self._hist_i - 1) % _HIST
        if t >= ht[j]:
            return None, None
        for _ in range(n - 1):
            k = (j - 1) % _HIST
            if ht[k] <= t:
                w = (t - ht[k]) / (ht[j] - ht[k])
                return hh[k] + w * (hh[j] - hh[k]), hv[k] + w * (hv[j] - hv[k])
            j = k
        return hh[j], hv[j]  # older than the history: the oldest we have

    def _baro(self, s: BaroSample) -> None:
        self.counters["baro"] += 1
        alt = s.alt_m
        if not math.isfinite(alt):
            self.counters["baro_bad"] += 1
            return
        self._baro_alt_m = alt
        vc = self.vc
        if vc is None:
            self._a_baro_sum += alt
            self._a_baro_n += 1
            self._t_baro = s.t_s
            return
        t_prev = self._t_baro
        if t_prev is not None and not s.t_s > t_prev:
            self.counters["baro_bad"] += 1
            return
        self._t_baro = s.t_s
        dt = s.t_s - t_prev if t_prev is not None else 0.0
        h_at, _ = self._at(s.t_s)
        vc.baro_update(alt + self.datum_m, dt, self.gps_valid, h_at)

    def _horizontal_accel_gate(self, f: GpsFix) -> None:
        """Hold off the accelerometer tilt correction while GPS velocity shows a horizontal acceleration
        (the accelerometer then does not point along gravity). Velocities about 1 s apart keep the
        receiver's velocity noise (≈0.05 m/s) well below the gate."""
        if not (math.isfinite(f.vn_mps) and math.isfinite(f.ve_mps)):
            return
        hist = self._vel_hist
        hist.append((f.t_s, f.vn_mps, f.ve_mps))
        while len(hist) > 2 and f.t_s - hist[1][0] >= 1.0:
            hist.popleft()
        t0, vn0, ve0 = hist[0]
        if f.t_s - t0 >= 0.5:
            a_h = math.hypot(f.vn_mps - vn0, f.ve_mps - ve0) / (f.t_s - t0)
            if a_h > self.cfg.tilt_accel_gate_mps2:
                self._tilt_hold_until = f.t_s + 2.0
                self.counters["tilt_held"] += 1

    def _gps(self, f: GpsFix) -> None:
        self.counters["gps"] += 1
        if not f.valid:
            self.counters["gps_nofix"] += 1
            return
        if math.isfinite(f.lat_deg) and math.isfinite(f.lon_deg):
            self.lat_deg, self.lon_deg = f.lat_deg, f.lon_deg
        vc = self.vc
        if vc is None:
            self._a_gps_sum += f.alt_msl_m
            self._a_gps_n += 1
            self._t_gps_valid = f.t_s
            return
        if abs(self.lat_deg - self._lat_used) > 0.1:
            self._lat_used = self.lat_deg
            vc.set_latitude(self.lat_deg)
        vc.set_horizontal_velocity(f.vn_mps, f.ve_mps)
        self._horizontal_accel_gate(f)
        if not self.datum_known and math.isfinite(self._baro_alt_m):
            # no fix during alignment: the baro datum is learnt at the first one
            self.datum_m = f.alt_msl_m - self._baro_alt_m
            self.datum_known = True
            vc.shift_altitude(self.datum_m)
            for i in range(_HIST):
                self._hist_h[i] += self.datum_m
            self.counters["datum_late"] += 1
        cfg = self.cfg
        alt_sig = f.alt_std_m if cfg.use_receiver_accuracy and math.isfinite(f.alt_std_m) else None
        vz_up = -f.vz_down_mps if math.isfinite(f.vz_down_mps) else None
        vz_sig = f.vz_std_mps if cfg.use_receiver_accuracy and math.isfinite(f.vz_std_mps) else None
        h_at, v_at = self._at(f.t_s)
        vc.gps_update(f.alt_msl_m, vz_up, alt_sig, vz_sig, h_at, v_at)
        self._t_gps_valid = max(self._t_gps_valid, f.t_s)
