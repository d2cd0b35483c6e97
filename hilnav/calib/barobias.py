"""How the baro wanders against GPS, as a flight shows it: the structure function of GPS − baro.

The vertical channel takes the baro as the truth plus white noise plus a first-order Gauss–Markov
bias (σ_b, τ_b); GPS holds the bias down while it is valid, and in an outage the altitude's error
against GPS grows as the two can wander apart. What a consumer board's baro does against its GPS over
minutes (the airflow of the props, the temperature of the board, the receiver's own slow error) is
that kind of error, and the difference d = GPS − baro over airborne, GPS-valid flight measures it.

Its structure function at lag τ, S(τ) = ½·E[(d(t+τ) − d(t))²], is modelled as white noise of variance
w² plus a wander that rises linearly (slope σ_b²/τ_b) and saturates at σ_b²: S(τ) = w² + σ_b²·τ/(τ + τ_b),
the shape the flights show (a single Gauss–Markov process, 1 − e^(−τ/τ_b), saturates too early for the
slow part of the wander). The estimator's 1σ takes it as a consider term after the last GPS fix
(NavConfig ``outage_alt_wander_m``/``_tau_s``). d is sampled on a 1 s grid
interpolated between the fixes (only where fixes lie at most MAX_FIX_GAP_S apart and the vehicle is
airborne); the pairs at each lag of LAGS_S are pooled over the runs; for each τ_b of a log-spaced grid,
w² and σ_b² follow by non-negative least squares (each lag weighted by its pair count over S²), and
the τ_b of the smallest weighted residual is kept. A flight too short to show the rise (fewer than
MIN_S seconds of such flight) gives no figure.

The estimate is the wander of the difference, the GPS's share included: that is what the altitude
error against GPS in an outage is made of, so it is what an honest 1σ needs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hilnav.calib.biaswalk import nnls_small, runs_of

#: lags of the structure function (s)
LAGS_S: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 80.0)
#: candidate time constants (s), log-spaced
TAU_GRID_S: tuple[float, ...] = tuple(float(x) for x in np.geomspace(2.0, 1200.0, 31))
#: grid step of d (s)
STEP_S = 1.0
#: d is interpolated only between fixes at most this far apart (s)
MAX_FIX_GAP_S = 1.5
#: fewest seconds of usable flight for a figure
MIN_S = 120.0
#: fewest pairs a lag must rest on
MIN_PAIRS = 20


@dataclass
class BaroBias:
    """The fit: σ_b and τ_b (None when the log does not show them), the white part, the points."""

    sigma_m: float | None
    tau_s: float | None
    white_m: float
    seconds: float  # usable flight
    lags_s: list[float] = field(default_factory=list)
    structure_m: list[float] = field(default_factory=list)  # √S at each lag
    pairs: list[float] = field(default_factory=list)  # the pairs behind each lag
    notes: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, object]:
        return dict(vars(self))


def difference_runs(gps_t_s: np.ndarray, gps_alt_m: np.ndarray, baro_t_s: np.ndarray, baro_alt_m: np.ndarray,
                    airborne_at: Callable[[np.ndarray], np.ndarray] | None = None) -> list[np.ndarray]:
    """GPS − baro on a STEP_S grid, cut into runs where it is defined (fixes close, airborne)."""
    if gps_t_s.size < 2 or baro_t_s.size < 2:
        return []
    t = np.arange(max(gps_t_s[0], baro_t_s[0]), min(gps_t_s[-1], baro_t_s[-1]), STEP_S)
    if t.size < 2:
        return []
    j = np.clip(np.searchsorted(gps_t_s, t), 1, gps_t_s.size - 1)
    ok = (gps_t_s[j] - gps_t_s[j - 1]) <= MAX_FIX_GAP_S
    d = np.interp(t, gps_t_s, gps_alt_m) - np.interp(t, baro_t_s, baro_alt_m)
    ok &= np.isfinite(d)
    if airborne_at is not None:
        ok &= airborne_at(t)
    return runs_of(d, ok)


def structure_function(runs: list[np.ndarray], lags_s: tuple[float, ...] = LAGS_S) -> tuple[np.ndarray, ...]:
    """(lags_s, S, pairs) pooled over the runs, the lags with at least MIN_PAIRS pairs."""
    lags, values, pairs = [], [], []
    for lag in lags_s:
        k = round(lag / STEP_S)
        ss = 0.0
        n = 0
        for x in runs:
            if x.size > k:
                diff = x[k:] - x[:-k]
                ss += float(np.dot(diff, diff))
                n += diff.size
        if n >= MIN_PAIRS:
            lags.append(lag)
            values.append(0.5 * ss / n)
            pairs.append(n)
    return np.array(lags), np.array(values), np.array(pairs, dtype=float)


def fit_structure(lags_s: np.ndarray, s_m2: np.ndarray, pairs: np.ndarray) -> tuple[float, float, float]:
    """(w, σ_b, τ_b) of S(τ) = w² + σ_b²·τ/(τ + τ_b) (module docstring)."""
    w = pairs / np.maximum(s_m2, 1e-12) ** 2
    best = (math.inf, 0.0, 0.0, TAU_GRID_S[0])
    for tau in TAU_GRID_S:
        a = np.stack([np.ones_like(lags_s), lags_s / (lags_s + tau)], axis=1)
        x = nnls_small(a, s_m2, w)
        r = s_m2 - a @ x
        cost = float(np.sum(w * r * r))
        if cost < best[0]:
            best = (cost, float(x[0]), float(x[1]), tau)
    return math.sqrt(best[1]), math.sqrt(best[2]), best[3]


def fit_baro_bias(runs: list[np.ndarray]) -> BaroBias:
    seconds = float(sum(x.size for x in runs)) * STEP_S
    if seconds < MIN_S:
        return BaroBias(None, None, math.nan, seconds,
                        notes=[f"baro bias: {seconds:.0f} s of usable flight, need {MIN_S:.0f} s"])
    lags, s, pairs = structure_function(runs)
    if lags.size < 4:
        return BaroBias(None, None, math.nan, seconds, notes=["baro bias: too few lags (flight stretches too short)"])
    white, sigma, tau = fit_structure(lags, s, pairs)
    notes = []
    out_sigma: float | None = sigma
    out_tau: float | None = tau
    if sigma <= 0.0:
        notes.append("baro bias: GPS − baro shows no wander beyond its white noise")
        out_sigma = out_tau = None
    return BaroBias(out_sigma, out_tau, white, seconds, [float(x) for x in lags],
                    [float(math.sqrt(v)) for v in s], [float(x) for x in pairs], notes)


def pooled_baro_bias(fits: list[dict[str, object]]) -> BaroBias:
    """One fit over several logs' structure functions (their pairs pooled at each lag): the model of a
    vehicle, where each log alone is too short to separate σ_b from τ_b."""
    acc: dict[float, list[float]] = {}
    for f in fits:
        lags, rms, pairs = f.get("lags_s") or [], f.get("structure_m") or [], f.get("pairs") or []
        for lag, r, n in zip(lags, rms, pairs, strict=False):  # type: ignore[call-overload]
            e = acc.setdefault(float(lag), [0.0, 0.0])
            e[0] += float(n) * float(r) ** 2
            e[1] += float(n)
    lags_s = np.array(sorted(acc))
    if lags_s.size < 4:
        return BaroBias(None, None, math.nan, 0.0, notes=["baro bias: no log shows it"])
    pairs = np.array([acc[x][1] for x in lags_s])
    s = np.array([acc[x][0] for x in lags_s]) / pairs
    white, sigma, tau = fit_structure(lags_s, s, pairs)
    return BaroBias(sigma if sigma > 0 else None, tau if sigma > 0 else None, white, 0.0, lags_s.tolist(),
                    np.sqrt(s).tolist(), pairs.tolist())


__all__ = ["LAGS_S", "BaroBias", "difference_runs", "fit_baro_bias", "fit_structure", "pooled_baro_bias",
           "structure_function"]
