"""Allan deviation with confidence intervals, its standard read-outs, and the white + Gauss–Markov fit.

The deviation itself is allantools' overlapping Allan deviation (``allantools.oadev`` on "frequency"
data: a rate, an acceleration or an altitude sampled at a constant rate). Confidence intervals are
chi-square intervals with Greenhall's equivalent degrees of freedom (``allantools.edf_greenhall``,
``allantools.confidence_interval``; NIST SP 1065 §5.3), the noise type at each τ taken from the
local slope of the curve.

Read-outs (IEEE Std 952-1997 Annex C, for a sensor whose output is a rate x):

* white noise (slope -1/2): σ(τ) = N / √τ, N the random walk coefficient (velocity random walk for an
  accelerometer, angle random walk for a gyro, in units of x·√s); a white noise of σ per sample at
  rate f has N = σ / √f;
* bias instability (slope 0): B = min σ(τ) / √(2 ln 2 / π) = min σ / 0.664;
* rate random walk (slope +1/2): σ(τ) = K √(τ/3).

A read-out the curve does not show (no flat part, no rising part) is reported as *unresolved* with a
valid upper bound: any such noise would lie under the curve.

The noise models that go into the ``[nav]`` keys come from a fit of a sum of terms to the Allan
variance, weighted by each point's degrees of freedom: white σ²/m (m = τ·f samples per average),
flicker (0.664 B)², rate random walk K²τ/3, and for the baro (SPEC §3) a first-order Gauss–Markov
bias σ_B² (τ_c/τ)² (2τ/τ_c - 3 + 4 e^(-τ/τ_c) - e^(-2τ/τ_c)). The variance is linear in the squared
coefficients, so for a given τ_c the fit is a small non-negative least squares; τ_c is searched on a
log grid and refined by golden section. Their confidence intervals come from a seeded parametric
bootstrap (simulate the fitted model with the recording's length, refit, take the spread).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import allantools
import numpy as np

from hilnav.calib.biaswalk import nnls_small

#: √(2 ln 2 / π): the flat part of the Allan deviation of flicker noise of coefficient B is 0.664 B
BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: default two-sided confidence level of every interval reported
DEFAULT_CONFIDENCE = 0.95


@dataclass(frozen=True, eq=False)
class AllanCurve:
    """Overlapping Allan deviation of one series; arrays share the shape (n_tau,)."""

    taus_s: np.ndarray
    adev: np.ndarray
    adev_lo: np.ndarray
    adev_hi: np.ndarray
    edf: np.ndarray
    #: noise-type exponent α (frequency PSD ∝ f^α) used for each point's edf, from the local slope
    alpha: np.ndarray
    n_samples: int
    rate_hz: float
    confidence: float

    @property
    def slopes(self) -> np.ndarray:
        """Local log-log slope at each point (central differences; one-sided at the ends)."""
        if self.taus_s.size < 2:
            return np.zeros_like(self.taus_s)
        return np.asarray(np.gradient(np.log(self.adev), np.log(self.taus_s)))


def default_taus(n_samples: int, rate_hz: float, points_per_decade: int = 8, min_windows: int = 4) -> np.ndarray:
    """Averaging times from one sample up to n/(2·min_windows) samples, log-spaced, integer multiples."""
    m_max = max(1, n_samples // (2 * min_windows))
    decades = math.log10(m_max) if m_max > 1 else 0.0
    m = np.unique(np.round(np.logspace(0.0, decades, max(2, int(decades * points_per_decade) + 1))).astype(int))
    return np.asarray(m[m >= 1], dtype=float) / rate_hz


def _alpha_from_slope(slope: np.ndarray) -> np.ndarray:
    # σ ∝ τ^(μ/2) with μ = -α - 1 (SP 1065 Table 6) for -3 < α < 1; slope -1 (white/flicker phase) is α = 1..2
    alpha = np.clip(np.round(-2.0 * slope - 1.0), -2.0, 2.0)
    return np.asarray(alpha, dtype=float)


def allan_deviation(x: Sequence[float] | np.ndarray, rate_hz: float, taus_s: np.ndarray | None = None,
                    confidence: float = DEFAULT_CONFIDENCE, edf: np.ndarray | None = None) -> AllanCurve:
    """Overlapping Allan deviation of the rate-type series ``x`` sampled at ``rate_hz``, with intervals.

    ``edf`` reuses the degrees of freedom of an earlier curve at the same τ (the bootstrap's
    replicates), which skips Greenhall's sums; its length must match the τ kept.

    Raises ValueError when the series is too short for two averaging times or not finite.
    """
    data = np.asarray(x, dtype=float).ravel()
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"Allan deviation: rate_hz must be > 0, got {rate_hz!r}")
    if data.size < 16:
        raise ValueError(f"Allan deviation needs at least 16 samples, got {data.size}")
    if not np.all(np.isfinite(data)):
        raise ValueError("Allan deviation: the series has non-finite values; drop them first")
    if taus_s is None:
        taus_s = default_taus(data.size, rate_hz)
    taus, adev, _err, _n = allantools.oadev(data, rate=rate_hz, data_type="freq", taus=np.asarray(taus_s))
    taus = np.asarray(taus, dtype=float)
    adev = np.asarray(adev, dtype=float)
    keep = adev > 0
    taus, adev = taus[keep], adev[keep]
    slopes = np.gradient(np.log(adev), np.log(taus)) if taus.size >= 2 else np.zeros_like(taus)
    alpha = _alpha_from_slope(np.asarray(slopes))
    n_phase = data.size + 1  # allantools integrates frequency into N+1 phase points
    reuse = edf is not None and len(edf) == taus.size
    edf_out = np.asarray(edf, dtype=float).copy() if reuse and edf is not None else np.empty_like(taus)
    lo = np.empty_like(taus)
    hi = np.empty_like(taus)
    for i, (tau, dev) in enumerate(zip(taus, adev)):
        if not reuse:
            m = round(float(tau) * rate_hz)
            edf_out[i] = float(allantools.edf_greenhall(alpha=int(alpha[i]), d=2, m=m, N=n_phase, overlapping=True))
        lo[i], hi[i] = allantools.confidence_interval(dev=float(dev), edf=float(edf_out[i]), ci=confidence)
    return AllanCurve(taus, adev, lo, hi, edf_out, alpha, int(data.size), float(rate_hz), confidence)


# ---------------------------------------------------------------------------------------- read-outs
@dataclass(frozen=True)
class Readout:
    """One Allan read-out with its confidence interval [lo, hi] and the τ where it was read.

    ``resolved`` False: the curve does not show this noise; ``value`` (= ``hi``) is an upper bound and
    ``lo`` is 0.
    """

    name: str
    value: float
    lo: float
    hi: float
    tau_s: float
    resolved: bool
    units: str

    def as_dict(self) -> dict[str, object]:
        return {"value": self.value, "lo": self.lo, "hi": self.hi, "tau_s": self.tau_s,
                "resolved": self.resolved, "units": self.units}


def _slope_region(curve: AllanCurve, target: float, tol: float, start: int) -> list[int]:
    """Indices of the contiguous run of points from ``start`` on whose local slope is target ± tol."""
    s = curve.slopes
    idx = []
    for i in range(start, curve.taus_s.size):
        if abs(s[i] - target) <= tol:
            idx.append(i)
        elif idx:
            break
    return idx


#: a read-out taken from a single point (bias instability, rate random walk) needs this many degrees of
#: freedom: with fewer, the last points of a curve wander by ±50 % and fake a floor or a rise
MIN_EDF_READOUT = 10.0


def _reliable(curve: AllanCurve, min_edf: float = 3.0) -> np.ndarray:
    return np.asarray(curve.edf >= min_edf)


def _fit_fixed_slope(curve: AllanCurve, idx: list[int], slope: float, scale: float) -> tuple[float, float, float]:
    """Coefficient c of σ(τ) = c·scale·τ^slope over points ``idx``: edf-weighted mean in log, with a
    conservative interval (the weighted mean of the points' log half-widths: a bound on the spread of
    a weighted mean of correlated estimates)."""
    tau = curve.taus_s[idx]
    w = curve.edf[idx] / np.sum(curve.edf[idx])
    logc = np.log(curve.adev[idx]) - slope * np.log(tau) - math.log(scale)
    est = float(np.sum(w * logc))
    hw_lo = float(np.sum(w * (np.log(curve.adev[idx]) - np.log(curve.adev_lo[idx]))))
    hw_hi = float(np.sum(w * (np.log(curve.adev_hi[idx]) - np.log(curve.adev[idx]))))
    return math.exp(est), math.exp(est - hw_lo), math.exp(est + hw_hi)


def white_noise_readout(curve: AllanCurve, units: str, min_tau_s: float | None = None,
                        tol: float = 0.15) -> Readout:
    """N of the -1/2 line, read at τ = 1 s. Points below ``min_tau_s`` (default 10 samples) are left
    out: a sensor's anti-aliasing filter (the MPU-6050 DLPF) correlates neighbouring samples there."""
    if min_tau_s is None:
        min_tau_s = 10.0 / curve.rate_hz
    ok = _reliable(curve)
    eligible = [i for i in range(curve.taus_s.size) if curve.taus_s[i] >= min_tau_s * (1 - 1e-9) and ok[i]]
    if not eligible:
        eligible = [i for i in range(curve.taus_s.size) if ok[i]] or [0]
    idx = _slope_region(curve, -0.5, tol, eligible[0])
    idx = [i for i in idx if ok[i]]
    if not idx:
        # no white region: the smallest reliable τ bounds N from above
        i = eligible[0]
        bound = float(curve.adev_hi[i] * math.sqrt(curve.taus_s[i]))
        return Readout("white", bound, 0.0, bound, float(curve.taus_s[i]), False, units)
    value, lo, hi = _fit_fixed_slope(curve, idx, -0.5, 1.0)
    return Readout("white", value, lo, hi, 1.0, True, units)


def bias_instability_readout(curve: AllanCurve, units: str, tol: float = 0.2) -> Readout:
    """B = min σ / 0.664 where the curve flattens; unresolved (an upper bound) if it never does."""
    ok = np.nonzero(_reliable(curve, MIN_EDF_READOUT))[0]
    if ok.size == 0:
        ok = np.arange(curve.taus_s.size)
    i = int(ok[np.argmin(curve.adev[ok])])
    value = float(curve.adev[i] / BIAS_INSTABILITY_FACTOR)
    # a minimum at either end of the reliable points is no floor: the curve may still fall (or rise)
    flat = abs(float(curve.slopes[i])) <= tol and int(ok[0]) < i < int(ok[-1])
    if not flat:
        hi = float(curve.adev_hi[i] / BIAS_INSTABILITY_FACTOR)
        return Readout("bias_instability", hi, 0.0, hi, float(curve.taus_s[i]), False, units)
    return Readout("bias_instability", value, float(curve.adev_lo[i] / BIAS_INSTABILITY_FACTOR),
                   float(curve.adev_hi[i] / BIAS_INSTABILITY_FACTOR), float(curve.taus_s[i]), True, units)


def rate_random_walk_readout(curve: AllanCurve, units: str, tol: float = 0.2) -> Readout:
    """K of the +1/2 line at long τ, read at τ = 3 s (where σ = K); unresolved (an upper bound:
    the lowest K√(τ/3) line that touches the curve) if the curve never rises."""
    ok = _reliable(curve, MIN_EDF_READOUT)
    idx = [i for i in range(curve.taus_s.size) if ok[i]]
    if not idx:
        idx = list(range(curve.taus_s.size))
    i_min = idx[int(np.argmin(curve.adev[idx]))]
    region = [i for i in _slope_region(curve, 0.5, tol, i_min) if ok[i]]
    if region:
        value, lo, hi = _fit_fixed_slope(curve, region, 0.5, 1.0 / math.sqrt(3.0))
        return Readout("rate_random_walk", value, lo, hi, 3.0, True, units)
    bounds = curve.adev_hi[idx] * np.sqrt(3.0 / curve.taus_s[idx])
    j = int(np.argmin(bounds))
    hi = float(bounds[j])
    return Readout("rate_random_walk", hi, 0.0, hi, float(curve.taus_s[idx[j]]), False, units)


# ---------------------------------------------------------------------------------------- white + GM
def gm_allan_variance(taus_s: np.ndarray, sigma: float, tau_c_s: float, dt_s: float = 0.0) -> np.ndarray:
    """Allan variance of a first-order Gauss–Markov process of stationary σ and correlation time τ_c.

    ``dt_s`` > 0: the process sampled every dt_s (SPEC §3's discrete form, autocovariance σ² p^|j|,
    p = e^(-dt/τ_c)), averaged over m = τ/dt samples, exactly:
    AVAR = σ²/m² [m + 2p(m(1-p) - (1-p^m))/(1-p)² - p(1-p^m)²/(1-p)²].
    ``dt_s`` = 0: the continuous limit σ² (τ_c/τ)² (2τ/τ_c - 3 + 4e^(-τ/τ_c) - e^(-2τ/τ_c)). The two
    differ at τ of a few samples (at τ = dt the discrete one is 3/2 of the continuous one).
    """
    tau = np.asarray(taus_s, dtype=float)
    if dt_s > 0:
        m = np.maximum(tau / dt_s, 1.0)  # exact at whole m; smooth between (for drawing the fit)
        one_minus_p = -math.expm1(-dt_s / tau_c_s)
        p = 1.0 - one_minus_p
        one_minus_pm = -np.expm1(-m * dt_s / tau_c_s)
        # with expm1 for 1-p and 1-p^m the cancellation costs ~ eps/(τ/τ_c)² relative: 1e-6 at τ = 1e-5 τ_c,
        # where the term is negligible anyway
        diff = m * one_minus_p - one_minus_pm
        var = (m + 2.0 * p * diff / one_minus_p**2 - p * one_minus_pm**2 / one_minus_p**2) / (m * m)
        return np.asarray(sigma**2 * var)
    x = tau / tau_c_s
    small = x < 1e-4
    xs = np.where(small, 1.0, x)
    g = (2.0 * xs - 3.0 + 4.0 * np.exp(-xs) - np.exp(-2.0 * xs)) / (xs * xs)
    # series for small x (the closed form cancels there): g = 2x/3 - x²/2 + O(x³)
    g = np.where(small, 2.0 * x / 3.0 - x * x / 2.0, g)
    return np.asarray(sigma**2 * g)


def gauss_markov(rng: np.random.Generator, n: int, dt_s: float, sigma: float, tau_s: float) -> np.ndarray:
    """A stationary first-order Gauss–Markov series (SPEC §3 discrete form), vectorised in blocks:
    within a block B[k] = p^k (B0 + Σ p^-j s e_j), the block short enough that p^-k stays moderate."""
    p = math.exp(-dt_s / tau_s)
    drive = sigma * math.sqrt(1.0 - p * p)
    out = np.empty(n)
    e = rng.standard_normal(n) * drive
    b = rng.normal(0.0, sigma)
    block = max(1, min(n, int(10.0 * tau_s / dt_s)))
    for start in range(0, n, block):
        stop = min(n, start + block)
        k = np.arange(stop - start, dtype=float)
        pk = p**k
        first = 1 if start == 0 else 0
        terms = e[start:stop] / pk
        if first:
            terms[0] = 0.0  # the first sample is B[0] itself
        else:
            terms[0] = e[start]  # one step from the previous block's last value
            b = b * p
        seg = pk * (b + np.cumsum(terms))
        out[start:stop] = seg
        b = float(seg[-1])
    return out


TERMS = ("white", "flicker", "rrw", "gm")


@dataclass(frozen=True)
class TermFit:
    """A sum of noise terms fitted to an Allan curve (module doc). Absent terms are 0.

    white_sigma       white noise, σ per sample (AVAR σ²/(τ f); N = σ/√f)
    bias_instability  flicker floor B (AVAR (0.664 B)²)
    rrw               rate random walk K (AVAR K² τ / 3)
    gm_sigma, gm_tau_s  first-order Gauss–Markov term (AVAR gm_allan_variance)
    """

    terms: tuple[str, ...]
    white_sigma: float
    bias_instability: float
    rrw: float
    gm_sigma: float
    gm_tau_s: float
    #: False when the Gauss–Markov term is absent, zero or has its τ_c at the edge of the search
    gm_resolved: bool
    chi2: float

    def model_avar(self, taus_s: np.ndarray, rate_hz: float, term: str | None = None) -> np.ndarray:
        """The fitted Allan variance (or one term's part of it) at ``taus_s``."""
        tau = np.asarray(taus_s, dtype=float)
        parts = {
            "white": self.white_sigma**2 / (tau * rate_hz),
            "flicker": np.full_like(tau, (BIAS_INSTABILITY_FACTOR * self.bias_instability) ** 2),
            "rrw": self.rrw**2 * tau / 3.0,
            "gm": (gm_allan_variance(tau, self.gm_sigma, self.gm_tau_s, 1.0 / rate_hz) if self.gm_sigma > 0
                   else 0.0 * tau),
        }
        if term is not None:
            return np.asarray(parts[term])
        return np.asarray(sum(parts[t] for t in self.terms))

    def model_adev(self, taus_s: np.ndarray, rate_hz: float, term: str | None = None) -> np.ndarray:
        return np.asarray(np.sqrt(self.model_avar(taus_s, rate_hz, term)))


def _basis(term: str, taus: np.ndarray, rate_hz: float, tau_c: float) -> np.ndarray:
    if term == "white":
        return 1.0 / (taus * rate_hz)
    if term == "flicker":
        return np.full_like(taus, BIAS_INSTABILITY_FACTOR**2)
    if term == "rrw":
        return taus / 3.0
    if term == "gm":
        return gm_allan_variance(taus, 1.0, tau_c, 1.0 / rate_hz)
    raise ValueError(f"unknown noise term {term!r}; expected one of {', '.join(TERMS)}")


def _wls_at(terms: tuple[str, ...], tau_c: float, taus: np.ndarray, avar: np.ndarray, edf: np.ndarray,
            rate_hz: float) -> tuple[np.ndarray, float]:
    a = np.stack([_basis(t, taus, rate_hz, tau_c) for t in terms], axis=1)
    model = avar.copy()
    x = np.zeros(len(terms))
    for _ in range(3):  # weights from the model: the variance of an AVAR estimate is ≈ 2 AVAR² / edf
        w = edf / (2.0 * model**2)
        x = nnls_small(a, avar, w)
        model = np.maximum(a @ x, 1e-300 + 1e-12 * float(np.max(avar)))
    chi2 = float(np.sum(edf / 2.0 * (avar / model - 1.0) ** 2))
    return x, chi2


def fit_terms(curve: AllanCurve, terms: tuple[str, ...] = ("white", "flicker", "rrw"),
              tau_c_range_s: tuple[float, float] | None = None) -> TermFit:
    """Weighted least-squares fit of a sum of noise terms to ``curve``'s Allan variance (weights from
    each point's equivalent degrees of freedom). With a "gm" term the correlation time is searched on a
    log grid and refined by golden section; the other coefficients are linear."""
    for t in terms:
        _basis(t, curve.taus_s[:1], curve.rate_hz, 1.0)
    taus, avar, edf = curve.taus_s, curve.adev**2, np.maximum(curve.edf, 1.0)

    def solve(tau_c: float) -> tuple[np.ndarray, float]:
        return _wls_at(terms, tau_c, taus, avar, edf, curve.rate_hz)

    tau_c = 1.0
    resolved = False
    if "gm" in terms:
        if tau_c_range_s is None:
            tau_c_range_s = (2.0 * float(taus[0]), 4.0 * float(taus[-1]))
        grid = np.linspace(math.log(tau_c_range_s[0]), math.log(tau_c_range_s[1]), 121)
        chi = np.array([solve(math.exp(g))[1] for g in grid])
        j = int(np.argmin(chi))
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
        gr = (math.sqrt(5.0) - 1.0) / 2.0
        c, d = b - gr * (b - a), a + gr * (b - a)
        fc, fd = solve(math.exp(c))[1], solve(math.exp(d))[1]
        for _ in range(40):
            if fc < fd:
                b, d, fd = d, c, fc
                c = b - gr * (b - a)
                fc = solve(math.exp(c))[1]
            else:
                a, c, fc = c, d, fd
                d = a + gr * (b - a)
                fd = solve(math.exp(d))[1]
        best = 0.5 * (a + b) if min(fc, fd) <= chi[j] else float(grid[j])
        tau_c = math.exp(best)
        x, chi2 = solve(tau_c)
        resolved = bool(x[terms.index("gm")] > 0) and j not in (0, grid.size - 1)
    else:
        x, chi2 = solve(tau_c)
    v = dict(zip(terms, x))
    gm_sigma = math.sqrt(v.get("gm", 0.0))
    return TermFit(terms, math.sqrt(v.get("white", 0.0)), math.sqrt(v.get("flicker", 0.0)),
                   math.sqrt(v.get("rrw", 0.0)), gm_sigma, tau_c if gm_sigma > 0 else 0.0, resolved, chi2)


def simulate_terms(fit: TermFit, n: int, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """A series of ``n`` samples with the fitted noise. The flicker floor, which has no cheap exact
    generator, is stood in for by a Gauss–Markov process with the same Allan variance at the
    floor's τ (its flat part is where the floor is read, τ ≈ 1.89 τ_c)."""
    dt = 1.0 / rate_hz
    x = rng.normal(0.0, fit.white_sigma, n) if fit.white_sigma > 0 else np.zeros(n)
    if fit.rrw > 0:
        x = x + np.cumsum(rng.normal(0.0, fit.rrw * math.sqrt(dt), n))
    if fit.gm_sigma > 0:
        x = x + gauss_markov(rng, n, dt, fit.gm_sigma, fit.gm_tau_s)
    if fit.bias_instability > 0:
        # pick τ_c so the floor's τ is inside the record; AVAR of a GM peaks at 0.3798 σ² near τ = 1.89 τ_c
        tau_c = min(100.0 * dt, n * dt / 20.0)
        sigma = BIAS_INSTABILITY_FACTOR * fit.bias_instability / math.sqrt(0.3798)
        x = x + gauss_markov(rng, n, dt, sigma, tau_c)
    return x


@dataclass(frozen=True)
class Interval:
    value: float
    lo: float
    hi: float

    def as_dict(self) -> dict[str, float]:
        return {"value": self.value, "lo": self.lo, "hi": self.hi}

    @property
    def resolved(self) -> bool:
        """A strictly positive lower bound: the term is really there."""
        return self.value > 0 and self.lo > 0


@dataclass(frozen=True)
class TermEstimate:
    """:class:`TermFit` with bootstrap confidence intervals of each coefficient."""

    fit: TermFit
    white_sigma: Interval
    bias_instability: Interval
    rrw: Interval
    gm_sigma: Interval
    gm_tau_s: Interval
    bootstrap_runs: int


def bootstrap_terms(curve: AllanCurve, fit: TermFit, rng: np.random.Generator, runs: int = 30,
                    confidence: float = DEFAULT_CONFIDENCE) -> TermEstimate:
    """Parametric bootstrap: simulate ``runs`` series of the fitted model with the recording's length
    and rate, fit each the same way, and take log-normal intervals from the spread. The correlations
    between Allan points, which a least-squares covariance would ignore, are all in the spread."""
    if runs < 3:
        raise ValueError(f"bootstrap needs at least 3 runs, got {runs}")
    n, rate = curve.n_samples, curve.rate_hz
    z = _normal_quantile(0.5 + confidence / 2.0)
    names = ("white_sigma", "bias_instability", "rrw", "gm_sigma", "gm_tau_s")
    draws: dict[str, list[float]] = {k: [] for k in names}
    for _ in range(runs):
        c = allan_deviation(simulate_terms(fit, n, rate, rng), rate, curve.taus_s, curve.confidence, curve.edf)
        f = fit_terms(c, fit.terms)
        for k in names:
            draws[k].append(getattr(f, k))

    def interval(value: float, samples: list[float]) -> Interval:
        s = np.asarray(samples)
        pos = s[s > 0]
        if value <= 0 or pos.size < 0.9 * s.size:
            # the bootstrap often finds no such term: only an upper bound is meaningful
            return Interval(value, 0.0, float(max(value, np.quantile(s, 0.5 + confidence / 2.0))))
        spread = float(np.std(np.log(pos), ddof=1))
        return Interval(value, value * math.exp(-z * spread), value * math.exp(z * spread))

    iv = {k: interval(getattr(fit, k), draws[k]) for k in names}
    return TermEstimate(fit, iv["white_sigma"], iv["bias_instability"], iv["rrw"], iv["gm_sigma"],
                        iv["gm_tau_s"], runs)


@dataclass(frozen=True)
class AutocorrelationFit:
    """Gauss–Markov σ and τ_c from the sample autocovariance (lags ≥ 1, where white noise is absent)."""

    sigma: float
    tau_s: float
    max_lag_s: float


def autocorrelation_gm(x: Sequence[float] | np.ndarray, rate_hz: float,
                       max_lag_s: float | None = None) -> AutocorrelationFit:
    """Fit R(k) = σ² e^(-k/(f τ_c)) - c to the sample autocovariance at lags 1 … max_lag (default a
    tenth of the record). White noise only enters lag 0, so it drops out; the constant c absorbs the
    bias of removing the sample mean (about 2σ²τ_c/T for a record of length T). Linear in (σ², c) for
    each τ_c, which is searched on a log grid. The cross-check of the Allan fit (the paper identified
    its sensors "from Allan variance and the autocorrelation function")."""
    data = np.asarray(x, dtype=float).ravel()
    n = data.size
    if n < 64:
        raise ValueError(f"autocorrelation needs at least 64 samples, got {n}")
    d = data - float(np.mean(data))
    nfft = 1 << math.ceil(math.log2(2 * n))
    spec = np.fft.rfft(d, nfft)
    acov = np.fft.irfft(spec * np.conj(spec), nfft)[:n] / np.arange(n, 0, -1)  # unbiased lag sums
    max_lag = int(min(n // 4, max(4, round((max_lag_s if max_lag_s else n / rate_hz / 10.0) * rate_hz))))
    k = np.arange(1, max_lag + 1, dtype=float)
    r = acov[1 : max_lag + 1]
    w = (n - k) / n  # fewer products at long lags
    best = (math.inf, 0.0, 1.0)
    for tau in np.logspace(math.log10(2.0 / rate_hz), math.log10(10.0 * max_lag / rate_hz), 200):
        basis = np.stack([np.exp(-k / (rate_hz * tau)), -np.ones_like(k)], axis=1)
        coef = nnls_small(basis, r, w)
        resid = r - basis @ coef
        cost = float(np.sum(w * resid * resid))
        if cost < best[0]:
            best = (cost, float(coef[0]), float(tau))
    return AutocorrelationFit(math.sqrt(max(best[1], 0.0)), best[2], max_lag / rate_hz)


def white_sigma_from_curve(curve: AllanCurve) -> Interval:
    """σ per sample of a white-noise series from its first Allan point (for white noise AVAR(τ₀) = σ²)."""
    return Interval(float(curve.adev[0]), float(curve.adev_lo[0]), float(curve.adev_hi[0]))


def _normal_quantile(p: float) -> float:
    """Standard normal quantile."""
    return NormalDist().inv_cdf(p)
