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
  definite, a non-positive innovation variance, a numerical exception from the arithmetic
  (ArithmeticError, ValueError: a math domain or range error, numpy's LinAlgError) — is repaired at once
  (covariance floored, innovation variance floored at the measurement noise, the state re-initialised
  from the aiding available) and counted; NavSolution carries ``inputs_rejected``, ``repairs`` and
  ``degraded``.

Any other exception is a programming error and propagates (the service's barrier catches it).

Samples must come in time order per sensor. Baro and GPS samples are fused at their own time against
the INS altitude of that instant, from a short history (SPEC §6 [A], :mod:`hilnav.nav.history`, sized
from ``NavConfig.history_s``) that moves with every correction.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from math import asin, atan2, sqrt  # module globals: one lookup less each in solution()

import numpy as np

from hilnav.nav.alignment import Alignment
from hilnav.nav.attitude import Tilt
from hilnav.nav.config import NavConfig
from hilnav.nav.gating import A2_MAX, GPS_SPEED_MAX_MPS, MAX_LAG_S, W2_MAX, AidingClock, ClockWatch, baro_ok, gps_fix_ok
from hilnav.nav.history import InsHistory, capacity_for
from hilnav.nav.repair import cov_ok, repaired_cov
from hilnav.nav.status import AidSourceStatus, EstimatorStatus
from hilnav.nav.vertical import VerticalChannel, consider_var, var_at
from hilnav.samples import BUILDERS, PHASE_ALIGN, PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution

_new_solution = BUILDERS[NavSolution]  # NavSolution(...) without the frozen __init__'s cost

# a state this far off is a runaway, not an estimate (repaired: re-initialised from the aiding)
#: after a coasted IMU gap: the tilt's accelerometer correction runs with this time constant (s) for this
#: long (s). 200 Hz samples over 1 s average a 0.6 m/s² vibration down to ~0.2° of tilt noise
_TILT_REGAIN_TAU_S = 1.0
_TILT_REGAIN_S = 3.0
_H_LIMIT_M = 100000.0
_V_LIMIT_MPS = 2000.0
_AB_LIMIT_MPS2 = 50.0
_BB_LIMIT_M = 10000.0
# what a numerical fault in the filter's arithmetic raises (a math domain or range error, a division by
# zero, numpy's LinAlgError, a ValueError subclass): caught per sample, counted and repaired. Anything else
# is a programming error and propagates (the service's barrier is the last line: Fusion.ingest)
_NUMERIC_FAULTS = (ArithmeticError, ValueError)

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


class Estimator:
    """One vertical-channel navigation filter for the service and replay: the sample gating and time base
    (:mod:`hilnav.nav.gating`), the alignment window (:mod:`hilnav.nav.alignment`), the INS history
    (:mod:`hilnav.nav.history`) and the channel (:mod:`hilnav.nav.vertical`), wired here with the regimes'
    decisions and the fault repairs; :meth:`status` reports it (:mod:`hilnav.nav.status`)."""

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
        #: the baro's and GPS's times, rates and the timeouts that follow them
        self.clock = AidingClock(self.cfg.gps_timeout_s, self.cfg.max_baro_interval_s)
        self._clock_watch = ClockWatch()  # a new IMU time base being confirmed
        self._baro_alt_m = math.nan
        self._t_baro_ok = -math.inf  # the newest accepted baro sample, for re-initialisation
        self._fix: GpsFix | None = None  # the newest valid fix, for alignment and re-initialisation
        self._t_repair = -math.inf
        #: the INS state of the last IMU steps, for fusing baro and GPS at their own times
        self.history = InsHistory(capacity_for(self.cfg.history_s))
        self.align = Alignment()
        self._n_imu = 0
        self._vel_hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=64)
        self._tilt_hold_until = -math.inf
        # after a coasted IMU gap the tilt is re-learnt fast from the accelerometer until then (_TILT_REGAIN)
        self._tilt_fast_until = math.inf
        # the baro offset and the accelerometer error the channel had learnt when navigation last stopped (an
        # IMU gap too long to coast): the in-flight restart keeps â, and a restart from the baro alone (no GPS
        # to learn the offset again) keeps the offset with the datum (docs/estimator.md, In-flight alignment)
        self._prev_bb = 0.0
        self._prev_ab = 0.0
        # replay's covariance snapshots (raw_state): one per change of P, by identity
        self._snaps: list[tuple[float, ...]] = []
        self._snap_of: object = None
        self._snap_k = -1.0  # the newest snapshot's index, as the float raw_state returns
        self._vc_counts: dict[str, int] | None = None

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
                except _NUMERIC_FAULTS:  # a numerical fault: counted and repaired
                    self._fault("exceptions")
            elif kind is GpsFix:
                try:
                    self._gps(sample)  # type: ignore[arg-type]
                except _NUMERIC_FAULTS:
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
            a2 = ax * ax + ay * ay + az * az
            # within full scale; a NaN or an infinity fails the comparison too
            if not (a2 <= A2_MAX and gx * gx + gy * gy + gz * gz <= W2_MAX):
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
            elif (dt := t - t_prev) > self._max_gap_s:  # type: ignore[operator]
                if dt > self.cfg.max_coast_s:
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
                vc.coast(dt, self.cfg.gap_accel_sigma_mps2)
                self._check()
                vc = self.vc
                if vc is None:
                    return False
            else:
                self._t_imu = t
                bx, by, bz = self.gyro_bias
                # (the state's own health is checked after every baro/GPS update and coast: from validated
                # inputs and a bounded dt, this step cannot make it non-finite)
                # Tilt.step, VerticalChannel.propagate and InsHistory.push written out, the same operations in
                # the same order (test_the_written_out_hot_paths_are_their_references_bit_for_bit): their three
                # calls were two fifths of the step. Tilt.step is the reference (its docstring says why)
                wx, wy, wz = gx - bx, gy - by, gz - bz
                tilt = self.tilt
                dx, dy, dz = tilt.dx, tilt.dy, tilt.dz
                ex = dx + (dy * wz - dz * wy) * dt
                ey = dy + (dz * wx - dx * wz) * dt
                ez = dz + (dx * wy - dy * wx) * dt
                if (t >= self._tilt_hold_until and abs(a2 - tilt.g2_m2ps4) < tilt.gate_f2_m2ps4
                        and wx * wx + wy * wy + wz * wz < tilt.turn2_rad2ps2):
                    k = tilt.k_per_s * dt
                    inv = 1.0 / sqrt(a2)
                    ex += k * (-ax * inv - ex)
                    ey += k * (-ay * inv - ey)
                    ez += k * (-az * inv - ez)
                else:
                    tilt.gated += 1
                inv = 1.0 / sqrt(ex * ex + ey * ey + ez * ez)
                ex *= inv
                ey *= inv
                ez *= inv
                tilt.dx, tilt.dy, tilt.dz = ex, ey, ez
                a_up = -(ex * ax + ey * ay + ez * az)
                if t >= self._tilt_fast_until:
                    tilt.set_tau(self.cfg.tilt_tau_s)
                    self._tilt_fast_until = math.inf
                h = vc.h
                v = vc.v
                acc = (a_up - vc._g0 * (1.0 - vc._k1 * h + vc._k2 * h * h) - vc.ab
                       + vc.transport_up_mps2)
                v_new = v + acc * dt
                vc.h = h = h + 0.5 * (v + v_new) * dt
                vc.v = v_new
                vc.t_s += dt
                hist = self.history
                i = hist.i
                hist.t[i] = t
                hist.h[i] = h - hist.off_h
                hist.v[i] = v_new - hist.off_v
                hist.i = i + 1 if i < hist.last else 0
                hist.count += 1
                return True
            self.history.push(t, vc.h, vc.v)
            return True
        except _NUMERIC_FAULTS:
            self._fault("exceptions")
            return self.vc is not None and self._t_imu == s.t_s

    @property
    def gps_valid(self) -> bool:
        t = self._t_imu
        return t is not None and t <= self.clock.gps_valid_until

    @property
    def gps_timeout_s(self) -> float:
        """GPS is invalid when the newest valid fix is older than this: 2.5 periods of the receiver's
        measured rate, never below ``cfg.gps_timeout_s``, at most 5 s."""
        return self.clock.gps_timeout_s

    @property
    def baro_interval_cap_s(self) -> float:
        """The longest interval one baro correction of the loop spans: 2.5 measured baro periods, never
        below ``cfg.max_baro_interval_s``, at most 2 s."""
        return self.clock.baro_cap_s

    @property
    def reinits(self) -> int:
        """How often navigation was re-initialised (cheap: the service polls it every fusion step)."""
        return self.counters["reinits"]

    @property
    def degraded(self) -> bool:
        t = self._t_imu
        return t is not None and t - self._t_repair < self.cfg.degraded_hold_s

    def solution(self) -> NavSolution:
        vc = self.vc
        t = self._t_imu
        if vc is None or t is None:
            raise RuntimeError("no solution before the alignment has finished")
        h, v = vc.h, vc.v
        if not (-_H_LIMIT_M < h < _H_LIMIT_M and -_V_LIMIT_MPS < v < _V_LIMIT_MPS):
            self._check()  # a state broken from outside since the last update: re-initialised from the aiding
            vc = self.vc
            if vc is None:
                raise RuntimeError("no solution: a broken state without aiding restarted the alignment")
            h, v = vc.h, vc.v
        pr = vc.p
        var_h, var_v = vc.output_var()  # at the output instant, consider terms included
        if not (var_h > 0.0 and var_v > 0.0):  # only a covariance broken from outside gets here: repair it
            self.counters["cov_repairs"] += 1
            self._t_repair = t
            vc.P = repaired_cov(vc.P, pr.p0)
            var_h, var_v = vc.output_var()
            if not (var_h > 0.0 and var_v > 0.0):
                vc.P = repaired_cov([math.nan] * 10, pr.p0)
                vc.t_cov_s = vc.t_s
                var_h, var_v = vc.output_var()
        tilt = self.tilt
        # Tilt.roll_rad and pitch_rad written out: asin needs no clamp for a unit vector's component
        dx = tilt.dx
        pitch = asin(-dx) if -1.0 <= dx <= 1.0 else tilt.pitch_rad
        gps_valid = t <= self.clock.gps_valid_until
        c = self.counters
        cfg = self.cfg
        # positional: the builder's call by keyword costs twice its stores
        return _new_solution(
            t, h, -v, sqrt(var_h), sqrt(var_v), cfg.mode, self.phase, gps_valid, vc.ab, vc.bb,
            self._baro_alt_m + self.datum_m, self.lat_deg, self.lon_deg, atan2(tilt.dy, tilt.dz), pitch,
            vc.baro_ratio if not gps_valid else vc.gps_ratio, vc.c1_eff, vc.c2_eff, vc.c3_eff,
            c["imu_bad"] + c["imu_dt_bad"] + c["baro_bad"] + c["gps_bad"],
            c["state_repairs"] + c["cov_repairs"] + c["exceptions"] + vc.counts["innov_var_floored"],
            t - self._t_repair < cfg.degraded_hold_s,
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
                                pr.qa, vc.qab, pr.beta_a, vc.t_gps_s,  # type: ignore[union-attr]
                                pr.cons_h2, pr.cons_tau, pr.cons_v2))
            self._snap_k = float(len(self._snaps) - 1)
        return (self._t_imu, vc.h, vc.v, self._snap_k,  # type: ignore[return-value,union-attr]
                self.clock.gps_valid_until, self._baro_alt_m, self.datum_m)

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

    def status(self) -> EstimatorStatus:
        """What the estimator did so far, typed (:class:`~hilnav.nav.status.EstimatorStatus`): per aiding
        source the measurements fused and refused and the last test ratio, the gates' re-acquisitions,
        the re-initialisations and the totals NavSolution carries."""
        c = self.counters
        vcc = self._vc_counts or {}
        vc = self.vc
        t = self._t_imu
        floored = int(vcc.get("innov_var_floored", 0))

        def src(fused: str, rejected: str, ratio: float) -> AidSourceStatus:
            return AidSourceStatus(int(vcc.get(fused, 0)), int(vcc.get(rejected, 0)), float(ratio))

        return EstimatorStatus(
            t_s=math.nan if t is None else t,
            navigating=self.phase == PHASE_NAV and vc is not None,
            gps_valid=self.gps_valid,
            degraded=self.degraded,
            aligned_by=self.aligned_by,
            baro=src("baro_updates", "baro_rejected", vc.baro_ratio if vc is not None else 0.0),
            gps_alt=src("gps_updates", "gps_rejected", vc.gps_ratio if vc is not None else 0.0),
            gps_vel=src("gps_vel_updates", "gps_vel_rejected", vc.gps_vel_ratio if vc is not None else 0.0),
            gate_resets=int(vcc.get("gate_resets", 0)),
            baro_bias_resets=int(vcc.get("baro_bias_resets", 0)),
            vel_resets=int(vcc.get("vel_resets", 0)),
            reinits=c["reinits"],
            inputs_rejected=sum(c[k] for k in _REJECT_KEYS),
            repairs=sum(c[k] for k in _REPAIR_KEYS) + floored,
        )

    def reconfigure(self, cfg: NavConfig) -> None:
        """Take new gains/mode live (a ground station's PARAM_SET). NavConfig validates stability, so
        an unstable set never gets here: constructing it raised ValueError naming the condition."""
        self.cfg = cfg
        self._max_gap_s = cfg.max_imu_gap_s
        self.clock.set_floors(cfg.gps_timeout_s, cfg.max_baro_interval_s)
        capacity = capacity_for(cfg.history_s)
        if capacity != self.history.capacity:  # a new length: the ring starts empty (it refills in history_s)
            self.history = InsHistory(capacity)
        if self.vc is not None:
            self.vc = self.vc.reconfigured(cfg)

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
        except _NUMERIC_FAULTS:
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
        if not cov_ok(vc.P):
            self.counters["cov_repairs"] += 1
            self._t_repair = self._t_imu if self._t_imu is not None else -math.inf
            vc.P = repaired_cov(vc.P, vc.p.p0)

    def _imu_time_refused(self, s: ImuSample) -> bool:
        """An IMU sample whose time does not follow the previous one (backwards, a duplicate, or a jump
        beyond ``max_coast_s``): refused and counted. A run of _CLOCK_RUN such samples that advance among
        themselves at IMU rate is a new time base (a clock reset): adopted, navigation re-initialised."""
        self.counters["imu_dt_bad"] += 1
        t = s.t_s
        if not self._clock_watch.refused(t, self._n_imu, self._max_gap_s):
            return False
        t_old = self._t_imu
        self._t_imu = t
        self.history.clear()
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
        self.clock.void()
        self._t_baro_ok = -math.inf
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
        self.history.clear()
        self.align.stop()

    # ------------------------------------------------------------------ alignment
    def _align_imu(self, s: ImuSample) -> None:
        a = self.align
        a.add_imu(s)
        cfg = self.cfg
        still = a.still(cfg)
        elapsed = s.t_s - a.t0
        if (not still and cfg.inflight_align_s > 0 and elapsed >= cfg.inflight_align_s
                and self._inflight_aiding(s.t_s)):
            # in-flight alignment (a restart in the air): the vehicle moves and the aiding is here;
            # waiting for stillness (or align_timeout_s) would leave it without a solution for a minute
            if a.f_norm_mean() < 1e-3:
                self.counters["align_restarts"] += 1
                a.restart()
                return
            self.tilt.level(*a.mean_f())
            if self._start_from_aiding(s.t_s, keep_state=False,
                                       baro_vz_up_mps=a.baro_vz_up(self._t_baro_ok, GPS_SPEED_MAX_MPS)):
                self.counters["align_inflight"] += 1
                self.aligned_by = "in flight"
                return
        if elapsed < cfg.align_s:
            return
        forced = not still and (s.t_s - a.first_t_s) >= cfg.align_timeout_s
        if not still and not forced:
            self.counters["align_restarts"] += 1
            a.restart()
            return
        f_up = a.f_norm_mean()
        if f_up < 1e-3:  # no specific force at all (a free fall, a dead sensor): no tilt from it
            self.counters["align_restarts"] += 1
            a.restart()
            return
        if forced:
            self.counters["align_forced"] += 1
        self.aligned_by = "forced" if forced else "static"
        self.tilt.level(*a.mean_f())
        if still:  # a moving vehicle's mean rate is not a bias
            self.gyro_bias = a.mean_w()
        self._start_navigation(s.t_s, f_up if still else None)

    def _start_navigation(self, t_s: float, f_up_still_mps2: float | None) -> None:
        baro = self.align.baro_mean_m()
        gps = self.align.gps_mean_m()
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
        self.history.restart()
        self.phase = PHASE_NAV

    def _aiding_now(self, t_s: float) -> tuple[float | None, float | None, float | None]:
        """(altitude, vertical velocity up, altitude 1σ) of the newest valid fix if GPS is valid at t_s."""
        f = self._fix
        if f is None or not t_s <= self.clock.gps_valid_until or not abs(t_s - f.t_s) <= MAX_LAG_S:
            return None, None, None
        vz = -f.vz_down_mps if math.isfinite(f.vz_down_mps) else None
        sig = f.alt_std_m if math.isfinite(f.alt_std_m) else None
        return f.alt_msl_m, vz, sig

    def _recent_baro(self, t_s: float) -> bool:
        return math.isfinite(self._baro_alt_m) and abs(t_s - self._t_baro_ok) <= max(1.0, 2.0 * self.clock.baro_cap_s)

    def _inflight_aiding(self, t_s: float) -> bool:
        """Whether an in-flight alignment may start at t_s: a recent baro sample, and GPS valid or the baro
        datum known (learnt against GPS before: after an IMU gap the GPS may take seconds to come back, and
        the baro with that datum is an AMSL altitude already)."""
        return self._recent_baro(t_s) and (self.datum_known or self._aiding_now(t_s)[0] is not None)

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
        if gps_vz is not None and abs(gps_vz) <= GPS_SPEED_MAX_MPS:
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

    def _baro(self, s: BaroSample) -> None:
        c = self.counters
        c["baro"] += 1
        alt = s.alt_m
        t_s = s.t_s
        clock = self.clock
        t_imu = self._t_imu
        # not a pressure altitude, not on the IMU's clock, or not newer than the previous one
        dt = clock.take_baro(t_s) if baro_ok(alt, t_s, t_imu) else None
        if dt is None:
            c["baro_bad"] += 1
            return
        self._baro_alt_m = alt
        self._t_baro_ok = t_s
        vc = self.vc
        if vc is None:
            self.align.add_baro(t_s, alt)
            return
        # (the baro's rate makes this the aiding's hot path: _imu_stale's test, gps_valid and
        # InsHistory.shift are written out)
        if t_imu is not None and t_s - t_imu > self._max_gap_s:
            self._imu_stale(t_s)  # counted there
            return
        if not dt > 0:
            dt = 0.0
        hist = self.history
        # InsHistory.at's first test written out: a sample not older than the newest step (the common case)
        # is fused against the current state
        h_at = None if hist.count == 0 or t_s >= hist.t[hist.i - 1] else hist.at(t_s)[0]
        h_before, v_before = vc.h, vc.v
        cap = clock.baro_cap_s
        vc.baro_update(alt + self.datum_m, dt, t_imu is not None and t_imu <= clock.gps_valid_until, h_at, cap,
                       dt > cap)
        hist.off_h += vc.h - h_before
        hist.off_v += vc.v - v_before
        # _check's tests; it runs (again) only to repair
        if not (-_H_LIMIT_M < vc.h < _H_LIMIT_M and -_V_LIMIT_MPS < vc.v < _V_LIMIT_MPS
                and -_AB_LIMIT_MPS2 < vc.ab < _AB_LIMIT_MPS2 and -_BB_LIMIT_M < vc.bb < _BB_LIMIT_M
                and cov_ok(vc.P)):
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

    def _gps(self, f: GpsFix) -> None:
        self.counters["gps"] += 1
        if not f.valid:
            self.counters["gps_nofix"] += 1
            return
        if not gps_fix_ok(f, self._t_imu) or not self.clock.gps_in_order(f.t_s):
            self.counters["gps_bad"] += 1
            return
        if math.isfinite(f.lat_deg) and math.isfinite(f.lon_deg):
            self.lat_deg, self.lon_deg = f.lat_deg, f.lon_deg
        resumed = self.clock.take_gps(f.t_s)  # a fix after an outage (or the first): a fresh gate run
        self._fix = f
        vc = self.vc
        if vc is None:
            speed2 = sum(x * x for x in (f.vn_mps, f.ve_mps, f.vz_down_mps) if math.isfinite(x))
            self.align.add_gps(f.alt_msl_m, speed2, self.cfg.still_gps_speed_mps)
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
            self.history.shift(self.datum_m, 0.0)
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
        hist = self.history
        h_at, v_at = hist.at(f.t_s)
        h_before, v_before = vc.h, vc.v
        vc.gps_update(f.alt_msl_m, vz_up, alt_sig, vz_sig, h_at, v_at, resumed)
        hist.off_h += vc.h - h_before  # InsHistory.shift
        hist.off_v += vc.v - v_before
        self._check()
