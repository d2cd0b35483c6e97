"""The exact linear-Gaussian side of the study (issue 14): the optimum and the closed loop's true covariance.

The study's truth (hilnav.study.runner, sim.errmodels) is linear and Gaussian in the INS errors, so two
things can be computed exactly rather than estimated from runs:

* :class:`OptimalFilter`, the ``optimum`` row: the discrete Kalman filter of the truth's own model (SPEC
  §7), i.e. the minimum-mean-square-error estimator no filter of these sensors can beat. It takes the
  same samples as the rows and fuses every baro sample and GPS fix at its own time with the exact
  discrete model below (the baro bias and the GPS biases as states, no gate, no floor, no approximation
  of Φ or Q).
* :func:`closed_loop_covariance`: the true error covariance of a row whose gains do not depend on the
  data (the ``constant`` and ``kalman`` modes), by the covariance recursion of the linear closed loop
  with the true noise: Σ ← Φ Σ Φᵀ + Q between samples, Σ ← (I - K H) Σ (I - K H)ᵀ + K R Kᵀ at each
  update, with K the gain the row's filter applies at that update. The study takes the gains from its
  own batch (run 0's filter of each such row: the covariance, and so the gains, of a linear row depend on
  the schedule only, unless a gate rejects a sample); :func:`oracle_gains` computes them without a
  study. Its altitude variance, averaged over the outage samples, is the exact outage mean square that
  the Monte Carlo rms estimates.

Error state, up-positive (estimate minus truth; the biases are truth minus estimate, as in vertical.py)::

    z = [eh, ev, ea, eb, gh, gv]
    eh: altitude, ev: vertical velocity, ea: accelerometer bias - ab, eb: baro bias - bb,
    gh, gv: GPS altitude and velocity biases - their estimates

Exact discrete model at the IMU step dt (the runner's schedule: propagate, then baro, then GPS):

* the INS integrates the mean specific force per sample with white noise w (σ per sample, Table 1) and
  gravity at the INS altitude: with e_a = c0·eh + ea + w, ev ← ev + e_a·dt, eh ← eh + ev·dt + e_a·dt²/2
  (the trapezoid of the mechanization); c0 = -dg/dh (the gravity gradient, linearised);
* ea is a random constant plus the truth's random walk (σ_w·√dt per step), gh and gv are constants;
* the baro bias is the truth's first-order Gauss–Markov sequence *at the baro samples* (sim.errmodels:
  B ← p·B + σ_B·√(1-p²)·n before every sample but the first, p = exp(-T/τ));
* baro: Dh = eh - eb - v_B, R = σ_v²; GPS altitude: eh - gh - n_h; GPS velocity: ev - gv - n_v.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilnav.nav.config import NavConfig
from hilnav.nav.gravity import GravityModel
from hilnav.nav.vertical import VerticalChannel
from hilnav.study.errors import SensorErrors

N_STATES = 6
#: each measurement as (the state it measures, the bias it carries): h·x = x[i] - x[j]
BARO_TERMS = (0, 3)
GPS_ALT_TERMS = (0, 4)
GPS_VEL_TERMS = (1, 5)


def h_row(terms: tuple[int, int]) -> np.ndarray:
    """The measurement's row of H: +1 at the state, -1 at its bias."""
    h = np.zeros(N_STATES)
    h[terms[0]], h[terms[1]] = 1.0, -1.0
    return h


H_BARO = h_row(BARO_TERMS)
#: how the optimum's correction K·nu enters its state z: subtracted from the errors, added to the bias
#: estimates (hilnav.study.exact.OptimalFilter._update)
_CORRECTION_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, 1.0, 1.0])


# ``m @ h`` for the row h of (i, j) is the difference of columns i and j of m: the same float as the
# product (the other terms are exact zeros, the ±1 ones exact), without a matrix product's call; the
# updates below write it out (m[:, i] - m[:, j]), as they run 15 600 times a study
#: modes whose gains do not depend on the data (no adaptive law): their covariance recursion is exact
LINEAR_MODES = ("constant", "kalman")


def not_linear_gaussian(errors: SensorErrors) -> str | None:
    """Why the exact computations do not apply to these truth errors, or None when they do."""
    if errors.imu.accel_scale_std or errors.baro.scale_std:
        return "a scale-factor error (errors.imu.accel_scale_std, errors.baro.scale_std) is not additive noise"
    return None


@dataclass(frozen=True)
class TruthModel:
    """The discrete error model above, for the truth's errors and the study's rates."""

    dt_s: float
    baro_dt_s: float
    c0_per_s2: float
    errors: SensorErrors

    @classmethod
    def of(cls, errors: SensorErrors, imu_hz: float, baro_hz: float, lat_deg: float) -> TruthModel:
        problem = not_linear_gaussian(errors)
        if problem:
            raise ValueError(f"the exact computations need a linear-Gaussian truth: {problem}")
        return cls(1.0 / imu_hz, 1.0 / baro_hz, GravityModel.at(lat_deg).c0_per_s2, errors)

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, Q) of one IMU step."""
        dt = self.dt_s
        half = 0.5 * dt * dt
        phi = np.eye(N_STATES)
        phi[0, 0] += half * self.c0_per_s2
        phi[0, 1] = dt
        phi[0, 2] = half
        phi[1, 0] = self.c0_per_s2 * dt
        phi[1, 2] = dt
        g = np.array([half, dt, 0.0, 0.0, 0.0, 0.0])  # how the sample's white noise enters
        q = self.errors.imu.accel_noise_mps2 ** 2 * np.outer(g, g)
        q[2, 2] += self.errors.imu.accel_bias_walk_mps2_per_rts ** 2 * dt
        return phi, q

    def initial(self) -> np.ndarray:
        """Σ at t = 0: the drawn INS errors and the biases' 1σ, independent."""
        e = self.errors
        return np.diag([e.init_alt_sigma_m ** 2, e.init_vz_sigma_mps ** 2, e.imu.accel_bias_mps2 ** 2,
                        e.baro.bias_m ** 2, e.gps.alt_bias_m ** 2, e.gps.vel_bias_mps ** 2])

    def baro_transition(self) -> tuple[float, float]:
        """(p, q): the baro bias's step between two samples, B ← p·B + √q·n (sim.errmodels)."""
        p = math.exp(-self.baro_dt_s / self.errors.baro.bias_tau_s)
        return p, self.errors.baro.bias_m ** 2 * (1.0 - p * p)


class _Propagator:
    """Σ over n IMU steps, Σ ← Φⁿ Σ Φⁿᵀ + Qₙ, with (Φⁿ, Qₙ) computed once per n."""

    def __init__(self, model: TruthModel) -> None:
        self.phi, self.q = model.step()
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {0: (np.eye(N_STATES), np.zeros((N_STATES,) * 2))}

    def over(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        if n not in self._cache:
            phi_n, q_n = self.over(n - 1)
            self._cache[n] = (self.phi @ phi_n, self.phi @ q_n @ self.phi.T + self.q)
        return self._cache[n]

    def __call__(self, sigma: np.ndarray, n: int) -> np.ndarray:
        phi_n, q_n = self.over(n)
        return phi_n @ sigma @ phi_n.T + q_n


def _joseph(sigma: np.ndarray, k: np.ndarray, h: np.ndarray, r: float) -> np.ndarray:
    a = np.eye(N_STATES) - np.outer(k, h)
    out = a @ sigma @ a.T + r * np.outer(k, k)
    return 0.5 * (out + out.T)


def _baro_bias_step(sigma: np.ndarray, p: float, q: float) -> np.ndarray:
    """The baro bias's step B ← p·B + √q·n on Σ (6, 6) or a stack of them (..., 6, 6)."""
    out = sigma.copy()
    out[..., 3, :] *= p
    out[..., :, 3] *= p
    out[..., 3, 3] += q
    return out


class OptimalFilter:
    """The exact discrete Kalman filter of the truth's model, for N runs at once (arrays (N,)).

    The covariance and so the gains are the same for every run (no gate, linear model): one 6×6 P.
    It runs in error-state form: ``eh``, ``ev`` are the actual altitude and velocity errors of its
    estimate, propagated by the linearised mechanization above with the realized accelerometer errors
    (measured minus true specific force); ``bias_est`` holds its estimates of the accelerometer, baro
    and GPS biases. This equals running the INS of vertical.py on the samples and
    correcting it, to the gravity gradient's second order (≈ 1e-10 m here), and costs a matrix product
    per update instead of a step of numpy per IMU sample.
    """

    def __init__(self, model: TruthModel, init_alt_err_m: np.ndarray, init_vz_err_mps: np.ndarray) -> None:
        self.model = model
        self._prop = _Propagator(model)
        eh = np.asarray(init_alt_err_m, dtype=float).copy()
        #: the state of every run, (6, N): eh, ev, then the estimates of the accelerometer, baro, GPS
        #: altitude and GPS velocity biases (the order of the error state z)
        self._z = np.empty((N_STATES, eh.size))
        self._z[0] = eh
        self._z[1] = np.asarray(init_vz_err_mps, dtype=float) + np.zeros_like(eh)
        self._z[2:] = 0.0
        self.P = model.initial()
        self._pending = 0  # IMU steps since P was last propagated
        self._baro_started = False
        self._p_baro, self._q_baro = model.baro_transition()
        #: per segment length n: the weights (2, n) of its accelerations, their sums (2, 1) and the
        #: columns (2, 1) of Φⁿ's (eh, ev) block
        self._segments: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        e = model.errors
        self._r = {"baro": e.baro.noise_m ** 2, "alt": e.gps.alt_noise_m ** 2, "vel": e.gps.vel_noise_mps ** 2}

    @property
    def eh(self) -> np.ndarray:
        """The altitude errors (N,) (a view of the state: copy to keep)."""
        return self._z[0]

    @property
    def ev(self) -> np.ndarray:
        """The velocity errors (N,) (a view of the state)."""
        return self._z[1]

    @property
    def bias_est(self) -> np.ndarray:
        """The estimates (4, N) of the accelerometer, baro, GPS altitude and GPS velocity biases (a view)."""
        return self._z[2:]

    def _w(self, n: int) -> np.ndarray:
        """(2, n): how the n accelerations of a segment enter (eh, ev) at its end."""
        return self._segment(n)[0]

    def _segment(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        seg = self._segments.get(n)
        if seg is None:
            phi, _ = self._prop.over(1)
            a = phi[:2, :2]
            b = phi[:2, 2]  # the accelerometer error enters like ea
            cols = [b]
            for _ in range(n - 1):
                cols.append(a @ cols[-1])
            w = np.array(cols[::-1]).T
            phi_n, _ = self._prop.over(n)
            seg = self._segments[n] = (w, w.sum(axis=1), phi_n[:2, 0:1].copy(), phi_n[:2, 1:2].copy())
        return seg

    def advance(self, accel_err_mps2: np.ndarray) -> None:
        """The next n IMU steps; ``accel_err_mps2`` (n, N) is measured minus true specific force."""
        n = accel_err_mps2.shape[0]
        if n == 0:
            return
        w, w_sum, col_h, col_v = self._segment(n)
        z = self._z
        drive = w @ accel_err_mps2 - np.outer(w_sum, z[2])  # the INS subtracts ab
        # eh' = Φ00·eh + Φ01·ev + drive0, ev' = Φ10·eh + Φ11·ev + drive1, both rows at once
        e = col_h * z[0]
        e += col_v * z[1]
        e += drive
        z[:2] = e
        self._pending += n

    def _sync(self) -> None:
        if self._pending:
            self.P = self._prop(self.P, self._pending)
            self._pending = 0

    def _update(self, h: tuple[int, int], r: float, nu: np.ndarray) -> None:
        self._sync()
        i, j = h
        ph = self.P[:, i] - self.P[:, j]  # P hᵀ
        s = float(ph[i] - ph[j]) + r
        if s <= 0.0:  # a noiseless measurement of a state already known exactly: nothing to learn
            return
        k = ph / s
        # the Kalman gain's own update, P - S·k·kᵀ (equal to the Joseph form for this gain), kept symmetric
        p = self.P - s * np.multiply.outer(k, k)
        self.P = 0.5 * (p + p.T)
        # z -= K·nu: the errors directly, the bias estimates by the opposite sign (z = truth - estimate);
        # as z + (∓k)·nu, which is exactly z ∓ k·nu (a negation is exact)
        self._z += (k * _CORRECTION_SIGN)[:, None] * nu

    def baro_update(self, baro_err_m: np.ndarray) -> None:
        """A baro sample whose error (measured minus true altitude) is ``baro_err_m``: Dh = h - (h_B - bb)."""
        self._sync()
        if self._baro_started:
            self.P = _baro_bias_step(self.P, self._p_baro, self._q_baro)
        self._baro_started = True
        self._update(BARO_TERMS, self._r["baro"], self._z[0] - baro_err_m + self._z[3])

    def gps_update(self, alt_err_m: np.ndarray, vz_err_mps: np.ndarray | None) -> None:
        """A fix whose errors (measured minus true) are given; the velocity only when fed."""
        self._update(GPS_ALT_TERMS, self._r["alt"], self._z[0] - alt_err_m + self._z[4])
        if vz_err_mps is not None:
            self._update(GPS_VEL_TERMS, self._r["vel"], self._z[1] - vz_err_mps + self._z[5])

    @property
    def alt_std_m(self) -> float:
        self._sync()
        return math.sqrt(self.P[0, 0])

    @property
    def vz_std_mps(self) -> float:
        self._sync()
        return math.sqrt(self.P[1, 1])


class Schedule:
    """The runner's schedule (hilnav.study.runner): IMU step k = 1..n_steps propagates, then fuses the baro
    at k % baro_div == 0 and a fix at k % gps_div == 0 where gps_ok[k] (altitude, then velocity when fed),
    then records at k % stats_div == 0."""

    def __init__(self, n_steps: int, baro_div: int, gps_div: int, stats_div: int, gps_ok: np.ndarray,
                 gps_velocity: bool) -> None:
        self.n_steps, self.baro_div, self.gps_div, self.stats_div = n_steps, baro_div, gps_div, stats_div
        self.gps_ok = gps_ok
        self.gps_velocity = gps_velocity

    def events(self) -> Any:
        """(k, steps since the previous event, baro now, GPS now, record now) at every event step (found
        with array operations: the schedule has 60 000 steps and a tenth of them are events)."""
        k = np.arange(1, self.n_steps + 1)
        baro = k % self.baro_div == 0
        gps = (k % self.gps_div == 0) & np.asarray(self.gps_ok[1:self.n_steps + 1], dtype=bool)
        stat = k % self.stats_div == 0
        at = np.flatnonzero(baro | gps | stat)
        ks = k[at]
        pending = np.diff(ks, prepend=0)
        yield from zip(ks.tolist(), pending.tolist(), baro[at].tolist(), gps[at].tolist(), stat[at].tolist())


def oracle_gains(navs: Sequence[NavConfig], schedule: Schedule, dt_s: float, lat_deg: float) -> list[np.ndarray]:
    """The gains the rows' own filters apply on the schedule, one (rows, 4) array (k0..k3) per update in
    the order applied: their VerticalChannel run with zero innovations (the covariance, and so the gains,
    of a linear row do not depend on the data). The study takes the same gains from its own batch."""
    zeros = np.zeros(len(navs))
    vc = VerticalChannel.batch(list(navs), zeros, zeros, lat_deg)
    trace: list[tuple[Any, Any, Any, Any]] = []
    vc.gain_trace = trace
    g_rest = vc.grav.g(0.0)
    for k, pending, baro, gps, _ in schedule.events():
        vc.propagate(g_rest, pending * dt_s)  # time only: the state is zeroed before each update
        if baro:
            vc.h, vc.v, vc.ab, vc.bb = zeros.copy(), zeros.copy(), zeros.copy(), zeros.copy()
            vc.baro_update(zeros, schedule.baro_div * dt_s, bool(schedule.gps_ok[k]))
        if gps:
            vc.h, vc.v, vc.ab, vc.bb = zeros.copy(), zeros.copy(), zeros.copy(), zeros.copy()
            vc.gps_update(zeros, zeros if schedule.gps_velocity else None)
    return [gains_of(g, len(navs), np.arange(len(navs))) for g in trace]


def gains_of(k4: tuple[Any, Any, Any, Any], n: int, select: np.ndarray) -> np.ndarray:
    """(len(select), 4): one update's gains (k0..k3) of a VerticalChannel of n filters, at ``select``."""
    out = np.empty((select.size, 4))
    for j, x in enumerate(k4):
        # a gain is a float (the same for every filter) or an (n,) array; the study calls this per update
        out[:, j] = x[select] if isinstance(x, np.ndarray) and x.ndim else np.broadcast_to(float(x), (n,))[select]
    return out


def closed_loop_covariance(
    gains: Sequence[np.ndarray],
    model: TruthModel,
    schedule: Schedule,
) -> tuple[np.ndarray, np.ndarray]:
    """The true variances (altitude m², velocity m²/s²) of linear rows at every statistics instant, each
    (rows, times), from the gains (rows, 4) they applied at each update of the schedule, in order
    (:func:`oracle_gains`, or the study's own batch). All rows at once: Σ is a (rows, 6, 6) array.
    """
    if not gains:
        raise ValueError("closed_loop_covariance: no gains (a schedule without updates)")
    n_rows = gains[0].shape[0]
    prop = _Propagator(model)
    p_b, q_b = model.baro_transition()
    e = model.errors
    r_baro, r_alt, r_vel = e.baro.noise_m ** 2, e.gps.alt_noise_m ** 2, e.gps.vel_noise_mps ** 2
    sigma = np.repeat(model.initial()[None], n_rows, axis=0)
    baro_started = False
    var_h: list[np.ndarray] = []
    var_v: list[np.ndarray] = []
    # every update's K = (k0, k1, k2, k3, 0, 0) per row, padded once, as columns and as rows
    k_all = np.zeros((len(gains), n_rows, N_STATES))
    k_all[:, :, :4] = np.asarray(gains)
    k_cols, k_rows = k_all[:, :, :, None], k_all[:, :, None, :]
    it = iter(range(len(gains)))

    def apply(sig: np.ndarray, h_vec: tuple[int, int], r: float) -> np.ndarray:
        # vertical.py corrects h -= k0·nu, v -= k1·nu, ab += k2·nu, bb += k3·nu: on z = [eh, ev,
        # bias - ab, B - bb, ...] that is z -= K·nu with K = (k0, k1, k2, k3, 0, 0); Joseph form for
        # any gain: Σ - K cᵀ - c Kᵀ + (hᵀc + R) K Kᵀ with c = Σ h
        u = next(it)
        k_col = k_cols[u]
        i, j = h_vec
        c = sig[:, :, i] - sig[:, :, j]  # Σ hᵀ per row
        s = (c[:, i] - c[:, j]) + r
        kc = k_col * c[:, None, :]
        out = sig - kc - kc.transpose(0, 2, 1) + s[:, None, None] * k_col * k_rows[u]
        return 0.5 * (out + out.transpose(0, 2, 1))

    for _, pending, baro, gps, stat in schedule.events():
        phi_n, q_n = prop.over(pending)
        sigma = phi_n @ sigma @ phi_n.T + q_n
        if baro:
            if baro_started:
                sigma = _baro_bias_step(sigma, p_b, q_b)
            baro_started = True
            sigma = apply(sigma, BARO_TERMS, r_baro)
        if gps:
            sigma = apply(sigma, GPS_ALT_TERMS, r_alt)
            if schedule.gps_velocity:
                sigma = apply(sigma, GPS_VEL_TERMS, r_vel)
        if stat:
            var_h.append(sigma[:, 0, 0].copy())
            var_v.append(sigma[:, 1, 1].copy())
    if next(it, None) is not None:
        raise ValueError("closed_loop_covariance: more gains than updates in the schedule")
    return np.array(var_h).T, np.array(var_v).T
