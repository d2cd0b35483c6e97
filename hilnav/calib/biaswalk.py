"""The in-flight random walk of the vertical accelerometer bias, identified from a flight log.

What the vertical channel integrates is the specific force minus gravity; whatever in it is not the
vehicle's acceleration is the accelerometer error the filter's ``ab`` state carries. GPS shows the
vehicle's acceleration: over a block of τ₀ seconds its mean is (v(t + τ₀) − v(t)) / τ₀, v the receiver's
vertical velocity. So the residual

    r_k = mean over block k of (|f| − g)  −  (v_up(t_k + τ₀) − v_up(t_k)) / τ₀

is the mean accelerometer error over the block, plus the GPS velocity noise's share. |f| stands for the
vertical specific force: at the tilts of a multirotor's hover or cruise the two differ by
a_h² / 2g (0.05 m/s² at 1 m/s² of horizontal acceleration), which moves with the manoeuvres as a bias
does, and so belongs in the error the filter must follow. A constant offset (the bias itself, gravity's
error at the log's latitude, a scale error times g) drops out of what follows.

The Allan variance of r over cluster times τ = m·τ₀, pooled over every stretch of consecutive usable
blocks (airborne, GPS valid, IMU present), is fitted by non-negative least squares with three terms
(IEEE Std 952-1997 Annex C; the velocity-derivative term follows from r's construction):

    AVAR(τ) = N²/τ            white specific-force noise (vibration), N in m/s/√s
            + 3 σ_v² / τ²     the GPS velocity noise of σ_v at the block edges, differenced
            + K² τ / 3        the bias's random walk, K in m/s²/√s  (``accel_bias_rw_mps2_sqrt_s``)

each point weighted by its estimate's variance, 2·AVAR²/n (n its independent cluster pairs), the weights
iterated from the model. K is what the filter's bias state and the gain design need: with the corpus's
boards it is 10²–10³ times the in-run stability of a still chip, because vibration rectification and
the thrust-dependent sag of the frame move the error with the flight.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hilnav.atmosphere import G0_MPS2
from hilnav.nav.attitude import Tilt
from hilnav.samples import ImuSample

#: block length of the residual series (s): long enough that the GPS velocity difference is quiet
BLOCK_S = 1.0
#: cluster times of the Allan variance (in blocks)
CLUSTERS: tuple[int, ...] = (2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)
#: fewest cluster pairs a point must rest on to enter the fit
MIN_PAIRS = 8
#: a block is usable only with at least this share of the IMU samples its length should hold
MIN_IMU_SHARE = 0.5
#: a GPS velocity is interpolated only between fixes at most this far apart (s)
MAX_FIX_GAP_S = 1.5
#: a block whose residual lies this many robust σ from the median is an outlier (a GPS glitch, a shock)
OUTLIER_SIGMA = 8.0
#: fewest usable blocks (s of flight) for a figure at all
MIN_BLOCKS = 60


@dataclass
class BiasWalk:
    """The fit: K (None when the log does not show it), the other two terms, and the Allan points."""

    rw_mps2_sqrt_s: float | None
    white_mps_sqrt_s: float
    gps_vel_mps: float
    blocks: int  # usable blocks (s of flight at BLOCK_S)
    taus_s: list[float] = field(default_factory=list)
    adev_mps2: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, object]:
        return dict(vars(self))


def nnls_small(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted non-negative least squares for a handful of columns, by trying every active set."""
    k = a.shape[1]
    best, best_cost = np.zeros(k), float(np.sum(w * b * b))
    for mask in range(1, 2**k):
        cols = [c for c in range(k) if mask >> c & 1]
        sub = a[:, cols]
        ata = sub.T @ (w[:, None] * sub)
        try:
            x = np.linalg.solve(ata, sub.T @ (w * b))
        except np.linalg.LinAlgError:
            continue
        if np.any(x < 0):
            continue
        r = b - sub @ x
        cost = float(np.sum(w * r * r))
        if cost < best_cost:
            best_cost = cost
            best = np.zeros(k)
            best[cols] = x
    return best


def vertical_specific_force(imu: Sequence[ImuSample], tilt_tau_s: float, tilt_gate_mps2: float,
                            turn_gate_radps: float, max_dt_s: float = 0.2) -> np.ndarray:
    """The upward specific force −f_D of each IMU sample through the estimator's own tilt filter
    (hilnav.nav.attitude.Tilt, levelled on the first sample; gyro bias not removed, as an in-flight
    alignment has none), so that the residual is the error the vertical channel really integrates."""
    out = np.empty(len(imu))
    if not imu:
        return out
    tilt = Tilt(tilt_tau_s, tilt_gate_mps2, turn_gate_radps=turn_gate_radps)
    s0 = imu[0]
    with contextlib.suppress(ValueError):  # a dead first sample: start level
        tilt.level(s0.ax_mps2, s0.ay_mps2, s0.az_mps2)
    t_prev = s0.t_s
    step = tilt.step
    for k, s in enumerate(imu):
        dt = min(max(s.t_s - t_prev, 0.0), max_dt_s)
        t_prev = s.t_s
        out[k] = -step(s.ax_mps2, s.ay_mps2, s.az_mps2, s.gx_radps, s.gy_radps, s.gz_radps, dt)
    return out


def residual_blocks(imu_t_s: np.ndarray, f_mps2: np.ndarray, gps_t_s: np.ndarray, gps_vz_up_mps: np.ndarray,
                    airborne_at: Callable[[np.ndarray], np.ndarray] | None = None,
                    imu_rate_hz: float = math.nan, g_mps2: float = G0_MPS2) -> list[np.ndarray]:
    """The residual r_k (module docstring) in runs of consecutive usable blocks; ``airborne_at(t)`` says
    which block starts ``t`` are in flight (None: every block)."""
    ok = np.isfinite(gps_t_s) & np.isfinite(gps_vz_up_mps)
    gt, gv = gps_t_s[ok], gps_vz_up_mps[ok]
    if gt.size < 2 or imu_t_s.size < 2:
        return []
    edges = np.arange(gt[0], gt[-1], BLOCK_S)
    if edges.size < 2:
        return []
    # the GPS velocity at the edges, only where the fixes around the edge are close
    j = np.clip(np.searchsorted(gt, edges), 1, gt.size - 1)
    close = (gt[j] - gt[j - 1]) <= MAX_FIX_GAP_S
    v_edge = np.interp(edges, gt, gv)
    # the IMU means over the blocks, from a cumulative sum
    c = np.concatenate(([0.0], np.cumsum(f_mps2 - g_mps2)))
    idx = np.searchsorted(imu_t_s, edges)
    count = np.diff(idx)
    mean_f = (c[idx[1:]] - c[idx[:-1]]) / np.maximum(count, 1)
    rate = imu_rate_hz if math.isfinite(imu_rate_hz) and imu_rate_hz > 0 else count.max() / BLOCK_S
    usable = (count >= MIN_IMU_SHARE * rate * BLOCK_S) & close[1:] & close[:-1]
    if airborne_at is not None:
        usable &= airborne_at(edges[:-1])
    r = mean_f - np.diff(v_edge) / BLOCK_S
    # a GPS velocity glitch or a shock is no bias: blocks far outside the bulk break the run
    if np.any(usable):
        centre = float(np.median(r[usable]))
        spread = 1.4826 * float(np.median(np.abs(r[usable] - centre)))
        usable &= np.abs(r - centre) <= OUTLIER_SIGMA * max(spread, 1e-3)
    return runs_of(r, usable)


def runs_of(values: np.ndarray, usable: np.ndarray) -> list[np.ndarray]:
    """The stretches of ``values`` where ``usable`` holds without a break, in order."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], usable.astype(np.int8), [0]))))
    return [values[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True)]


def pooled_avar(runs: list[np.ndarray], clusters: tuple[int, ...] = CLUSTERS) -> tuple[np.ndarray, np.ndarray,
                                                                                           np.ndarray]:
    """Overlapping Allan variance at each cluster size, pooled over the runs: (taus_s, avar, pairs), where
    pairs counts the non-overlapping cluster pairs (≈ the independent ones) behind each point."""
    taus, avars, pairs = [], [], []
    for m in clusters:
        ss = 0.0
        n = 0
        indep = 0.0
        for x in runs:
            if x.size < 2 * m + 1:
                continue
            c = np.concatenate(([0.0], np.cumsum(x)))
            means = (c[m:] - c[:-m]) / m  # every cluster mean (overlapping)
            d = means[m:] - means[:-m]
            ss += float(np.dot(d, d))
            n += d.size
            indep += x.size / m - 1.0
        if n and indep >= MIN_PAIRS:
            taus.append(m * BLOCK_S)
            avars.append(0.5 * ss / n)
            pairs.append(indep)
    return np.array(taus), np.array(avars), np.array(pairs)


def fit_avar(taus_s: np.ndarray, avar: np.ndarray, pairs: np.ndarray) -> tuple[float, float, float]:
    """(N, σ_v, K) of AVAR(τ) = N²/τ + 3σ_v²/τ² + K²τ/3, by non-negative least squares weighted by each
    point's variance, which is ≈ 2·AVAR²/pairs (iterated from the model, as the data's own is noisy)."""
    a = np.stack([1.0 / taus_s, 3.0 / taus_s**2, taus_s / 3.0], axis=1)
    model = avar.copy()
    x = np.zeros(3)
    for _ in range(4):
        w = pairs / (2.0 * model**2)
        x = nnls_small(a, avar, w)
        model = np.maximum(a @ x, 1e-12 * float(np.max(avar)))
    return math.sqrt(x[0]), math.sqrt(x[1]), math.sqrt(x[2])


def fit_bias_walk(runs: list[np.ndarray]) -> BiasWalk:
    """K, N and σ_v of the module docstring's model, fitted to the pooled Allan variance."""
    blocks = int(sum(x.size for x in runs))
    if blocks < MIN_BLOCKS:
        return BiasWalk(None, math.nan, math.nan, blocks,
                        notes=[f"accelerometer bias walk: {blocks} s of usable flight, need {MIN_BLOCKS} s"])
    taus, avar, pairs = pooled_avar(runs)
    if taus.size < 3:
        return BiasWalk(None, math.nan, math.nan, blocks,
                        notes=["accelerometer bias walk: too few Allan points (flight stretches too short)"])
    n_white, sv, k = fit_avar(taus, avar, pairs)
    notes = []
    rw: float | None = k
    if k <= 0:
        notes.append("accelerometer bias walk: the Allan variance shows no rising part (no walk resolved)")
        rw = None
    return BiasWalk(rw, n_white, sv, blocks, [float(t) for t in taus],
                    [float(math.sqrt(v)) for v in avar], notes)


__all__ = ["BLOCK_S", "BiasWalk", "fit_avar", "fit_bias_walk", "nnls_small", "pooled_avar", "residual_blocks",
           "runs_of", "vertical_specific_force"]
