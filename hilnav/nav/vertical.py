"""The vertical channel: INS mechanization, the third-order damping loop with adaptive coefficients,
and the control-signal EKF (SPEC §2, §4, §5, §6), for one filter (floats, the service) and for a batch
of N filters (numpy arrays of shape (N,), the Monte Carlo study). The equations below are written entry
by entry and run on either; the batch runs its covariance and gains on stacked arrays
(:mod:`hilnav.nav.batch_ops`), the same operations in the same order, so bit for bit the same numbers.

State (up-positive), kept in *reset form* (SPEC §6: resetting the INS by the estimate each step and
zeroing the error state is equivalent to eq. 16 and keeps h bounded):

    h    altitude estimate (m)                 v    vertical velocity estimate (m/s, up)
    ab   vertical accelerometer error estimate (m/s², the compensator state â of Fig. 1)
    bb   barometer bias estimate (m; only the ``kalman`` mode estimates it, the others keep 0)

Error state of the covariance P (4×4, 10 unique entries p00..p33):

    e = [eh, ev, ea, eb] = [h - h_true, v - v_true, (accel error) - ab, (baro bias) - bb]
    eh' = ev,  ev' = c0 eh + ea + w_a,  ea' = -beta_a ea + w_ab,  eb' = -eb / tau_B + w_B

The baro difference Dh = h - (h_B - bb) = eh - eb - v_B, i.e. H_baro = [1, 0, 0, -1]. Every correction,
the loop's and the Kalman filter's, is ``x -= K·nu`` with the covariance updated in Joseph form for
that gain (valid for any K), so the streamed 1σ is that of the closed loop (SPEC §6 [A]).

Discretisation choices [A] (documented in the README):
* the loop's control input u·Δt (SPEC §5/§6 step 3-4) for one baro interval T is applied when the baro
  sample arrives, with Dh held over the interval: K_loop = [C1·m, C2·m, C3, 0]·T, m = f(b·Dh)/(b·Dh)
  the adaptive law's multiplier. This equals the per-IMU-step form to O(C1·T) (0.3 % at the paper's
  gains and 10 Hz) and makes the loop's correction and its covariance the same update;
* the covariance is propagated over the interval since the previous update with the paper's
  Φ = I + FΔt + F²Δt²/2 and Q to third order in Δt, so the IMU step itself costs a few flops.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from hilnav.nav import batch_ops as ops
from hilnav.nav.channel_params import ChannelParams
from hilnav.nav.config import NavConfig
from hilnav.nav.gravity import GravityModel
from hilnav.nav.laws import Law, multiplier_array, multiplier_scalar


class _ScalarOps:
    """The few array operations the equations use, for plain floats (one filter)."""

    @staticmethod
    def where(c: Any, a: Any, b: Any) -> Any:
        return a if c else b

    sqrt = staticmethod(math.sqrt)
    exp = staticmethod(math.exp)
    maximum = staticmethod(max)

    @staticmethod
    def count(mask: Any) -> int:
        return 1 if mask else 0

    @staticmethod
    def and_(a: Any, b: Any) -> Any:
        return a and b

    @staticmethod
    def and_not(a: Any, b: Any) -> Any:
        return a and not b

    @staticmethod
    def follow(x: Any, use: Any, kalman: Any, w: Any, resid: Any) -> Any:
        """x + w·resid where the update was ``use``d, the mode is not ``kalman`` and resid is finite, else
        x (unchanged: not x + 0.0, which would turn -0.0 into 0.0): the offset follower's step."""
        return x + w * resid if use and not kalman and math.isfinite(resid) else x


class _ArrayOps:
    """The same operations elementwise, for a batch of filters (numpy arrays of shape (N,))."""

    where = staticmethod(np.where)
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    maximum = staticmethod(np.maximum)

    @staticmethod
    def count(mask: Any) -> Any:
        return np.asarray(mask, dtype=np.int64)

    @staticmethod
    def and_(a: Any, b: Any) -> Any:
        return a & b

    @staticmethod
    def and_not(a: Any, b: Any) -> Any:
        return a & ~b

    @staticmethod
    def follow(x: Any, use: Any, kalman: Any, w: Any, resid: Any) -> Any:
        move = use & ~kalman & np.isfinite(resid)
        # resid masked first: a non-finite one where the mask is off must not reach the sum
        return x + np.where(move, w * np.where(move, resid, 0.0), 0.0)


# Gauss–Hermite quadrature of E[z²·φ(z)] for z ~ N(0, 1) (the adaptive laws' moments, _law_moments):
# the multiplier is even, so the positive nodes with doubled weights suffice. 32 nodes (16 used): γ within
# 1e-5 and the spread within 2e-5 at S = 1 m² (Table 1's baro), 0.2 % and 3 % at S = 4 m² (the floor's and
# the clamp's kinks at |x| = 4 then lie inside the bulk), against a fine direct integration
_GH_Z, _GH_W = np.polynomial.hermite_e.hermegauss(32)
_GH_POS = _GH_Z > 0
_GH_NODES = _GH_Z[_GH_POS]
_GH_Z2W = 2.0 * _GH_W[_GH_POS] * _GH_NODES**2 / math.sqrt(2.0 * math.pi)
_GH_NODES_LIST = [float(z) for z in _GH_NODES]
_GH_Z2W_LIST = [float(w) for w in _GH_Z2W]

_UPDATES = {"baro": "baro_updates", "gps": "gps_updates", "gps_v": "gps_vel_updates"}
_REJECTED = {"baro": "baro_rejected", "gps": "gps_rejected", "gps_v": "gps_vel_rejected"}
_GATES = tuple(_UPDATES)


def _phi_p(p00: Any, p01: Any, p02: Any, p11: Any, p12: Any, p22: Any, d: Any, c0: Any, beta_a: Any) -> tuple[Any, ...]:
    """Φ's (h, v) rows over ``d`` (Φ = I + FΔ + F²Δ²/2, eq. 9) and rows 0-1 of Φ·P over the (h, v, a)
    block: (a00, a02, a10, a12, m00, m01, m02, m10, m11, m12); a01 = d, a11 = a00."""
    d2 = d * d
    a00 = 1.0 + 0.5 * c0 * d2
    a02 = 0.5 * d2
    a10 = c0 * d
    a12 = d - 0.5 * beta_a * d2
    return (a00, a02, a10, a12,
            a00 * p00 + d * p01 + a02 * p02, a00 * p01 + d * p11 + a02 * p12, a00 * p02 + d * p12 + a02 * p22,
            a10 * p00 + a00 * p01 + a12 * p02, a10 * p01 + a00 * p11 + a12 * p12, a10 * p02 + a00 * p12 + a12 * p22)


def var_at(p00: Any, p01: Any, p02: Any, p11: Any, p12: Any, p22: Any, d: Any, c0: Any, qa: Any, qab: Any,
           beta_a: Any) -> tuple[Any, Any]:
    """Altitude and velocity variances of P propagated over ``d`` seconds without an update: the (0, 0) and
    (1, 1) entries of Φ P Φᵀ + Q of :meth:`VerticalChannel._propagate_cov` (eq. 9; both from
    :func:`_phi_p`), so that the 1σ of every output instant is the covariance's own (``d`` = 0 gives P itself).
    Works on floats and on numpy arrays alike: the replay computes a whole run's columns with it."""
    a00, a02, a10, a12, m00, m01, m02, m10, m11, m12 = _phi_p(p00, p01, p02, p11, p12, p22, d, c0, beta_a)
    d2 = d * d
    d3 = d2 * d
    # Q: white acceleration noise qa and the accelerometer error's random walk qab, integrated exactly
    # for F without c0 (c0·d² < 1 % for d < 60 s): h gets qa d³/3 + qab d⁵/20, v qa d + qab d³/3
    return (m00 * a00 + m01 * d + m02 * a02 + qa * d3 / 3.0 + qab * d3 * d2 / 20.0,
            m10 * a10 + m11 * a00 + m12 * a12 + qa * d + qab * d3 / 3.0)


def consider_var(dt_gps_s: Any, cons_h2: Any, cons_tau_s: Any, cons_v2: Any) -> tuple[Any, Any]:
    """The 1σ's consider terms ``dt_gps_s`` after the last accepted GPS altitude (NavConfig's outage_*):
    the altitude's 2σ_w²·Δt/(Δt + τ), the structure function of the GPS − baro wander the flights show,
    and the velocity's q·Δt. Plain arithmetic, so floats and numpy arrays round alike (the replay's
    columns are bit for bit the service's solutions)."""
    return cons_h2 * dt_gps_s / (dt_gps_s + cons_tau_s), cons_v2 * dt_gps_s



class VerticalChannel:
    """One vertical-channel filter on floats (the service, replay); :class:`BatchChannel`, its subclass,
    runs N of them on numpy arrays (the Monte Carlo study). The equations are written once, entry by entry
    on ``self.xp``'s operations; the batch evaluates the same operations on stacked arrays (its
    docstring), and keeps one gate run per element."""

    xp: Any = _ScalarOps

    def __init__(self, params: ChannelParams, alt0_m: Any, vz_up0_mps: Any, lat_deg: float) -> None:
        self.p = params
        #: the accelerometer error's random-walk PSD in force: the configured one, or its online
        #: estimate (accel_bias_adapt_n > 0, :meth:`_adapt_bias_walk`)
        self.qab: float = params.qab
        self.set_latitude(lat_deg)
        zero = self._zeros(alt0_m)
        self.t_s = 0.0
        self.h: Any = alt0_m * 1.0
        self.v: Any = vz_up0_mps * 1.0
        self.ab: Any = zero * 1.0
        self.bb: Any = zero * 1.0
        p0 = params.p0
        self.P: list[Any] = [zero + p0[0], zero, zero, zero, zero + p0[1], zero, zero, zero + p0[2], zero,
                             zero + p0[3]]
        self.t_cov_s = 0.0
        self._phi_cache: dict[float, tuple[Any, ...]] = {}  # _propagate_cov's coefficients per interval
        #: the time of the last accepted GPS altitude (the consider terms grow from it)
        self.t_gps_s: Any = zero * 1.0
        self.transport_up_mps2: Any = 0.0
        # the gates' runs of consecutive rejections (SPEC §9, docs/estimator.md "Gates"): per gate the
        # number of rejected samples in the run, the time and measurement of its first sample, the last one's
        self._run_n: dict[str, Any] = {k: zero * 0 for k in _GATES}
        self._run_t0: dict[str, Any] = {k: zero * 1.0 for k in _GATES}
        self._run_m0: dict[str, Any] = {k: zero * 1.0 for k in _GATES}
        self._run_meas: dict[str, Any] = {k: zero * 1.0 for k in _GATES}
        self._was_reset: Any = False
        # the latest baro altitude (datum applied), when it came and how long it stands for (the loop's
        # correction interval cap), and the time of the last offset step ([H], below)
        self._baro_meas_m: Any = zero + math.nan
        self._t_baro_meas_s = -math.inf
        self._baro_fresh_s = params.t_baro_max
        self._t_offset_s = 0.0
        # covariance matching ([H], _matched_r): a window of innovation² − H P⁻ Hᵀ per sensor, one filter only
        self._adapt: dict[str, collections.deque[float]] = {
            "baro": collections.deque(maxlen=max(1, params.adapt_n)),
            "gps": collections.deque(maxlen=max(1, params.adapt_n)),
        }
        # the bias walk's adaptation ([H], _adapt_bias_walk): (Δab², Δt) per GPS epoch, and the bias and
        # time at the last accepted epoch
        self._bias_steps: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=max(1, params.bias_adapt_n))
        self._bias_ref: tuple[float, float] | None = None
        self._reset_bias: Any = False  # a baro re-acquisition moves the baro bias (GPS valid and accepted)
        # diagnostics of the last updates
        self.baro_innov_m: Any = zero * 1.0
        self.baro_ratio: Any = zero * 1.0
        self.gps_ratio: Any = zero * 1.0
        self.gps_vel_ratio: Any = zero * 1.0
        self.c1_eff: Any = zero + params.c1
        self.c2_eff: Any = zero + params.c2
        self.c3_eff: Any = zero + params.c3
        #: when a list, every update's gain (k0, k1, k2, k3) is appended to it, in the order applied
        #: (the study's exact covariance recursion replays a linear row's gains: hilnav.study.exact)
        self.gain_trace: list[tuple[Any, Any, Any, Any]] | None = None
        self.counts: dict[str, Any] = {
            "baro_updates": zero * 0, "baro_rejected": zero * 0, "gps_updates": zero * 0,
            "gps_rejected": zero * 0, "gps_vel_updates": zero * 0, "gps_vel_rejected": zero * 0,
            "gate_resets": zero * 0, "baro_bias_resets": zero * 0, "vel_resets": zero * 0,
            "innov_var_floored": zero * 0,
        }
        self.counts = {k: self._zeros_int(alt0_m) for k in self.counts}

    @staticmethod
    def _zeros(like: Any) -> Any:
        return 0.0

    @staticmethod
    def _zeros_int(like: Any) -> Any:
        return 0

    # ------------------------------------------------------------------ construction
    @classmethod
    def single(cls, cfg: NavConfig, alt0_m: float = 0.0, vz_up0_mps: float = 0.0,
               lat_deg: float | None = None) -> VerticalChannel:
        return VerticalChannel(ChannelParams.of(cfg), float(alt0_m), float(vz_up0_mps),
                               cfg.lat_deg if lat_deg is None else lat_deg)

    @classmethod
    def batch(cls, configs: Sequence[NavConfig], alt0_m: Any, vz_up0_mps: Any,
              lat_deg: float = 45.0) -> BatchChannel:
        """One filter per config; alt0/vz0 of shape (N,) with N = len(configs). ValueError for configs
        that do not share the noise model and gates, or that ask for an online adaptation
        (noise_adapt_n, accel_bias_adapt_n > 0: one filter's innovation statistics, not run in a batch)."""
        n = len(configs)
        alt0 = np.asarray(alt0_m, dtype=float)
        if alt0.shape != (n,):
            raise ValueError(f"alt0_m must have shape ({n},), got {alt0.shape}")
        params = ChannelParams.batched(configs)
        return BatchChannel(params, alt0, np.asarray(vz_up0_mps, dtype=float) + np.zeros(n), lat_deg)

    def reconfigured(self, cfg: NavConfig) -> VerticalChannel:
        """A channel with ``cfg``'s parameters that carries this one's estimate on: the state, its
        covariance and times, the transport term, the gates' runs and the counts (a live change of gains
        or mode must not restart the gates' re-acquisition, nor lose what was counted). What the old
        parameters made (the adaptations' windows, the offset follower's last baro) starts afresh."""
        new = VerticalChannel(ChannelParams.of(cfg), self.h, self.v, self.lat_deg)
        new.ab, new.bb, new.P, new.t_s, new.t_cov_s = self.ab, self.bb, list(self.P), self.t_s, self.t_cov_s
        new.transport_up_mps2 = self.transport_up_mps2
        new._run_n, new._run_t0, new._run_m0, new._run_meas = self._run_n, self._run_t0, self._run_m0, self._run_meas
        new.counts = self.counts
        return new

    # ------------------------------------------------------------------ INS step
    def propagate(self, a_up_mps2: Any, dt_s: float) -> None:
        """One IMU step of the free INS (SPEC §2, up-positive): v' = a_up - g(h) - ab + transport.
        ``a_up_mps2`` is the measured upward specific force (-f_D), gravity not removed."""
        v = self.v
        h = self.h
        # g(h) of GravityModel, inlined: this is the per-IMU-sample hot path
        acc = a_up_mps2 - self._g0 * (1.0 - self._k1 * h + self._k2 * h * h) - self.ab + self.transport_up_mps2
        v_new = v + acc * dt_s
        self.h = h + 0.5 * (v + v_new) * dt_s
        self.v = v_new
        self.t_s += dt_s

    def set_horizontal_velocity(self, vn_mps: float, ve_mps: float) -> None:
        """Horizontal velocity for the Coriolis/centripetal terms (from the GPS; held in outages)."""
        if math.isfinite(vn_mps) and math.isfinite(ve_mps):
            self.transport_up_mps2 = self.grav.transport_up_mps2(vn_mps, ve_mps, 0.0)

    def set_latitude(self, lat_deg: float) -> None:
        self.lat_deg = lat_deg
        self.grav = GravityModel.at(lat_deg)
        self.c0 = self.grav.c0_per_s2
        self._g0, self._k1, self._k2 = self.grav.g0_mps2, self.grav.k1_per_m, self.grav.k2_per_m2

    # ------------------------------------------------------------------ covariance
    def _propagate_cov(self) -> None:
        """P over the interval since the last update: P = Φ P Φᵀ + Q, Φ = I + FΔ + F²Δ²/2 (eq. 9)."""
        d = self.t_s - self.t_cov_s
        if d <= 0.0:
            return
        self.t_cov_s = self.t_s
        c0 = self.c0
        qab = self.qab
        # Φ's entries and Q's terms depend on the interval alone (and c0, q_ab): a sensor at a fixed rate over a
        # fixed IMU rate meets a handful of distinct intervals (8 over a 300 s flight), so they are kept per
        # interval; by identity of c0 and q_ab, which are new objects whenever they change
        co = self._phi_cache.get(d)
        if co is None or co[0] is not c0 or co[1] is not qab:
            co = self._phi_coefficients(d)
        _, _, a00, a02, a10, a12, a22, a33, q00a, q00b, q01a, q01b, q02, q11a, q11b, q12, q22, q33 = co
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self.P
        # Φ·P's rows 0-1 (_phi_p's products, the same operations: var_at's two entries come out equal, tested)
        m00 = a00 * p00 + d * p01 + a02 * p02
        m01 = a00 * p01 + d * p11 + a02 * p12
        m02 = a00 * p02 + d * p12 + a02 * p22
        m10 = a10 * p00 + a00 * p01 + a12 * p02
        m11 = a10 * p01 + a00 * p11 + a12 * p12
        m12 = a10 * p02 + a00 * p12 + a12 * p22
        # the baro-bias column of Φ·P (rows 2 and 3 of Φ are diagonal)
        m03 = a00 * p03 + d * p13 + a02 * p23
        m13 = a10 * p03 + a00 * p13 + a12 * p23
        self.P = [
            m00 * a00 + m01 * d + m02 * a02 + q00a + q00b,
            m00 * a10 + m01 * a00 + m02 * a12 + q01a + q01b,
            m02 * a22 + q02,
            m03 * a33,
            m10 * a10 + m11 * a00 + m12 * a12 + q11a + q11b,
            m12 * a22 + q12,
            m13 * a33,
            p22 * a22 * a22 + q22,
            p23 * a22 * a33,
            p33 * a33 * a33 + q33,
        ]

    def _phi_coefficients(self, d: float) -> tuple[Any, ...]:
        """(c0, q_ab, then :func:`~hilnav.nav.batch_ops.transition_terms` over ``d``) for
        :meth:`_propagate_cov`; kept in ``_phi_cache``."""
        pr = self.p
        c0 = self.c0
        qab = self.qab
        co = (c0, qab, *ops.transition_terms(d, c0, pr.qa, qab, pr.beta_a, pr.beta_b, pr.sig_b2, self.xp.exp))
        cache = self._phi_cache
        if len(cache) >= 64:  # an irregular sensor: bounded
            cache.clear()
        cache[d] = co
        return co

    def output_var(self) -> tuple[Any, Any]:
        """(altitude variance, velocity variance) at the state's time ``t_s``: P propagated in closed form
        from the last update (:func:`var_at`), so that unaided the 1σ grows as the error does, plus the
        consider terms since the last GPS altitude (:func:`consider_var`)."""
        p00, p01, p02, _, p11, p12, _, p22, _, _ = self.P
        pr = self.p
        var_h, var_v = var_at(p00, p01, p02, p11, p12, p22, self.t_s - self.t_cov_s, self.c0, pr.qa, self.qab,
                              pr.beta_a)
        add_h, add_v = consider_var(self.t_s - self.t_gps_s, pr.cons_h2, pr.cons_tau, pr.cons_v2)
        return var_h + add_h, var_v + add_v

    def _joseph(self, k0: Any, k1: Any, k2: Any, k3: Any, c: tuple[Any, Any, Any, Any], s: Any) -> None:
        """P⁺ = (I-KH) P (I-KH)ᵀ + K R Kᵀ for a scalar measurement with PHᵀ = c and S = HPHᵀ + R,
        expanded as P - K cᵀ - c Kᵀ + S K Kᵀ: symmetric by construction and valid for any gain K
        (the loop's fixed gains, a Schmidt-zeroed row, or the Kalman gain)."""
        c0, c1, c2, c3 = c
        if self.gain_trace is not None:
            self.gain_trace.append((k0, k1, k2, k3))
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self.P
        self.P = [
            p00 - 2.0 * k0 * c0 + s * k0 * k0,
            p01 - k0 * c1 - c0 * k1 + s * k0 * k1,
            p02 - k0 * c2 - c0 * k2 + s * k0 * k2,
            p03 - k0 * c3 - c0 * k3 + s * k0 * k3,
            p11 - 2.0 * k1 * c1 + s * k1 * k1,
            p12 - k1 * c2 - c1 * k2 + s * k1 * k2,
            p13 - k1 * c3 - c1 * k3 + s * k1 * k3,
            p22 - 2.0 * k2 * c2 + s * k2 * k2,
            p23 - k2 * c3 - c2 * k3 + s * k2 * k3,
            p33 - 2.0 * k3 * c3 + s * k3 * k3,
        ]

    def _correct(self, k0: Any, k1: Any, k2: Any, k3: Any, nu: Any) -> None:
        """x -= K·nu on the error state, i.e. on the reset-form estimates (ea = err - ab, eb = B - bb)."""
        self.h = self.h - k0 * nu
        self.v = self.v - k1 * nu
        self.ab = self.ab + k2 * nu
        self.bb = self.bb + k3 * nu

    # ------------------------------------------------------------------ baro: the damping loop
    def baro_update(self, baro_alt_m: Any, dt_since_last_s: float, gps_valid: bool,
                    h_at_sample_m: Any = None, max_interval_s: float | None = None,
                    resumed: bool = False) -> None:
        """One baro sample: Dh (SPEC §6 step 2), the loop's control input with the gain set of the
        SPEC §6 table (step 3), or, in the ``kalman`` mode, the Kalman update of h, v, ab and bb.

        ``h_at_sample_m`` is the INS altitude at the baro sample's own time (SPEC §6 [A]); by default
        the current one (the study calls this at the sample time). ``max_interval_s`` caps the loop's
        correction interval (default ``max_baro_interval_s``; the Estimator passes one that follows the
        measured baro rate); ``resumed`` says the sample follows a gap in the baro (its gate starts a
        fresh run of rejections).
        """
        xp = self.xp
        pr = self.p
        self._propagate_cov()
        T = min(max(dt_since_last_s, 0.0), pr.t_baro_max if max_interval_s is None else max_interval_s)
        h = self.h if h_at_sample_m is None else h_at_sample_m
        nu = h - (baro_alt_m - self.bb)  # Dh
        self._baro_meas_m = baro_alt_m
        self._t_baro_meas_s = self.t_s
        self._baro_fresh_s = pr.t_baro_max if max_interval_s is None else max_interval_s
        p00, p01, p02, p03, _, _, p13, _, p23, p33 = self.P
        # (the adaptation's calls only when it is on: one baro/GPS update costs its calls on the hot path)
        r = self._matched_r("baro", pr.r_baro) if pr.adapt_n > 0 else pr.r_baro
        c = (p00 - p03, p01 - p13, p02 - p23, p03 - p33)  # P Hᵀ, H = [1, 0, 0, -1]
        hph = c[0] - c[3]
        s = self._innov_var(hph, r)
        self.baro_innov_m = nu
        self.baro_ratio = abs(nu) / xp.sqrt(s)

        # gate (SPEC §9) and re-acquisition after a persistent run of rejections
        self._reset_bias = gps_valid & (self._run_n["gps"] == 0)  # bools or bool arrays alike
        ok = abs(nu) <= pr.gate_baro
        if ok is True:  # one filter that accepts (the common case): _gate's accepting branch, written out
            self._run_n["baro"] = 0
            self.counts["baro_updates"] += 1
            self._was_reset = False
            use = True
        else:
            use = self._gate("baro", ok, baro_alt_m - self.bb, r, pr.reacq_tol, resumed)
        if use is False:
            return
        if pr.adapt_n > 0:
            self._match("baro", nu, c[0] - c[3])
        if use is not True:  # a batch: zero the innovation where h was reset onto the measurement
            nu = xp.where(self._was_reset, 0.0, nu)
        elif self._was_reset:
            nu = 0.0

        # the loop's gains in force (SPEC §6 table): linear C while GPS is valid or in constant mode,
        # C_KF · f(x)/x in outages for tanh/sinh; C3 stays linear [A]
        spread: Any = None  # the covariance's extra term for an adaptive law (issue 14), None: linear
        if gps_valid:
            k1c, k2c = pr.c1, pr.c2
            g1c, g2c = k1c, k2c
        else:
            mult = self._multiplier(pr.b * nu)
            k1c = pr.c1kf * mult
            k2c = pr.c2kf * mult
            if pr.exact_linear:  # one linear filter: γ = 1, no spread
                g1c, g2c = k1c, k2c
            else:
                gamma, spread = self._law_moments(s)
                g1c, g2c = pr.c1kf * gamma, pr.c2kf * gamma
        k3c = pr.c3
        if use is not True:
            kal = pr.kalman & use
            loop = ~pr.kalman & use
            k0 = xp.where(kal, c[0] / s, xp.where(loop, k1c * T, 0.0))
            k1 = xp.where(kal, c[1] / s, xp.where(loop, k2c * T, 0.0))
            k2 = xp.where(kal, c[2] / s, xp.where(loop, k3c * T, 0.0))
            k3 = xp.where(kal, c[3] / s, 0.0)
            j0 = xp.where(kal, c[0] / s, xp.where(loop, g1c * T, 0.0))
            j1 = xp.where(kal, c[1] / s, xp.where(loop, g2c * T, 0.0))
            if spread is not None:
                spread = xp.where(loop, spread, 0.0)
        elif pr.kalman:
            k0, k1, k2, k3 = c[0] / s, c[1] / s, c[2] / s, c[3] / s
            j0, j1, spread = k0, k1, None
        else:
            k0, k1, k2, k3 = k1c * T, k2c * T, k3c * T, 0.0
            j0, j1 = g1c * T, g2c * T
        if T > 0:
            self.c1_eff, self.c2_eff, self.c3_eff = k0 / T, k1 / T, k2 / T
        # Joseph form with the gain the law applies on average; for a linear loop that is its gain
        self._joseph(j0, j1, k2, k3, c, s)
        if spread is not None:
            a0 = pr.c1kf * T
            a1 = pr.c2kf * T
            self.P[0] = self.P[0] + spread * a0 * a0
            self.P[1] = self.P[1] + spread * a0 * a1
            self.P[4] = self.P[4] + spread * a1 * a1
        # _correct written out (the baro's rate makes this the aiding's hot path)
        self.h = self.h - k0 * nu
        self.v = self.v - k1 * nu
        self.ab = self.ab + k2 * nu
        self.bb = self.bb + k3 * nu

    def _multiplier(self, x: Any) -> Any:
        """The adaptive law's gain multiplier f(x)/x with its floor (SPEC §5, §9) for this filter's law."""
        pr = self.p
        return max(multiplier_scalar(pr.law, x, pr.xc), pr.min_ratio)

    def _law_moments(self, s: Any) -> tuple[Any, Any]:
        """(γ, spread) of the adaptive correction g(ν) = m(b·ν)·ν for an innovation ν ~ N(0, S).

        The correction applied is x -= A·g(ν) + B·ν (A = [C1KF, C2KF, 0, 0]·T, B = [0, 0, C3, 0]·T), a
        gain that depends on the innovation, for which the Joseph form of a fixed gain does not hold
        (issue 14: tanh's 1σ was 1.6× too small in outages). For jointly Gaussian (e, ν), Stein's lemma
        gives E[e·g(ν)] = P·Hᵀ·E[ν·g(ν)]/S, so the covariance after the update is exactly the Joseph
        form with the gain A·γ + B, γ = E[ν·g(ν)]/S, plus S·(E[g²]/S - γ²)·A·Aᵀ (the spread of the
        gain, ≥ 0 by Cauchy–Schwarz). Both moments by Gauss–Hermite quadrature over ν/√S; a linear
        law (m = 1) gives γ = 1 and no spread. Returned: γ and S·(E[g²]/S - γ²).
        """
        pr = self.p
        sq = math.sqrt(s) * pr.b
        law, xc, floor = pr.law, pr.xc, pr.min_ratio
        # _multiplier's lines, one call less per node (16 per baro sample in an outage)
        ms = [max(multiplier_scalar(law, sq * z, xc), floor) for z in _GH_NODES_LIST]
        gamma = sum(w * mi for w, mi in zip(_GH_Z2W_LIST, ms))
        second = sum(w * mi * mi for w, mi in zip(_GH_Z2W_LIST, ms))
        return gamma, s * (second - gamma * gamma if second > gamma * gamma else 0.0)

    def _innov_var(self, hph: Any, r: Any) -> Any:
        """S = HPHᵀ + R with HPHᵀ never below 0 (a covariance that lost positive definiteness to round-off
        would give S < R, or S ≤ 0 and a square root of a negative number): counted where it was floored."""
        if hph >= 0.0:
            return hph + r
        self.counts["innov_var_floored"] += 1
        return r

    def _gate(self, which: str, ok: Any, meas: Any, r: Any, tol: Any, resumed: Any = False,
              active: Any = None) -> Any:
        """Accept ``ok`` measurements. A rejected one starts or extends a *run* of consecutive rejections;
        the run re-acquires (SPEC §9: the filter has lost the truth) only when it has lasted gate_reset_s
        from its FIRST sample and holds at least reacquire_samples samples, each within ``tol`` of the
        previous one (the sensor persists in a new value: not one outlier, and not a jumping sensor). A
        sample that is inconsistent with the run, or follows a gap in that sensor (``resumed``), starts a
        fresh run. Re-acquisition puts the state on the measurement (``self._was_reset``), the velocity on
        the run's slope. Returns the mask of measurements to fuse (True/False for one filter)."""
        t = self.t_s
        pr = self.p
        if ok:
            self._run_n[which] = 0
            reset = False
        else:
            run = int(self._run_n[which])
            if run == 0 or resumed or not abs(meas - self._run_meas[which]) <= tol:
                self._run_t0[which] = t
                self._run_m0[which] = meas
                run = 0
            run += 1
            self._run_meas[which] = meas
            span = t - self._run_t0[which]
            reset = run >= pr.reacq_n and span >= pr.gate_reset
            self._run_n[which] = 0 if reset else run
            self.counts[_REJECTED[which]] += 1
            if reset:
                self._reset_to(which, True, meas, r, (meas - self._run_m0[which]) / span, span)
        use = ok or reset
        if use:
            self.counts[_UPDATES[which]] += 1
        self._was_reset = reset
        return use

    def _reset_to(self, which: str, mask: Any, meas: Any, r: Any, slope: Any, span: Any) -> None:
        """Gate re-acquisition: a gate that rejected a persistent value for gate_reset_s means the filter
        has lost the truth (its covariance claims an accuracy it does not have), so it re-initialises.
        Altitude (baro, GPS): h on the measurement with the measurement's variance; the velocity on the
        run's slope (the measurement's own rate of climb over the run of ``span`` s), its variance the
        slope's (2r/span²) plus the initial one; the
        accelerometer-error uncertainty back up by its initial value (so that the next updates can
        correct it too), the baro-bias row kept. Velocity (GPS): v on the measurement with its variance,
        the other rows kept."""
        xp = self.xp
        p = self.P
        if which == "gps_v":
            self.v = xp.where(mask, meas, self.v)
            self.P = [p[0], xp.where(mask, 0.0, p[1]), p[2], p[3], xp.where(mask, r, p[4]),
                      xp.where(mask, 0.0, p[5]), xp.where(mask, 0.0, p[6]), p[7], p[8], p[9]]
            self.counts["vel_resets"] += xp.count(mask)
            return
        p0 = self.p.p0
        if which == "baro":
            rb = self._reset_bias
            mb = xp.and_(mask, rb)
            mask = xp.and_not(mask, rb)
            # GPS is valid (and its gate accepts): the altitude is GPS's, so a baro that persists away from
            # it has a new offset (weather, a datum learnt minutes ago): the baro bias takes it, not h
            self.bb = xp.where(mb, meas + self.bb - self.h, self.bb)
            self.P = p = [p[0], p[1], p[2], xp.where(mb, 0.0, p[3]), p[4], p[5], xp.where(mb, 0.0, p[6]), p[7],
                          xp.where(mb, 0.0, p[8]), xp.where(mb, r, p[9])]
            self.counts["baro_bias_resets"] += xp.count(mb)
        # the slope of a run of gate_reset_s: known to √(2r)/span (its two ends' noise)
        var_v = 2.0 * r / (span * span) + p0[1]
        self.h = xp.where(mask, meas, self.h)
        self.v = xp.where(mask, slope, self.v)
        self.P = [xp.where(mask, r, p[0]), xp.where(mask, 0.0, p[1]), xp.where(mask, 0.0, p[2]),
                  xp.where(mask, 0.0, p[3]), xp.where(mask, var_v, p[4]), xp.where(mask, 0.0, p[5]),
                  xp.where(mask, 0.0, p[6]), xp.where(mask, p[7] + p0[2], p[7]), xp.where(mask, 0.0, p[8]), p[9]]
        self.counts["gate_resets"] += xp.count(mask)

    # ------------------------------------------------------------------ GPS: the EKF update
    def gps_update(self, alt_m: Any, vz_up_mps: Any = None, alt_sigma_m: Any = None,
                   vz_sigma_mps: Any = None, h_at_sample_m: Any = None, v_at_sample_mps: Any = None,
                   resumed: bool = False) -> None:
        """A valid GPS epoch (:meth:`_gps_update`), then the bias walk's adaptation when it is on."""
        self._gps_update(alt_m, vz_up_mps, alt_sigma_m, vz_sigma_mps, h_at_sample_m, v_at_sample_mps, resumed)
        if self.p.bias_adapt_n > 0:  # (a batch refuses it)
            self._adapt_bias_walk(resumed)

    def _adapt_bias_walk(self, resumed: bool) -> None:
        """[H] Innovation-based adaptive estimation of the bias walk (Mohamed & Schwarz 1999, J. Geodesy 73,
        eq. 30 without its steady-state terms: Q̂ = (1/N) Σ Δx Δxᵀ over the last N state corrections). For
        the bias the process is a pure walk (its row of Φ is the identity), so the sum of its corrections
        between two GPS epochs, every sensor's, has E[Δab²] = q_ab·Δt when q_ab is right; the mean over the
        last ``accel_bias_adapt_n`` epochs of Δab² over that of Δt is the estimate, bounded to [q0 / b²,
        q0 · b²] (b = accel_bias_adapt_bound) around the configured q0. Intervals over an outage (longer
        than 2 s) or through a reset of the filter are not used: they are not one step of the walk."""
        t = self.t_s
        ab = float(self.ab)
        ref = self._bias_ref
        self._bias_ref = (t, ab)
        if ref is None or resumed or self._was_reset:
            return
        dt = t - ref[0]
        d = ab - ref[1]
        if not (0.0 < dt <= 2.0 and math.isfinite(d)):
            return
        steps = self._bias_steps
        steps.append((d * d, dt))
        if len(steps) < self.p.bias_adapt_n:
            return
        q = sum(x for x, _ in steps) / sum(y for _, y in steps)
        b2 = self.p.bias_adapt_bound ** 2
        q0 = self.p.qab
        self.qab = min(max(q, q0 / b2), q0 * b2)

    def _gps_update(self, alt_m: Any, vz_up_mps: Any = None, alt_sigma_m: Any = None,
                    vz_sigma_mps: Any = None, h_at_sample_m: Any = None, v_at_sample_mps: Any = None,
                    resumed: bool = False) -> None:
        """A valid GPS epoch (SPEC §6 step 5): z = [h - h_GPS, v - v_GPS] as two sequential scalar
        updates, Joseph form: the velocity innovation is taken after the altitude's correction (the
        velocity at the fix's time moved by the same correction), which makes the pair the joint update
        of the fix (R diagonal). Both are gated (a fix whose altitude is rejected is not used for velocity
        either); the velocity only when the receiver gives it. The baro-bias row of K is zeroed except in
        the ``kalman`` mode (the other modes do not estimate it: Schmidt update). The receiver's
        accuracies are floored at the config's noise floors (a UBX vAcc of 0 would make S = 0)."""
        xp = self.xp
        pr = self.p
        self._propagate_cov()
        kal = pr.kalman
        # altitude
        r = pr.r_gps_h if alt_sigma_m is None else xp.maximum(alt_sigma_m * alt_sigma_m, pr.r_gps_h_floor)
        if pr.adapt_n > 0:
            r = self._matched_r("gps", r)
        h = self.h if h_at_sample_m is None else h_at_sample_m
        nu = h - alt_m
        p00 = self.P[0]
        s = self._innov_var(p00, r)
        ratio = abs(nu) / xp.sqrt(s)
        self.gps_ratio = ratio
        ok = ratio <= pr.gate_gps
        if ok is True:  # one filter that accepts: _gate's accepting branch written out, as in baro_update
            self._run_n["gps"] = 0
            self.counts["gps_updates"] += 1
            self._was_reset = False
            use = True
        else:
            tol = xp.maximum(pr.reacq_tol, pr.gate_gps * xp.sqrt(2.0 * r))
            use = self._gate("gps", ok, alt_m, r, tol, resumed)
        if use is not True and use is not False:
            nu = xp.where(self._was_reset, 0.0, nu)
        elif self._was_reset:
            nu = 0.0
        k1_alt: Any = 0.0
        if use is not False:
            if pr.adapt_n > 0:
                self._match("gps", nu, self.P[0])
            p00, p01, p02, p03 = self.P[0], self.P[1], self.P[2], self.P[3]
            s = self._innov_var(p00, r)
            g = 1.0 / s if use is True else xp.where(use, 1.0 / s, 0.0)
            k3 = xp.where(kal, p03 * g, 0.0)
            k1_alt = p01 * g
            self._joseph(p00 * g, p01 * g, p02 * g, k3, (p00, p01, p02, p03), s)
            self._correct(p00 * g, k1_alt, p02 * g, k3, nu)
            self._follow_gps_offset(alt_m, use)
            self.t_gps_s = self.t_s if use is True else xp.where(use, self.t_s, self.t_gps_s)
        # vertical velocity
        if vz_up_mps is None or use is False:
            return
        rv = pr.r_gps_v
        if vz_sigma_mps is not None:  # the receiver's own accuracy, never below the floor
            rv = xp.where(vz_sigma_mps * vz_sigma_mps > rv, vz_sigma_mps * vz_sigma_mps, rv)
        # the velocity at the fix's time, moved by the altitude update's correction of this very fix
        v = self.v if v_at_sample_mps is None else v_at_sample_mps - k1_alt * nu
        nu_v = v - vz_up_mps
        p11 = self.P[4]
        s = self._innov_var(p11, rv)
        ratio_v = abs(nu_v) / xp.sqrt(s)
        self.gps_vel_ratio = ratio_v
        ok_v = ratio_v <= pr.gate_gps
        if ok_v is True and use is True:  # as for the altitude
            self._run_n["gps_v"] = 0
            self.counts["gps_vel_updates"] += 1
            self._was_reset = False
            use_v = True
        else:
            # consecutive fixes of a persisting velocity agree within 6σ·√2, or 1 m/s (a manoeuvre between fixes)
            tol_v = xp.maximum(1.0, pr.gate_gps * xp.sqrt(2.0 * rv))
            use_v = self._gate("gps_v", ok_v, vz_up_mps, rv, tol_v, resumed, None if use is True else use)
        if use_v is False:
            return
        if use_v is not True:
            nu_v = xp.where(self._was_reset, 0.0, nu_v)
        elif self._was_reset:
            nu_v = 0.0
        p01, p11, p12, p13 = self.P[1], self.P[4], self.P[5], self.P[6]
        s = self._innov_var(p11, rv)
        g = 1.0 / s if use_v is True else xp.where(use_v, 1.0 / s, 0.0)
        k3 = xp.where(kal, p13 * g, 0.0)
        self._joseph(p01 * g, p11 * g, p12 * g, k3, (p01, p11, p12, p13), s)
        self._correct(p01 * g, p11 * g, p12 * g, k3, nu_v)

    def _match(self, which: str, nu: Any, hph: Any) -> None:
        """[H] Covariance matching (Mehra 1972; Myers & Tapley 1976): E[ν²] = H P⁻ Hᵀ + R, so the mean of
        ν² − H P⁻ Hᵀ over the last ``noise_adapt_n`` innovations estimates R. One filter only (the
        study's batches keep R fixed); off with noise_adapt_n = 0."""
        if self.p.adapt_n <= 0:  # (a batch refuses it)
            return
        e = float(nu) * float(nu) - float(hph)
        if math.isfinite(e):
            self._adapt[which].append(e)

    def _matched_r(self, which: str, r0: Any) -> Any:
        """R for the next update: the matched estimate, bounded to [r0 / b, r0 · b] (b = noise_adapt_bound)
        around the configured (or receiver's) r0, once the window is full; r0 before."""
        n = self.p.adapt_n
        window = self._adapt[which]
        if n <= 0 or len(window) < n:
            return r0
        b = self.p.adapt_bound
        return min(max(sum(window) / n, r0 / b), r0 * b)

    def _follow_gps_offset(self, alt_m: Any, use: Any) -> None:
        """[H] House extension (not in the paper): in the loop modes (constant, tanh, sinh) the baro
        offset bb follows GPS while GPS is valid, as a first-order low-pass of (baro - bb) - GPS with
        time constant ``baro_offset_tau_s``, one step per accepted fix; it is frozen in outages. Without
        it the loop keeps the datum learnt at alignment, so a GPS loss after the baro has drifted against
        GPS (metres over minutes on a real board) pulls the altitude onto the stale datum: a jump. The
        ``kalman`` mode estimates bb in its filter instead. bb is moved outside the filter's update (its
        covariance row is not), as the deterministic correction it is. It is frozen too while the newest
        baro sample is older than the loop's correction interval cap (the baro lost): against that stale
        sample bb would follow the vehicle's climb since (40 m after 8 s at 6 m/s), and the returning baro
        would then be refused by its gate until a re-acquisition."""
        tau = self.p.tau_o
        if tau <= 0.0:
            return
        dt = self.t_s - self._t_offset_s
        self._t_offset_s = self.t_s
        if not self.t_s - self._t_baro_meas_s <= self._baro_fresh_s:
            return
        w = min(max(dt, 0.0) / tau, 1.0)
        resid = (self._baro_meas_m - self.bb) - alt_m
        self.bb = self.xp.follow(self.bb, use, self.p.kalman, w, resid)

    # ------------------------------------------------------------------ outputs
    @property
    def alt_m(self) -> Any:
        return self.h

    @property
    def vz_up_mps(self) -> Any:
        return self.v

    @property
    def accel_bias_mps2(self) -> Any:
        return self.ab

    @property
    def baro_bias_m(self) -> Any:
        return self.bb

    @property
    def alt_std_m(self) -> Any:
        """1σ of the altitude at ``t_s`` (P propagated to now, :meth:`output_var`)."""
        return self.xp.sqrt(self.output_var()[0])

    @property
    def vz_std_mps(self) -> Any:
        """1σ of the vertical velocity at ``t_s``."""
        return self.xp.sqrt(self.output_var()[1])

    def covariance(self) -> np.ndarray:
        """P as a full matrix: (4, 4) for one filter, (N, 4, 4) for a batch."""
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = (np.asarray(x, dtype=float) for x in self.P)
        m = np.array([[p00, p01, p02, p03], [p01, p11, p12, p13], [p02, p12, p22, p23], [p03, p13, p23, p33]])
        return np.moveaxis(m, (0, 1), (-2, -1)) if m.ndim == 3 else m

    def coast(self, dt_s: float, accel_sigma_mps2: float) -> None:
        """Bridge an interval with no IMU data: no acceleration is integrated (the state keeps its
        velocity), and the covariance takes an unknown acceleration of ``accel_sigma_mps2`` held over the
        gap (velocity σ grows by σa·dt, altitude σ by σa·dt²/2), so that the first baro and GPS samples
        after it are weighed, not gated out as outliers."""
        self.propagate(self._g0 * (1.0 - self._k1 * self.h + self._k2 * self.h * self.h) + self.ab
                       - self.transport_up_mps2, dt_s)
        self._propagate_cov()
        q = accel_sigma_mps2 * accel_sigma_mps2
        d2 = dt_s * dt_s
        p = list(self.P)  # a new list: the Estimator's replay snapshots tell a changed P by identity
        p[0] = p[0] + q * d2 * d2 / 4.0
        p[1] = p[1] + q * d2 * dt_s / 2.0
        p[4] = p[4] + q * d2
        self.P = p

    def shift_altitude(self, delta_m: Any) -> None:
        """Move the altitude estimate (a datum change), without touching the covariance."""
        self.h = self.h + delta_m


class BatchChannel(VerticalChannel):
    """N filters in numpy arrays of shape (N,) (:meth:`VerticalChannel.batch`): the same equations on
    elementwise operations; the gates keep one run per element. The online adaptations (one filter's
    innovation statistics) are refused at construction.

    The study steps a batch of a few hundred elements 60 000 times, so its cost is mostly the number of
    numpy calls per step (about a microsecond each), not their size. The batch therefore keeps P as one
    (10, N) array and runs the covariance on stacked rows (:class:`hilnav.nav.batch_ops.CovKernels`),
    builds the gains as (4, N) stacks, caches what depends only on the interval (Δt is constant in the
    study) and skips a masked branch whose mask is all off. Every element sees the operations of
    :class:`VerticalChannel`'s equations in their order, so a batch's numbers are bit for bit those of
    the entry-by-entry form on arrays (tests/nav/test_batch_channel.py). ``P`` reads as a list of copies
    of the rows and is set by assigning a whole list."""

    xp: Any = _ArrayOps

    def __init__(self, params: ChannelParams, alt0_m: Any, vz_up0_mps: Any, lat_deg: float) -> None:
        self._cov = ops.CovKernels(np.size(alt0_m))
        self._pm = self._cov.pm  # its rows: batch_ops.P22 .. P23
        self._consts = ops.StepConstants(params, np.size(alt0_m))
        self._work_hh = np.empty(self._pm.shape[1])
        self._work_acc = np.empty(self._pm.shape[1])
        super().__init__(params, alt0_m, vz_up0_mps, lat_deg)
        n = self._pm.shape[1]
        # the gates' "every element accepted" answer and its "none was reset", shared (read-only): the
        # updates tell them by identity and skip the masks' work
        self._all_used = np.ones(n, dtype=bool)
        self._none_reset = np.zeros(n, dtype=bool)
        self._all_used.flags.writeable = False
        self._none_reset.flags.writeable = False
        self._was_reset = self._none_reset
        self._not_kalman = ~np.asarray(params.kalman, dtype=bool)
        self._kalman4 = np.array([params.kalman] * 4, dtype=bool)  # (4, N): no broadcast in np.where
        self._floored = False  # whether the last _innov_var floored an element
        self._kf_gains = np.array([params.c1kf, params.c2kf], dtype=float)  # (2, N)
        # the elements of an adaptive law (None: all of them), for _multiplier
        adaptive = np.flatnonzero(np.asarray(params.law) != Law.CONSTANT)
        self._adaptive_el: np.ndarray | None = None if adaptive.size == n else adaptive
        # where an element's law, clamp or floor differs from its neighbour's before it (_law_moments)
        law_key = np.array([np.broadcast_to(np.asarray(x, dtype=float), (n,))
                            for x in (params.law, params.xc, params.min_ratio)])
        self._law_change = np.ones(n, dtype=bool)
        self._law_change[1:] = (law_key[:, 1:] != law_key[:, :-1]).any(axis=0)
        self._baro_gps_valid = False
        # per gate: its runs are all 0 (the fast path's test without an array reduction)
        self._run_clear = {k: True for k in _GATES}

    @property
    def P(self) -> list[Any]:
        return self._cov.entries()

    @P.setter
    def P(self, value: Sequence[Any]) -> None:
        # in place: the storage is never replaced, so a method's reference to it stays current
        self._cov.set_entries(value)

    @staticmethod
    def _zeros(like: Any) -> Any:
        return np.zeros_like(like, dtype=float)

    @staticmethod
    def _zeros_int(like: Any) -> Any:
        return np.zeros(np.shape(like), dtype=np.int64)

    def propagate(self, a_up_mps2: Any, dt_s: float) -> None:
        """:meth:`VerticalChannel.propagate` (:func:`hilnav.nav.batch_ops.ins_step`)."""
        self.h, self.v = ops.ins_step(self.h, self.v, self.ab, a_up_mps2, self.transport_up_mps2,
                                      self._consts.ins(dt_s, self._g0, self._k1, self._k2), self._work_hh,
                                      self._work_acc)
        self.t_s += dt_s

    def propagate_steps(self, a_up_mps2: np.ndarray, dt_s: float) -> None:
        """:meth:`propagate` for each row of ``a_up_mps2`` (steps, N) in turn, at one interval ``dt_s``
        (:func:`hilnav.nav.batch_ops.ins_steps`): the study's IMU steps between two aiding instants."""
        if len(a_up_mps2) == 0:
            return
        self.h, self.v = ops.ins_steps(self.h, self.v, self.ab, a_up_mps2, self.transport_up_mps2,
                                       self._consts.ins(dt_s, self._g0, self._k1, self._k2), self._work_hh,
                                       self._work_acc)
        t = self.t_s
        for _ in range(len(a_up_mps2)):
            t += dt_s  # step by step, as propagate's: the covariance's interval is read from t_s
        self.t_s = t

    # ------------------------------------------------------------------ covariance (stacked rows)
    def _propagate_cov(self) -> None:
        d = self.t_s - self.t_cov_s
        if d <= 0.0:
            return
        self.t_cov_s = self.t_s
        self._cov.propagate(self._consts.cov(d, self.c0, self.qab))

    def output_var(self) -> tuple[Any, Any]:
        """:meth:`VerticalChannel.output_var` on the stacked rows (var_at, then consider_var's terms)."""
        pr = self.p
        var = self._cov.output_var(self._consts.cov(self.t_s - self.t_cov_s, self.c0, self.qab))
        add_h, add_v = consider_var(self.t_s - self.t_gps_s, pr.cons_h2, pr.cons_tau, pr.cons_v2)
        var[0] += add_h
        var[1] += add_v
        return var[0], var[1]

    def _joseph(self, k0: Any, k1: Any, k2: Any, k3: Any, c: tuple[Any, Any, Any, Any], s: Any) -> None:
        """:meth:`VerticalChannel._joseph`'s signature (gains and P·Hᵀ entry by entry) on the stacked form."""
        k = np.empty((4, self._pm.shape[1]))
        pht = np.empty_like(k)
        for i in range(4):
            k[i] = (k0, k1, k2, k3)[i]
            pht[i] = c[i]
        self._joseph_k(k, pht, s)

    def _joseph_k(self, k: np.ndarray, c: np.ndarray, s: Any) -> None:
        """:meth:`VerticalChannel._joseph` for the gains K (4, N) and P·Hᵀ c (4, N), neither changed after."""
        if self.gain_trace is not None:
            self.gain_trace.append((k[0], k[1], k[2], k[3]))
        self._cov.joseph(k, c, s)

    def _correct_k(self, k: np.ndarray, nu: Any) -> None:
        """:meth:`VerticalChannel._correct` with the gains K (4, N)."""
        kn = k * nu
        self.h = self.h - kn[0]
        self.v = self.v - kn[1]
        self.ab = self.ab + kn[2]
        self.bb = self.bb + kn[3]

    # ------------------------------------------------------------------ baro: the damping loop
    def baro_update(self, baro_alt_m: Any, dt_since_last_s: float, gps_valid: bool,
                    h_at_sample_m: Any = None, max_interval_s: float | None = None,
                    resumed: bool = False) -> None:
        """:meth:`VerticalChannel.baro_update` for a batch (its masked branch; a batch has no online
        adaptation): the gains as (4, N) stacks, the loop's columns cached on T."""
        pr = self.p
        self._propagate_cov()
        T = min(max(dt_since_last_s, 0.0), pr.t_baro_max if max_interval_s is None else max_interval_s)
        h = self.h if h_at_sample_m is None else h_at_sample_m
        meas = baro_alt_m - self.bb
        nu = h - meas  # Dh
        self._baro_meas_m = baro_alt_m
        self._t_baro_meas_s = self.t_s
        self._baro_fresh_s = pr.t_baro_max if max_interval_s is None else max_interval_s
        pm = self._pm
        r = pr.r_baro
        g = pm.take(ops.BARO_C, 0)
        c = g[:4] - g[4:]  # P Hᵀ, H = [1, 0, 0, -1]
        s = self._innov_var(c[0] - c[3], r)
        self.baro_innov_m = nu
        anu = np.abs(nu)
        self.baro_ratio = anu / np.sqrt(s)

        self._baro_gps_valid = gps_valid  # (the re-acquisition's bias test: _reset_to)
        use = self._gate("baro", anu <= pr.gate_baro, meas, r, pr.reacq_tol, resumed)
        if self._was_reset is not self._none_reset:
            nu = np.where(self._was_reset, 0.0, nu)

        loop_k, spread_a, spread_b = self._consts.loop(T)
        spread: Any = None
        if gps_valid:
            lk = lj = loop_k
        else:
            # C_KF · f(x)/x in outages for tanh/sinh, C3 linear; the covariance takes γ and the spread
            lk = loop_k.copy()
            np.multiply(self._kf_gains, self._multiplier(pr.b * nu), lk[:2])
            lk[:2] *= T
            gamma, spread = self._law_moments(s)
            lj = loop_k.copy()
            np.multiply(self._kf_gains, gamma, lj[:2])
            lj[:2] *= T
        # the Kalman gain where the mode is kalman, the loop's elsewhere, none where the gate refused
        same = lj is lk  # a linear loop: the Joseph form's gain is the correction's
        cs = c / s
        if use is self._all_used:
            kal: Any = self._kalman4
            loop = self._not_kalman
        else:
            kal = pr.kalman & use
            loop = self._not_kalman & use
            lk = np.where(loop, lk, 0.0)
            lj = lk if same else np.where(loop, lj, 0.0)
        k = np.where(kal, cs, lk)
        j = k if same else np.where(kal, cs, lj)
        if spread is not None:
            spread = np.where(loop, spread, 0.0)
        if T > 0:
            eff = k[:3] / T
            self.c1_eff, self.c2_eff, self.c3_eff = eff[0], eff[1], eff[2]
        # Joseph form with the gain the law applies on average; for a linear loop that is its gain
        self._joseph_k(j, c, s)
        if spread is not None:
            add = spread * spread_a
            add *= spread_b
            pm = self._pm
            pm[ops.SPREAD] += add
        self._correct_k(k, nu)

    def _multiplier(self, x: Any, at: np.ndarray | None = None) -> Any:
        """f(x)/x of each element's law, floored (VerticalChannel's); the transcendental functions only
        for the elements of an adaptive law (a constant law's multiplier is exactly 1.0 whatever x is),
        each element's the same operations as on the whole batch. ``at``: x holds only these elements
        (their indices), in that order."""
        pr = self.p
        law, xc, floor = pr.law, pr.xc, pr.min_ratio
        sel = self._adaptive_el
        if at is not None:
            law, xc, floor = law[at], xc[at], floor[at]
            sel = np.flatnonzero(law != Law.CONSTANT)
            if sel.size == at.size:
                sel = None
        if np.ndim(x) == 2:  # (N, nodes) of _law_moments: each row with its filter's law
            law, xc, floor = law[:, None], xc[:, None], floor[:, None]
        if sel is None:
            return np.maximum(multiplier_array(law, x, xc), floor)
        m = np.ones(np.shape(x))
        if sel.size:
            m[sel] = multiplier_array(law[sel], x[sel], xc[sel])
        return np.maximum(m, floor)

    def _law_moments(self, s: Any) -> tuple[Any, Any]:
        """VerticalChannel's quadrature, once per run of neighbouring elements with the same law, clamp,
        floor and √S·b: the filters of a row share their covariance (its gains do not depend on the
        data until a gate refuses), so the study's few hundred elements are a handful of distinct
        quadratures. Each is the same operations on its own numbers, so the same bits as on every
        element; where most elements differ, all are computed."""
        sq = np.sqrt(s) * self.p.b
        start = self._law_change.copy()
        start[1:] |= sq[1:] != sq[:-1]  # (a NaN differs from everything: never shared)
        at = np.flatnonzero(start)
        if 2 * at.size > start.size:
            gamma, second = self._gh_moments(sq, None)
        else:
            gamma, second = self._gh_moments(sq[at], at)
            run = np.cumsum(start) - 1  # each element's run
            gamma, second = gamma[run], second[run]
        return gamma, s * np.where(second > gamma * gamma, second - gamma * gamma, 0.0)

    def _gh_moments(self, sq: np.ndarray, at: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """E[z²·m] and E[z²·m²] over the Gauss–Hermite nodes of the elements ``at`` (None: all)."""
        m = self._multiplier(np.multiply.outer(sq, _GH_NODES), at)  # (elements, nodes)
        z2m = _GH_Z2W * m
        return z2m.sum(axis=-1), (z2m * m).sum(axis=-1)

    def _innov_var(self, hph: Any, r: Any) -> Any:
        s = hph + r
        self._floored = not hph.min() >= 0.0  # (NaN too) the elementwise floor, when an element needs it
        if self._floored:
            bad = ~(hph >= 0.0)
            self.counts["innov_var_floored"] += bad
            s = np.where(bad, r, s)
        return s

    # ------------------------------------------------------------------ GPS: the EKF update
    def _gps_update(self, alt_m: Any, vz_up_mps: Any = None, alt_sigma_m: Any = None,
                    vz_sigma_mps: Any = None, h_at_sample_m: Any = None, v_at_sample_mps: Any = None,
                    resumed: bool = False) -> None:
        """:meth:`VerticalChannel._gps_update` for a batch (its masked branch): the two scalar updates
        with the gains as (4, N) stacks."""
        pr = self.p
        self._propagate_cov()
        pm = self._pm
        # altitude
        r = pr.r_gps_h if alt_sigma_m is None else np.maximum(alt_sigma_m * alt_sigma_m, pr.r_gps_h_floor)
        h = self.h if h_at_sample_m is None else h_at_sample_m
        nu = h - alt_m
        s = self._innov_var(pm[ops.P00], r)
        floored = self._floored
        ratio = np.abs(nu) / np.sqrt(s)
        self.gps_ratio = ratio
        tol = self._consts.gps_tol(r, pr.reacq_tol)
        use = self._gate("gps", ratio <= pr.gate_gps, alt_m, r, tol, resumed)
        if self._was_reset is not self._none_reset:
            nu = np.where(self._was_reset, 0.0, nu)
        c = pm.take(ops.GPS_C, 0)
        if floored or self._was_reset is not self._none_reset:
            # (else P is as the gate's S saw it: the same S, nothing floored again)
            s = self._innov_var(c[0], r)
        g = 1.0 / s if use is self._all_used else np.where(use, 1.0 / s, 0.0)
        k = c * g
        np.copyto(k[3], 0.0, where=self._not_kalman)
        k1_alt = k[1]
        self._joseph_k(k, c, s)
        self._correct_k(k, nu)
        self._follow_gps_offset(alt_m, use)
        self.t_gps_s = np.where(use, self.t_s, self.t_gps_s)
        # vertical velocity
        if vz_up_mps is None:
            return
        rv: Any = pr.r_gps_v
        if vz_sigma_mps is not None:  # the receiver's own accuracy, never below the floor
            rv = np.where(vz_sigma_mps * vz_sigma_mps > rv, vz_sigma_mps * vz_sigma_mps, rv)
        v = self.v if v_at_sample_mps is None else v_at_sample_mps - k1_alt * nu
        nu_v = v - vz_up_mps
        s = self._innov_var(pm[ops.P11], rv)
        floored = self._floored
        ratio_v = np.abs(nu_v) / np.sqrt(s)
        self.gps_vel_ratio = ratio_v
        tol_v = self._consts.gps_tol(rv, 1.0)
        use_v = self._gate("gps_v", ratio_v <= pr.gate_gps, vz_up_mps, rv, tol_v, resumed, use)
        if self._was_reset is not self._none_reset:
            nu_v = np.where(self._was_reset, 0.0, nu_v)
        c = self._pm.take(ops.GPS_V_C, 0)
        if floored or self._was_reset is not self._none_reset:
            s = self._innov_var(c[1], rv)
        g = 1.0 / s if use_v is self._all_used else np.where(use_v, 1.0 / s, 0.0)
        k = c * g
        np.copyto(k[3], 0.0, where=self._not_kalman)
        self._joseph_k(k, c, s)
        self._correct_k(k, nu_v)

    def _reset_to(self, which: str, mask: Any, meas: Any, r: Any, slope: Any, span: Any) -> None:
        """:meth:`VerticalChannel._reset_to`, the baro's bias test made first."""
        if which == "baro":
            # baro_update's bias test, made here: only a re-acquisition reads it, and the baro gate
            # between the two does not change the GPS gate's run
            self._reset_bias = self._baro_gps_valid & (self._run_n["gps"] == 0)
        super()._reset_to(which, mask, meas, r, slope, span)

    def _gate(self, which: str, ok: Any, meas: Any, r: Any, tol: Any, resumed: Any = False,
              active: Any = None) -> Any:
        """:meth:`VerticalChannel._gate` elementwise: one run per filter; elements not ``active`` (their
        fix's altitude was rejected) keep theirs. Returns the mask of measurements to fuse."""
        t = self.t_s
        pr = self.p
        n_old = self._run_n[which]
        if (active is None or active is self._all_used) and ok.all():
            # every element active and accepting (the common case): what the lines below give then,
            # without their forty array operations: no run, no reset, every measurement used
            if not self._run_clear[which]:
                self._run_n[which] = np.zeros(n_old.shape)
                self._run_clear[which] = True
            self.counts[_UPDATES[which]] += 1
            self._was_reset = self._none_reset
            return self._all_used
        # elements not ``active`` (their fix's altitude was rejected: no velocity to judge) keep their run
        act = True if active is None else active
        rej = ~ok & act
        fresh = rej & ((n_old == 0) | resumed | ~(np.abs(meas - self._run_meas[which]) <= tol))
        t0 = np.where(fresh, t, self._run_t0[which])
        m0 = np.where(fresh, meas, self._run_m0[which])
        n = np.where(ok & act, 0, np.where(fresh, 1, np.where(rej, n_old + 1, n_old)))
        reset = rej & (n >= pr.reacq_n) & ((t - t0) >= pr.gate_reset)
        self._run_n[which] = np.where(reset, 0, n)
        self._run_clear[which] = False
        self._run_t0[which] = t0
        self._run_m0[which] = m0
        self._run_meas[which] = np.where(rej, meas, self._run_meas[which])
        if reset.any():
            span = np.maximum(t - t0, 1e-9)
            self._reset_to(which, reset, meas, r, (meas - m0) / span, span)
        use = (ok & act) | reset
        self.counts[_REJECTED[which]] += rej
        self.counts[_UPDATES[which]] += use
        self._was_reset = reset
        return use
