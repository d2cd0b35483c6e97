"""The noise model identified from a flight log itself (``--noise auto`` of replay and evaluate), and
from the service's alignment period.

What a log shows of each sensor, and how it is read here:

* **accelerometer**: the specific-force magnitude |f| (≈ the vertical specific force at the small
  tilts of a hover or cruise) high-passed by subtracting its centred 1 s moving average. Its robust
  standard deviation (1.4826 × MAD, so that a few shocks do not dominate) is the per-sample σ at the
  log's IMU rate, at rest (before take-off, the vehicle still) and in flight (the baro ≥ 1.5 m above
  its take-off level). The in-flight figure is the one navigation needs (vibration: 0.3–9 m/s² on
  this hardware class against ~0.02 m/s² at rest), and is the one used.
* **baro**: the residual against a smooth fit, a centred local quadratic over ``BARO_FIT_N`` samples
  (a Savitzky–Golay smoother); for white noise the residual's variance is σ²(1 − w₀), w₀ the fit's
  weight on its own centre sample, so σ = robust std / √(1 − w₀).
* **GPS altitude**: the receiver's vertical accuracy (``alt_std_m``) where the log carries it (median);
  otherwise from GPS − baro over the GPS-valid stretches: the same smooth-fit residual of that
  difference gives the fast part, the baro's share removed. A consumer receiver's altitude error is
  strongly correlated (it wanders by metres over minutes), which a filter that takes each fix as
  independent does not know; the fix-to-fix σ is therefore inflated by the correlation's effective
  sample count, √(1 + 2 Σ ρ_k), the lag-k autocorrelations of (GPS − baro) summed until they first
  fall below zero (capped at ``GPS_CORR_MAX_S``).
* **GPS vertical velocity**: the same smooth-fit residual of the receiver's VZ series.

Gains are then designed from the identified model with the existing design code
(:func:`hilnav.nav.design.design_gains`), at the log's own baro rate; each mode's outage set
follows from them by its Dmax rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilnav.calib.barobias import BaroBias, difference_runs, fit_baro_bias
from hilnav.calib.biaswalk import BiasWalk, fit_bias_walk, residual_blocks, vertical_specific_force
from hilnav.logdata import LogData, median_rate_hz
from hilnav.nav.config import NavConfig
from hilnav.nav.design import design_gains
from hilnav.nav.noise import NOISE_KEYS, NoiseModel
from hilnav.samples import BaroSample, GpsFix, ImuSample

#: samples of the baro's smooth fit (≈ 1 s at 10 Hz)
BARO_FIT_N = 11
#: the airborne test of the in-flight stretch (as hilnav evaluate's windows)
AIRBORNE_M = 1.5
#: the high-pass of the specific force (centred moving average removed)
ACCEL_HP_S = 1.0
#: the longest correlation of GPS − baro that inflates the GPS noise (s)
GPS_CORR_MAX_S = 30.0
#: bounds on what identification may set (a log that shows less or more is clipped, and it says so)
BOUNDS: dict[str, tuple[float, float]] = {
    "accel_noise_mps2": (0.01, 20.0),
    "baro_noise_m": (0.02, 5.0),
    "gps_alt_noise_m": (0.1, 20.0),
    "gps_vel_noise_mps": (0.02, 5.0),
    "accel_bias_rw_mps2_sqrt_s": (1e-5, 0.1),
    "outage_alt_wander_m": (0.05, 20.0),
    "outage_alt_wander_tau_s": (2.0, 3600.0),
    "outage_vrw_mps_sqrt_s": (0.0, 5.0),
}
MIN_SAMPLES = 50
#: the at-rest stretch ends this long before the baro shows the vehicle airborne
TAKEOFF_MARGIN_S = 5.0


def robust_std(x: np.ndarray) -> float:
    """1.4826 × the median absolute deviation: σ for Gaussian samples, unmoved by a few outliers."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 3:
        return math.nan
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over n samples (shrinking at the ends)."""
    n = max(1, int(n))
    c = np.concatenate(([0.0], np.cumsum(x)))
    i = np.arange(x.size)
    lo = np.clip(i - n // 2, 0, x.size)
    hi = np.clip(i - n // 2 + n, 0, x.size)
    return np.asarray((c[hi] - c[lo]) / (hi - lo))


def smooth_fit_residual(x: np.ndarray, n: int = BARO_FIT_N) -> tuple[np.ndarray, float]:
    """Residual of x against a centred local quadratic over n samples (n odd, interior samples only),
    and the fit's weight w₀ on the centre sample (white noise of σ leaves a residual of σ √(1 − w₀))."""
    n = n if n % 2 else n + 1
    half = n // 2
    k = np.arange(-half, half + 1, dtype=float)
    a = np.vander(k, 3)  # quadratic
    w = np.linalg.pinv(a)[-1]  # the constant term's weights: the fit at the centre
    if x.size < n:
        return np.zeros(0), float(w[half])
    fit = np.convolve(x, w[::-1], mode="valid")
    return x[half:x.size - half] - fit, float(w[half])


def white_sigma(x: np.ndarray, n: int = BARO_FIT_N) -> float:
    res, w0 = smooth_fit_residual(np.asarray(x, dtype=float), n)
    return robust_std(res) / math.sqrt(1.0 - w0) if res.size >= MIN_SAMPLES else math.nan


def correlation_factor(x: np.ndarray, rate_hz: float, max_s: float = GPS_CORR_MAX_S) -> float:
    """√(1 + 2 Σ ρ_k) of a series, the lag-k autocorrelations summed while positive (up to max_s)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)] - np.mean(x[np.isfinite(x)]) if np.any(np.isfinite(x)) else np.zeros(0)
    if x.size < MIN_SAMPLES or not np.any(x):
        return 1.0
    var = float(np.dot(x, x)) / x.size
    kmax = int(min(x.size // 2, max(1, max_s * rate_hz)))
    total = 0.0
    for k in range(1, kmax + 1):
        rho = float(np.dot(x[:-k], x[k:])) / (x.size * var)
        if rho <= 0:
            break
        total += rho
    return math.sqrt(1.0 + 2.0 * total)


@dataclass
class LogNoise:
    """What :func:`identify_log` found; None where the log does not show it."""

    imu_rate_hz: float
    baro_rate_hz: float
    gps_rate_hz: float
    accel_rest_mps2: float | None
    accel_flight_mps2: float | None
    baro_noise_m: float | None
    gps_alt_fix_m: float | None  # fix-to-fix σ of the GPS altitude (white part)
    gps_alt_corr: float  # the correlation inflation √(1 + 2 Σ ρ)
    gps_alt_noise_m: float | None  # what the filter is given: fix σ × inflation, or the receiver's accuracy
    gps_alt_source: str  # "receiver accuracy" | "residual against the baro" | "not identified"
    gps_vel_noise_mps: float | None
    #: the in-flight random walk of the vertical accelerometer bias (hilnav.calib.biaswalk), None when
    #: the log's GPS-valid flight is too short to show it; its Allan fit beside it
    accel_bias_rw_mps2_sqrt_s: float | None = None
    accel_bias_walk: dict[str, Any] = field(default_factory=dict)
    #: how GPS − baro wanders in flight (hilnav.calib.barobias), None when not shown
    alt_wander_m: float | None = None
    alt_wander_tau_s: float | None = None
    baro_bias: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        return dict(vars(self))


def _arrays(samples: Sequence[object]) -> dict[str, np.ndarray]:
    imu = [s for s in samples if type(s) is ImuSample]
    baro = [s for s in samples if type(s) is BaroSample and math.isfinite(s.alt_m)]
    fixes = [s for s in samples if type(s) is GpsFix and s.valid]
    return {
        "it": np.array([s.t_s for s in imu], dtype=float),
        "f": np.array([math.sqrt(s.ax_mps2**2 + s.ay_mps2**2 + s.az_mps2**2) for s in imu], dtype=float),
        "w": np.array([math.sqrt(s.gx_radps**2 + s.gy_radps**2 + s.gz_radps**2) for s in imu], dtype=float),
        "bt": np.array([s.t_s for s in baro], dtype=float),
        "ba": np.array([s.alt_m for s in baro], dtype=float),
        "gt": np.array([s.t_s for s in fixes], dtype=float),
        "ga": np.array([s.alt_msl_m for s in fixes], dtype=float),
        "gv": np.array([s.vz_down_mps for s in fixes], dtype=float),
        "gs": np.array([s.alt_std_m for s in fixes], dtype=float),
    }


def clip_identified(name: str, value: float | None, notes: list[str]) -> float | None:
    """``value`` within BOUNDS[name] (a note says when it was moved), None when it is not a number."""
    if value is None or not math.isfinite(value):
        return None
    lo, hi = BOUNDS[name]
    if not lo <= value <= hi:
        notes.append(f"{name}: identified {value:.4g}, clipped to [{lo:g}, {hi:g}]")
    return min(max(value, lo), hi)


def identify_log(samples: Sequence[object], nav: NavConfig | None = None) -> LogNoise:
    """The noise of a log's sensors (module docstring), with ``nav``'s stillness and tilt settings (default
    NavConfig's). Never raises on a log's content: what cannot be identified is None, and a note says why."""
    nav = nav or NavConfig()
    still_gyro_radps = nav.still_gyro_radps
    a = _arrays(samples)
    notes: list[str] = []
    imu_rate = median_rate_hz(a["it"].tolist())
    baro_rate = median_rate_hz(a["bt"].tolist())
    gps_rate = median_rate_hz(a["gt"].tolist())
    level = float(np.median(a["ba"][a["bt"] < a["bt"][0] + 5.0])) if a["bt"].size else math.nan
    # accelerometer: at rest before take-off and in flight
    rest = flight = None
    if a["it"].size >= MIN_SAMPLES and math.isfinite(imu_rate):
        hp = a["f"] - moving_average(a["f"], round(ACCEL_HP_S * imu_rate))
        baro_at = (np.interp(a["it"], a["bt"], a["ba"], left=np.nan, right=np.nan)
                   if a["bt"].size >= 2 else np.full(a["it"].shape, np.nan))
        up = baro_at >= level + AIRBORNE_M
        takeoff = a["it"][np.argmax(up)] if np.any(up) else math.inf
        # at rest: still, and clear of the spin-up and lift-off before the baro shows the climb
        still = (a["it"] < takeoff - TAKEOFF_MARGIN_S) & (a["w"] < still_gyro_radps)
        if np.sum(still) >= MIN_SAMPLES:
            rest = robust_std(hp[still])
        if np.sum(up) >= MIN_SAMPLES:
            flight = robust_std(hp[up])
        else:
            notes.append("no airborne stretch: the in-flight accelerometer noise is not identified (the config's kept)")
    accel = flight if flight is not None else rest
    # baro
    baro = white_sigma(a["ba"]) if a["ba"].size else math.nan
    # GPS altitude
    gps_fix = None
    corr = 1.0
    gps_alt = None
    source = "not identified"
    acc = a["gs"][np.isfinite(a["gs"]) & (a["gs"] > 0)]
    if acc.size >= MIN_SAMPLES // 5:
        gps_alt = float(np.median(acc))
        source = "receiver accuracy"
    elif a["gt"].size >= MIN_SAMPLES and a["bt"].size >= 2:
        d = a["ga"] - np.interp(a["gt"], a["bt"], a["ba"], left=np.nan, right=np.nan)
        d = d[np.isfinite(d)]
        raw = white_sigma(d, 11)
        if math.isfinite(raw) and math.isfinite(baro):
            # the baro interpolated at the fix times carries its own noise: remove its share
            gps_fix = math.sqrt(max(raw**2 - baro**2, (0.25 * raw) ** 2))
            corr = correlation_factor(d, gps_rate if math.isfinite(gps_rate) else 5.0)
            gps_alt = gps_fix * corr
            source = "residual against the baro"
    vel = white_sigma(a["gv"][np.isfinite(a["gv"])], 11) if a["gv"].size else math.nan
    walk = _bias_walk(samples, a, level, imu_rate, nav)
    notes.extend(walk.notes)
    rw = clip_identified("accel_bias_rw_mps2_sqrt_s", walk.rw_mps2_sqrt_s, notes)
    bb = _baro_bias(a, level)
    notes.extend(bb.notes)
    return LogNoise(
        imu_rate_hz=imu_rate, baro_rate_hz=baro_rate, gps_rate_hz=gps_rate,
        accel_rest_mps2=rest, accel_flight_mps2=flight,
        baro_noise_m=clip_identified("baro_noise_m", baro, notes),
        gps_alt_fix_m=gps_fix, gps_alt_corr=corr,
        gps_alt_noise_m=clip_identified("gps_alt_noise_m", gps_alt, notes), gps_alt_source=source,
        gps_vel_noise_mps=clip_identified("gps_vel_noise_mps", vel, notes),
        accel_bias_rw_mps2_sqrt_s=rw, accel_bias_walk=walk.as_json(),
        alt_wander_m=clip_identified("outage_alt_wander_m", bb.sigma_m, notes),
        alt_wander_tau_s=clip_identified("outage_alt_wander_tau_s", bb.tau_s, notes), baro_bias=bb.as_json(),
        notes=notes + ([] if accel is not None else ["accelerometer noise not identified"]),
    )


def _bias_walk(samples: Sequence[object], a: dict[str, np.ndarray], level_m: float, imu_rate_hz: float,
               nav: NavConfig) -> BiasWalk:
    """The accelerometer bias walk over the log's airborne, GPS-valid flight (hilnav.calib.biaswalk)."""
    if a["it"].size < MIN_SAMPLES or a["gt"].size < MIN_SAMPLES or a["bt"].size < 2:
        return BiasWalk(None, math.nan, math.nan, 0, notes=["accelerometer bias walk: no IMU, GPS or baro"])
    imu = [s for s in samples if type(s) is ImuSample]
    f_up = vertical_specific_force(imu, nav.tilt_tau_s, nav.tilt_gate_mps2, nav.tilt_turn_gate_radps)

    def airborne_at(t: np.ndarray) -> np.ndarray:
        return np.asarray(np.interp(t, a["bt"], a["ba"], left=np.nan, right=np.nan) >= level_m + AIRBORNE_M)

    runs = residual_blocks(a["it"], f_up, a["gt"], -a["gv"], airborne_at, imu_rate_hz)
    return fit_bias_walk(runs)


def _baro_bias(a: dict[str, np.ndarray], level_m: float) -> BaroBias:
    """The baro's bias against GPS over the log's airborne, GPS-valid flight (hilnav.calib.barobias)."""
    def airborne_at(t: np.ndarray) -> np.ndarray:
        return np.asarray(np.interp(t, a["bt"], a["ba"], left=np.nan, right=np.nan) >= level_m + AIRBORNE_M)

    return fit_baro_bias(difference_runs(a["gt"], a["ga"], a["bt"], a["ba"], airborne_at))


def apply_noise(nav: NavConfig, found: LogNoise) -> NavConfig:
    """``nav`` with the identified noise keys (those found; the rest kept) and its GPS-valid gains
    C1, C2, C3 designed from them (:func:`hilnav.nav.design.design_gains`); the outage (KF) set is
    left to the Dmax rule of whichever mode runs (c1_kf = c2_kf = 0), so one result serves every mode.
    Raises ValueError when the designed set is unstable for ``nav``'s mode (NavConfig's check)."""
    changes: dict[str, Any] = {}
    # the in-flight figure only: the at-rest noise (~0.02-0.2 m/s² here) is no model of the vibration the
    # filter has to weigh in flight (0.3-9 m/s² on the corpus), so without a flight stretch the config's stays
    accel = clip_identified("accel_noise_mps2", found.accel_flight_mps2, found.notes)
    if accel is not None and math.isfinite(found.imu_rate_hz) and 1.0 <= found.imu_rate_hz <= 10000.0:
        changes["accel_noise_mps2"] = accel
        changes["accel_rate_hz"] = found.imu_rate_hz
    if found.baro_noise_m is not None:
        changes["baro_noise_m"] = found.baro_noise_m
    if found.gps_alt_noise_m is not None:
        changes["gps_alt_noise_m"] = found.gps_alt_noise_m
    if found.gps_vel_noise_mps is not None:
        changes["gps_vel_noise_mps"] = found.gps_vel_noise_mps
    if math.isfinite(found.baro_rate_hz) and 1.0 <= found.baro_rate_hz <= 200.0:
        changes["baro_rate_hz"] = found.baro_rate_hz
    noise = NoiseModel(**{k: changes.get(k, getattr(nav, k)) for k in NOISE_KEYS})
    baro_rate = changes.get("baro_rate_hz", nav.baro_rate_hz)
    design = design_gains(noise, nav.dmax_m, baro_rate, b_per_m=nav.b_per_m, sinh_clamp_x=nav.sinh_clamp_x)
    g = design.gains
    return nav.with_(**changes, gain_source="manual", c1=g.c1, c2=g.c2, c3=g.c3, c1_kf=0.0, c2_kf=0.0)


def nav_from_log(log: LogData, nav: NavConfig,
                 modes: Sequence[str] = ()) -> tuple[dict[str, NavConfig | str], dict[str, Any]]:
    """The config of each mode (default: ``nav``'s own) to navigate ``log`` with under ``--noise auto``,
    or, for a mode whose designed gains are unstable, the reason; and what was identified."""
    found = identify_log(log.samples, nav)
    out: dict[str, NavConfig | str] = {}
    for m in modes or (nav.mode,):
        try:
            out[m] = apply_noise(nav.with_(mode=m), found)
        except ValueError as exc:
            out[m] = f"the gains designed from the identified noise are refused: {exc}"
    return out, found.as_json()


def nav_from_alignment(samples: Sequence[object], nav: NavConfig) -> tuple[NavConfig, LogNoise]:
    """The service's share of the identification: from the samples of its alignment period (the vehicle
    still), the baro and GPS noise and the sensor rates, and gains designed from them; the
    accelerometer noise stays the config's, since the at-rest noise (~0.02-0.2 m/s² here) is no model
    of the in-flight vibration the filter has to weigh (0.3-6 m/s² on the corpus). The result is
    ``nav`` itself, with a note, where the alignment shows too little or the design is refused.

    Wiring: the service calls this once, when its Estimator leaves the alignment phase, with the
    samples it fed during it, and hands the result to ``Estimator.reconfigure``."""
    found = identify_log(samples, nav)
    found.accel_flight_mps2 = None
    found.accel_rest_mps2 = None
    found.gps_alt_corr = 1.0 if found.gps_alt_fix_m is None else found.gps_alt_corr
    try:
        out = apply_noise(nav, found)
    except ValueError as exc:
        found.notes.append(f"gains designed from the alignment's noise refused ({exc}): the config's kept")
        return nav, found
    return out, found


__all__ = ["LogNoise", "apply_noise", "identify_log", "nav_from_alignment", "nav_from_log", "robust_std",
           "white_sigma"]
