"""The study's sampling design (issue 14): stratified draws of what decides a run's outage error.

Why. With iid draws, 100 runs cannot resolve the constant row's outage rms to 5 %: the per-run mean
square in the outages has a coefficient of variation near 1. It is not the per-run random constants
(initial errors, accelerometer bias, baro bias: together under 2 % of the outage mean square) that
spread it, but the white noise of the sensors during the outage, through the damping loop: the loop's
outage altitude error is, to 99.7 %, *one* random direction of that noise per window (its slowest mode,
the first principal component below), and its square is a χ² with one degree of freedom per window
and run.

How. Per outage window W the loop's altitude error at the baro instants in W is linear in the
standardised white noise n of the accelerometer samples and baro samples of W (SPEC §7's exact model,
:class:`hilnav.study.exact.TruthModel`, with the gains the loop applies in the outage): e = L·n. The
eigenvectors of L·Lᵀ give the orthonormal directions u_1, u_2, ... of noise space (u_c = Lᵀv_c/√λ_c) in
decreasing order of the part of Var(mean e²) they carry (2λ_c²/M²). Each run's noise of W is drawn as

    n = n' - U·(Uᵀn') + U·ξ,     n' ~ N(0, I) iid,  U = [u_1 .. u_m] orthonormal,  ξ ~ N(0, I_m)

which is exactly N(0, I) whatever ξ is, as long as ξ is N(0, I_m) and independent of n': each run's
draws have exactly the iid design's distribution. Across runs the ξ (and the four per-run constants)
form a Latin hypercube: in every dimension the N runs take one value in each of N equiprobable strata
(a random permutation per dimension, a uniform position inside the stratum, the normal quantile of
it). A run alone is still uniform in the hypercube, so its marginal distribution is unchanged; the N
runs together cover each dimension evenly, which removes the main effect of each ξ_c — here almost the
whole variance of the outage mean square.

What it is not: antithetic pairs (±n) would do nothing here, since a linear system's squared error is
even in n. The draws are the same for every row (common random numbers, SPEC §7); the directions are the
reference row's loop at zero innovation (a kalman reference row: the same config's constant loop), so
other rows gain as much as their outage errors share those directions. Under this design a run's draws
depend on (seed, runs, run index), not on (seed, run index) alone: a 4-run study is not the first four
runs of a 100-run one (it is with ``sampling = "iid"``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from hilnav.nav.config import NavConfig
from hilnav.nav.gravity import GravityModel
from hilnav.nav.vertical import VerticalChannel
from hilnav.study import exact as ex
from hilnav.study.errors import SensorErrors

#: the sampling designs of a scenario (``sampling``): the default first
SAMPLINGS: tuple[str, ...] = ("stratified", "iid")
#: principal directions stratified per outage window (the first carries 99.7 % of the variance of the
#: window's mean square at Table 1, the first four all but 2e-6 of it)
COMPONENTS_PER_WINDOW = 4
#: the per-run random constants stratified: initial altitude and velocity errors, accel bias, baro bias
N_CONSTANTS = 4
#: entropy tag of the design's own generator (the Latin-hypercube permutations and positions)
_TAG = 0x5354_5241_5441  # "STRATA"
_NORMAL = NormalDist()


@dataclass(frozen=True)
class WindowBasis:
    """The stratified directions of one outage window.

    The window's noise is its baro periods n = 0..M-1 (the period ending at the n-th baro instant of
    the window), each ``baro_div`` accelerometer samples then one baro sample; ``u`` is (M, baro_div + 1,
    m): column c is u_c over those inputs, orthonormal over all of them.
    """

    accel0: int  # index of the window's first accelerometer sample (0-based, the run's sample count)
    baro0: int  # index of its first baro sample
    u: np.ndarray

    @property
    def periods(self) -> int:
        return int(self.u.shape[0])

    @property
    def baro_div(self) -> int:
        return int(self.u.shape[1]) - 1

    @property
    def components(self) -> int:
        return int(self.u.shape[2])


@dataclass(frozen=True)
class Design:
    """The stratified design of a study: the per-window bases; the constants are always stratified."""

    windows: tuple[WindowBasis, ...]

    @property
    def dims(self) -> int:
        """Dimensions of the Latin hypercube: the constants, then each window's components."""
        return N_CONSTANTS + sum(w.components for w in self.windows)


def loop_outage_gain(nav: NavConfig, baro_dt_s: float, lat_deg: float) -> tuple[float, float, float, float]:
    """(k0, k1, k2, k3) the loop of ``nav`` applies at a baro sample in an outage at zero innovation (the
    adaptive laws' multiplier at 0 is 1): one update of its own VerticalChannel, so it is vertical.py's
    gain, not a copy of its rule. A kalman config gives its constant loop's (it has no damping loop)."""
    cfg = nav if nav.mode != "kalman" else nav.with_(mode="constant")
    zero = np.zeros(1)
    vc = VerticalChannel.batch([cfg], zero, zero, lat_deg)
    trace: list[tuple[object, object, object, object]] = []
    vc.gain_trace = trace
    vc.propagate(vc.grav.g(0.0), baro_dt_s)
    vc.baro_update(zero, baro_dt_s, False)
    k = ex.gains_of(trace[-1], 1, np.arange(1))[0]
    return float(k[0]), float(k[1]), float(k[2]), float(k[3])


def _responses(model: ex.TruthModel, gain: Sequence[float], baro_div: int, periods: int) -> np.ndarray:
    """(lag, baro_div + 1): the altitude error after the update at a baro instant ``lag`` periods after
    the period of a unit standardised input: accelerometer sample j of that period (j = 0..baro_div-1),
    then its baro sample. The exact model's one IMU step (Φ, and the white noise entering as g = [dt²/2,
    dt]·σ_a), the baro bias's Gauss–Markov step and the loop's update z ← (I - K H) z + K·σ_B·v."""
    phi, _ = model.step()
    dt = model.dt_s
    e = model.errors
    k = np.zeros(ex.N_STATES)
    k[:4] = gain
    update = np.eye(ex.N_STATES) - np.outer(k, ex.H_BARO)
    p_b, _ = model.baro_transition()
    bias_step = np.eye(ex.N_STATES)
    bias_step[3, 3] = p_b
    g = np.zeros(ex.N_STATES)
    g[:2] = (0.5 * dt * dt, dt)
    # the state at the end of the period (after its update) from each input of the period
    entry = np.empty((ex.N_STATES, baro_div + 1))
    x = g * e.imu.accel_noise_mps2
    for j in range(baro_div - 1, -1, -1):  # the last sample of the period is propagated 0 more steps
        entry[:, j] = update @ bias_step @ x
        x = phi @ x
    entry[:, baro_div] = k * e.baro.noise_m
    period = update @ bias_step @ np.linalg.matrix_power(phi, baro_div)
    out = np.empty((periods, baro_div + 1))
    row = np.zeros(ex.N_STATES)
    row[0] = 1.0  # the altitude error
    for lag in range(periods):
        out[lag] = row @ entry
        row = row @ period
    return out


def _covariance(r: np.ndarray) -> np.ndarray:
    """(M, M) covariance of the window's altitude errors from the responses ``r`` of :func:`_responses`:
    the error at instant i sums the inputs of periods n <= i, so C[i, i+d] = sum_{l <= i} r_l · r_{l+d}."""
    periods = r.shape[0]
    gram = r @ r.T
    cov = np.zeros((periods, periods))
    for d in range(periods):
        cs = np.cumsum(np.diagonal(gram, d))
        idx = np.arange(periods - d)
        cov[idx, idx + d] = cs
        cov[idx + d, idx] = cs
    return cov


@functools.lru_cache(maxsize=16)
def _directions(model: ex.TruthModel, gain: tuple[float, float, float, float], baro_div: int, periods: int,
                components: int) -> np.ndarray:
    """(periods, baro_div + 1, m): the window's first m principal directions (module docstring), m <=
    ``components`` (fewer when the window's error has fewer non-zero modes)."""
    r = _responses(model, gain, baro_div, periods)
    lam, vec = np.linalg.eigh(_covariance(r))
    order = np.argsort(lam)[::-1][:components]
    keep = [c for c in order if lam[c] > 1e-12 * max(lam[order[0]], 0.0) and lam[c] > 0.0]
    if not keep:
        return np.zeros((periods, baro_div + 1, 0))
    v = vec[:, keep] / np.sqrt(lam[keep])
    # an eigenvector's sign is LAPACK's choice, and it differs between OpenBLAS's kernels for one CPU and
    # another's (SkylakeX and Zen give opposite signs here): fixed by the first entry that is not small, so
    # that a seed gives the same draws on every machine. A window's directions are smooth in time (the
    # error of a random walk): that entry is on a rising flank, never at a node where the sign could turn
    first = np.argmax(np.abs(v) > 1e-3 * np.max(np.abs(v), axis=0), axis=0)
    v = v * np.sign(v[first, np.arange(v.shape[1])])[None, :]
    # u_c = Lᵀ v_c / √λ_c: the input of period n, slot j, is sum over lags l of r_l[j] · v_c[n + l]
    u = np.zeros((periods, baro_div + 1, len(keep)))
    for lag in range(periods):
        u[:periods - lag] += r[lag][None, :, None] * v[lag:, None, :]
    # exactly orthonormal (the marginal law of the draws rests on it), in the same order and signs
    q, rr = np.linalg.qr(u.reshape(-1, len(keep)))
    q = q * np.sign(np.diagonal(rr))[None, :]
    return q.reshape(u.shape)


def design(errors: SensorErrors, imu_hz: float, baro_hz: float, lat_deg: float, n_steps: int,
           outages: Sequence[tuple[float, float]], nav: NavConfig,
           components: int = COMPONENTS_PER_WINDOW) -> Design:
    """The stratified design of a study: one basis per outage window with baro instants in it, from the
    loop of ``nav`` (the reference row's) in the outage and the truth's noise (:class:`TruthModel`)."""
    dt_s = 1.0 / imu_hz
    baro_div = round(imu_hz / baro_hz)
    # the truth's model without the linear-Gaussian check: a scale factor does not change Φ or the noise
    model = ex.TruthModel(dt_s, baro_div * dt_s, GravityModel.at(lat_deg).c0_per_s2, errors)
    gain = loop_outage_gain(nav, baro_div * dt_s, lat_deg)
    baro_steps = np.arange(baro_div, n_steps + 1, baro_div)
    t_b = np.arange(n_steps + 1)[baro_steps] * dt_s  # as the runner's t_imu, so that the windows agree
    bases = []
    for start_s, end_s in outages:
        j = np.nonzero((t_b >= start_s) & (t_b < end_s))[0]
        if j.size == 0:
            continue
        u = _directions(model, gain, baro_div, int(j.size), components)
        if u.shape[2]:
            bases.append(WindowBasis(int(baro_steps[j[0]]) - baro_div, int(j[0]), u))
    return Design(tuple(bases))


def latin_hypercube(seed: int, runs: int, dims: int) -> np.ndarray:
    """(runs, dims) standard normals: per dimension one in each of ``runs`` equiprobable strata, in a
    random order, at a uniform position inside its stratum (so each run alone is iid N(0, 1))."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, _TAG])))
    out = np.empty((runs, dims))
    for d in range(dims):
        perm = rng.permutation(runs)
        pos = rng.random(runs)
        while np.any(pos == 0.0):  # the open interval (0, 1): the quantile of 0 is -infinity
            pos[pos == 0.0] = rng.random(int(np.sum(pos == 0.0)))
        out[:, d] = [_NORMAL.inv_cdf(float(u)) for u in (perm + pos) / runs]
    return out


def stratified_noise(basis: WindowBasis, noise: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """The window's standardised noise (M, baro_div + 1) of one run from iid ``noise`` of that shape and
    the run's stratified coordinates ``xi`` (m,): n' - U·(Uᵀn') + U·ξ (module docstring)."""
    u = basis.u.reshape(-1, basis.components)
    flat = noise.reshape(-1)
    # einsum's own loops, not BLAS: a multi-threaded gemv splits the long sum Uᵀn' across threads, so
    # the draws would depend in the last bit on the BLAS threads of the process (a Dask worker has one)
    return (flat + np.einsum("lm,m->l", u, xi - np.einsum("lm,l->m", u, flat))).reshape(noise.shape)


def window_rms_cv(model: ex.TruthModel, gain: tuple[float, float, float, float], baro_div: int,
                  periods: int) -> tuple[float, list[float]]:
    """For the docs and tests: the coefficient of variation of one window's mean square error of the
    loop (√(2 Σλ²)/Σλ) and the fraction of its variance left after the first 1, 2, 4, 8 directions."""
    lam = np.sort(np.linalg.eigvalsh(_covariance(_responses(model, gain, baro_div, periods))))[::-1]
    total = float(np.sum(lam**2))
    left = [float(1.0 - np.sum(lam[:m] ** 2) / total) for m in (1, 2, 4, 8)]
    return math.sqrt(2.0 * total) / float(np.sum(lam)), left
