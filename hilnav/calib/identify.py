"""Noise identification from a static recording: ``identify_static(samples) -> NoiseReport``.

From IMU, baro and GPS samples taken while the vehicle stands still (the service's own recording, or a
capture from the drivers or the simulator) this measures, with confidence intervals:

* each accelerometer and gyro axis, and the specific force along gravity (the vertical channel's
  input): Allan deviation and its read-outs (white noise, bias instability, rate random walk);
* the baro altitude: white noise per sample and the σ and correlation time of its Gauss–Markov bias
  (SPEC §3), from a white + Gauss–Markov fit to the Allan variance with bootstrap intervals;
* the GPS altitude and vertical velocity: white noise per fix (for white noise AVAR(τ₀) = σ², and the
  first Allan point is blind to the receiver's slow wander).

The result maps onto the ``[nav]`` noise keys (:class:`~hilnav.nav.noise.NoiseModel`). Keys that a
static recording cannot measure are kept from a base model and listed as such: the accelerometer's
turn-on bias σ (one recording is one draw of a random constant), a bias random walk or a baro bias
the curve does not resolve.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilnav.calib.allan import (
    DEFAULT_CONFIDENCE,
    AllanCurve,
    AutocorrelationFit,
    Interval,
    Readout,
    TermEstimate,
    allan_deviation,
    autocorrelation_gm,
    bias_instability_readout,
    bootstrap_terms,
    fit_terms,
    rate_random_walk_readout,
    white_noise_readout,
    white_sigma_from_curve,
)
from hilnav.configload import dumps_toml
from hilnav.nav.noise import NOISE_KEYS, NoiseModel
from hilnav.samples import BaroSample, GpsFix, ImuSample

#: shortest recordings that give a usable estimate (the Allan deviation needs many averaging windows)
MIN_IMU_S = 30.0
MIN_BARO_S = 60.0
MIN_GPS_FIXES = 20
#: sample intervals longer than this many times the median are counted as gaps (2.5: the MS5611's
#: interleaved temperature conversion makes every few baro intervals twice as long by design)
GAP_FACTOR = 2.5


@dataclass(frozen=True, eq=False)
class AxisReport:
    """One sensor axis: its Allan curve and read-outs (units of the rate: m/s² or rad/s)."""

    name: str
    curve: AllanCurve
    white: Readout
    bias_instability: Readout
    rate_random_walk: Readout
    mean: float

    def as_json(self) -> dict[str, Any]:
        return {
            "mean": self.mean,
            "white": self.white.as_dict(),
            "bias_instability": self.bias_instability.as_dict(),
            "rate_random_walk": self.rate_random_walk.as_dict(),
            "curve": _curve_json(self.curve),
        }


@dataclass(frozen=True)
class Timing:
    """The sampling of one sensor stream."""

    n_samples: int
    rate_hz: float
    duration_s: float
    gaps: int


@dataclass(frozen=True, eq=False)
class ImuReport:
    timing: Timing
    accel: tuple[AxisReport, AxisReport, AxisReport]
    gyro: tuple[AxisReport, AxisReport, AxisReport]
    #: specific force projected on the mean specific-force direction (up for a vehicle at rest)
    vertical: AxisReport
    #: white + flicker + rate-random-walk fit of ``vertical`` with bootstrap intervals: the noise model
    vertical_fit: TermEstimate
    #: unit vector of the mean specific force in the body frame, and its magnitude (≈ local g)
    up_body: tuple[float, float, float]
    specific_force_mps2: float


@dataclass(frozen=True, eq=False)
class BaroReport:
    timing: Timing
    curve: AllanCurve
    estimate: TermEstimate
    #: the cross-check: Gauss–Markov σ and τ_c from the autocorrelation function
    autocorrelation: AutocorrelationFit


@dataclass(frozen=True, eq=False)
class GpsReport:
    timing: Timing
    alt_curve: AllanCurve
    alt_noise_m: Interval
    vz_curve: AllanCurve | None
    vz_noise_mps: Interval | None


@dataclass(frozen=True, eq=False)
class NoiseReport:
    """Everything :func:`identify_static` measured, and the noise model it implies."""

    noise: NoiseModel
    #: NoiseModel keys measured from the recording, and keys kept from the base model
    identified: tuple[str, ...]
    kept: tuple[str, ...]
    notes: tuple[str, ...]
    confidence: float
    imu: ImuReport | None
    baro: BaroReport | None
    gps: GpsReport | None

    def nav_toml(self) -> str:
        """The ``[nav]`` noise section, ready to paste into (or include as) the service's config."""
        head = [
            "# noise model identified by 'hilnav calibrate' from a static recording",
            "# measured: " + (", ".join(self.identified) or "nothing"),
            "# kept from the base model (not measurable here): " + (", ".join(self.kept) or "none"),
        ]
        rates = [f"{name} {rep.timing.rate_hz:.6g} Hz" for name, rep in
                 (("IMU", self.imu), ("baro", self.baro), ("GPS", self.gps)) if rep is not None]
        if rates:
            head.append("# measured rates: " + ", ".join(rates) + " (baro_noise_m is per sample at the baro rate:"
                        " design the gains at that rate)")
        return "\n".join(head) + "\n" + dumps_toml({"nav": self.noise.nav_table()})

    def summary(self) -> str:
        return _summary(self)

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "noise": self.noise.nav_table(),
            "identified": list(self.identified),
            "kept": list(self.kept),
            "notes": list(self.notes),
            "confidence": self.confidence,
        }
        if self.imu is not None:
            imu = self.imu
            out["imu"] = {
                "timing": dataclasses.asdict(imu.timing),
                "up_body": list(imu.up_body),
                "specific_force_mps2": imu.specific_force_mps2,
                "vertical": imu.vertical.as_json(),
                "vertical_fit": _estimate_json(imu.vertical_fit),
                "accel": {a.name: a.as_json() for a in imu.accel},
                "gyro": {g.name: g.as_json() for g in imu.gyro},
            }
        if self.baro is not None:
            e = self.baro.estimate
            out["baro"] = {
                "timing": dataclasses.asdict(self.baro.timing),
                "white_sigma_m": e.white_sigma.as_dict(),
                "bias_sigma_m": e.gm_sigma.as_dict(),
                "bias_tau_s": e.gm_tau_s.as_dict(),
                "bias_resolved": _gm_resolved(e),
                "autocorrelation": {"bias_sigma_m": self.baro.autocorrelation.sigma,
                                    "bias_tau_s": self.baro.autocorrelation.tau_s,
                                    "max_lag_s": self.baro.autocorrelation.max_lag_s},
                "bootstrap_runs": e.bootstrap_runs,
                "curve": _curve_json(self.baro.curve),
            }
        if self.gps is not None:
            g = self.gps
            out["gps"] = {
                "timing": dataclasses.asdict(g.timing),
                "alt_noise_m": g.alt_noise_m.as_dict(),
                "vz_noise_mps": g.vz_noise_mps.as_dict() if g.vz_noise_mps else None,
                "alt_curve": _curve_json(g.alt_curve),
                "vz_curve": _curve_json(g.vz_curve) if g.vz_curve is not None else None,
            }
        return out


def _gm_resolved(e: TermEstimate) -> bool:
    return e.fit.gm_resolved and e.gm_sigma.resolved


def _estimate_json(e: TermEstimate) -> dict[str, Any]:
    return {"terms": list(e.fit.terms), "white_sigma": e.white_sigma.as_dict(),
            "bias_instability": e.bias_instability.as_dict(), "rrw": e.rrw.as_dict(),
            "bootstrap_runs": e.bootstrap_runs}


def _curve_json(c: AllanCurve) -> dict[str, Any]:
    return {"taus_s": c.taus_s.tolist(), "adev": c.adev.tolist(), "lo": c.adev_lo.tolist(),
            "hi": c.adev_hi.tolist(), "edf": c.edf.tolist()}


# ---------------------------------------------------------------------------------------- sampling
def timing_of(t_s: np.ndarray, what: str) -> Timing:
    """The mean rate over the intervals that are not gaps (beyond GAP_FACTOR × the median interval).

    The Allan deviation treats the samples as equally spaced at that rate: a device with a regular
    pattern of intervals (the MS5611's temperature interleave) keeps its own mean rate.
    """
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        raise ValueError(f"{what}: need at least two samples, got {t.size}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError(f"{what}: sample times must increase strictly (found {int(np.sum(dt <= 0))} that do not)")
    med = float(np.median(dt))
    gap = dt > GAP_FACTOR * med
    mean_dt = float(np.mean(dt[~gap]))
    # 9 significant digits: the rate of a clean 100 Hz stream is 100, not 100.00000000009 (float times)
    rate_hz = float(f"{1.0 / mean_dt:.9g}")
    # the span the samples cover: n sample periods (a 1-minute capture at 10 Hz is 600 samples, 60 s)
    return Timing(int(t.size), rate_hz, float(t[-1] - t[0]) + mean_dt, int(np.sum(gap)))


def _axis(name: str, x: np.ndarray, rate_hz: float, units: str, confidence: float) -> AxisReport:
    curve = allan_deviation(x, rate_hz, confidence=confidence)
    return AxisReport(
        name, curve,
        white_noise_readout(curve, units + "·√s"),
        bias_instability_readout(curve, units),
        rate_random_walk_readout(curve, units + "/√s"),
        float(np.mean(x)),
    )


def _gap_note(timing: Timing, what: str) -> list[str]:
    if timing.gaps > 0.01 * timing.n_samples:
        return [f"{what}: {timing.gaps} gaps in {timing.n_samples} samples; the Allan deviation assumes "
                "uniform sampling, so read-outs at long τ are biased"]
    return []


# ---------------------------------------------------------------------------------------- per sensor
def identify_imu(t_s: np.ndarray, accel_mps2: np.ndarray, gyro_radps: np.ndarray,
                 rng: np.random.Generator | None = None, confidence: float = DEFAULT_CONFIDENCE,
                 bootstrap_runs: int = 30) -> ImuReport:
    """Allan analysis of a static IMU recording; ``accel_mps2`` and ``gyro_radps`` are (n, 3) body FRD."""
    timing = timing_of(t_s, "IMU")
    if timing.duration_s < MIN_IMU_S:
        raise ValueError(
            f"IMU: {timing.duration_s:.1f} s of data; noise identification needs at least {MIN_IMU_S:.0f} s "
            "of a static recording (a few minutes give the bias instability)"
        )
    acc = np.asarray(accel_mps2, dtype=float)
    gyr = np.asarray(gyro_radps, dtype=float)
    if acc.shape != (timing.n_samples, 3) or gyr.shape != (timing.n_samples, 3):
        raise ValueError(f"IMU: expected accel and gyro of shape ({timing.n_samples}, 3), got {acc.shape}, {gyr.shape}")
    mean_f = acc.mean(axis=0)
    g = float(np.linalg.norm(mean_f))
    if g < 1.0:
        raise ValueError(f"IMU: mean specific force {g:.3f} m/s² is far from g; is the accelerometer scaled to m/s²?")
    # at rest the specific force is the reaction to gravity and points up (a level FRD board reads
    # az = -g): its mean direction is the body's "up"
    up = mean_f / g
    rate = timing.rate_hz
    accel = tuple(_axis(f"accel_{a}", acc[:, i], rate, "m/s²", confidence) for i, a in enumerate("xyz"))
    gyro = tuple(_axis(f"gyro_{a}", gyr[:, i], rate, "rad/s", confidence) for i, a in enumerate("xyz"))
    # the vertical channel's input: the component of f along the vertical (sign irrelevant to noise)
    vertical = _axis("accel_vertical", acc @ up, rate, "m/s²", confidence)
    fit = fit_terms(vertical.curve, ("white", "flicker", "rrw"))
    est = bootstrap_terms(vertical.curve, fit, rng if rng is not None else np.random.default_rng(0),
                          bootstrap_runs, confidence)
    return ImuReport(timing, accel, gyro, vertical, est,  # type: ignore[arg-type]
                     (float(up[0]), float(up[1]), float(up[2])), g)


def identify_baro(t_s: np.ndarray, alt_m: np.ndarray, rng: np.random.Generator | None = None,
                  confidence: float = DEFAULT_CONFIDENCE, bootstrap_runs: int = 30) -> BaroReport:
    """White + Gauss–Markov identification of a static baro altitude series (SPEC §3)."""
    timing = timing_of(t_s, "baro")
    if timing.duration_s < MIN_BARO_S:
        raise ValueError(
            f"baro: {timing.duration_s:.1f} s of data; identification needs at least {MIN_BARO_S:.0f} s "
            "(the bias correlation time needs a recording many times longer than itself)"
        )
    x = np.asarray(alt_m, dtype=float)
    curve = allan_deviation(x - float(np.mean(x)), timing.rate_hz, confidence=confidence)
    fit = fit_terms(curve, ("white", "gm"))
    est = bootstrap_terms(curve, fit, rng if rng is not None else np.random.default_rng(0),
                          bootstrap_runs, confidence)
    return BaroReport(timing, curve, est, autocorrelation_gm(x, timing.rate_hz))


def identify_gps(t_s: np.ndarray, alt_m: np.ndarray, vz_down_mps: np.ndarray | None = None,
                 confidence: float = DEFAULT_CONFIDENCE) -> GpsReport:
    """White noise per fix of the GPS altitude and (if given) vertical velocity of a static receiver."""
    timing = timing_of(t_s, "GPS")
    if timing.n_samples < MIN_GPS_FIXES:
        raise ValueError(f"GPS: {timing.n_samples} valid fixes; identification needs at least {MIN_GPS_FIXES}")
    alt = np.asarray(alt_m, dtype=float)
    alt_curve = allan_deviation(alt - float(np.mean(alt)), timing.rate_hz, confidence=confidence)
    vz_curve = None
    vz_noise = None
    if vz_down_mps is not None:
        vz = np.asarray(vz_down_mps, dtype=float)
        if np.all(np.isfinite(vz)):
            vz_curve = allan_deviation(vz - float(np.mean(vz)), timing.rate_hz, confidence=confidence)
            vz_noise = white_sigma_from_curve(vz_curve)
    return GpsReport(timing, alt_curve, white_sigma_from_curve(alt_curve), vz_curve, vz_noise)


# ---------------------------------------------------------------------------------------- the whole
def _arrays(samples: Iterable[object]) -> tuple[dict[str, list[list[float]]], int]:
    """Split a sample stream by type (first device of each type only) into columns."""
    cols: dict[str, list[list[float]]] = {"imu": [], "baro": [], "gps": []}
    devices: dict[str, str] = {}
    other = 0
    for s in samples:
        if isinstance(s, ImuSample):
            if devices.setdefault("imu", s.device_id) == s.device_id:
                cols["imu"].append([s.t_s, s.ax_mps2, s.ay_mps2, s.az_mps2, s.gx_radps, s.gy_radps, s.gz_radps])
        elif isinstance(s, BaroSample):
            if devices.setdefault("baro", s.device_id) == s.device_id:
                cols["baro"].append([s.t_s, s.alt_m])
        elif isinstance(s, GpsFix):
            if s.valid and devices.setdefault("gps", s.device_id) == s.device_id:
                cols["gps"].append([s.t_s, s.alt_msl_m, s.vz_down_mps])
        else:
            other += 1
    return cols, other


def _clean_rows(rows: list[list[float]], required: int, what: str, notes: list[str]) -> np.ndarray:
    """The rows whose first ``required`` columns are finite and whose time (column 0) increases
    strictly; what is dropped is counted in a note, never fatal (an NMEA receiver gives GGA and RMC
    of one epoch as two fixes of the same time)."""
    a = np.asarray(rows, dtype=float)
    finite = np.all(np.isfinite(a[:, :required]), axis=1)
    a_f = a[finite]
    t = a_f[:, 0]
    increasing = np.ones(t.size, dtype=bool)
    if t.size > 1:
        increasing[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    out = a_f[increasing]
    bad_values, bad_times = int(np.sum(~finite)), int(np.sum(~increasing))
    if bad_values or bad_times:
        notes.append(f"{what}: dropped {bad_values} samples with non-finite values and {bad_times} with a "
                     "repeated or out-of-order time")
    return out


def identify_static(samples: Iterable[object], base: NoiseModel | None = None,
                    rng: np.random.Generator | None = None, confidence: float = DEFAULT_CONFIDENCE,
                    bootstrap_runs: int = 30) -> NoiseReport:
    """Identify the noise model from a static recording (a sequence of ImuSample / BaroSample / GpsFix;
    other items, e.g. NavSolutions of a recording, are ignored). ``base`` supplies the keys that
    cannot be measured (NavConfig defaults when None); ``rng`` seeds the bootstraps.

    A stream too short (or otherwise unusable) is noted and its keys kept; ValueError only when no
    stream at all can be identified, with every stream's reason."""
    base = base if base is not None else NoiseModel()
    cols, _other = _arrays(samples)
    if not any(cols.values()):
        raise ValueError(
            "no IMU, baro or valid GPS samples in the recording: record a few minutes with the vehicle "
            "standing still (hilnav run --record DIR) or capture them with 'hilnav calibrate --sim'"
        )
    values: dict[str, float] = {}
    notes: list[str] = []
    failures: list[str] = []
    imu = baro = gps = None
    if cols["imu"]:
        a = _clean_rows(cols["imu"], 7, "IMU", notes)
        try:
            imu = identify_imu(a[:, 0], a[:, 1:4], a[:, 4:7], rng, confidence, bootstrap_runs)
        except ValueError as exc:
            failures.append(str(exc))
            notes.append(f"{exc}: accelerometer keys kept")
    else:
        notes.append("no IMU samples: accelerometer keys kept")
    if imu is not None:
        notes += _gap_note(imu.timing, "IMU")
        v = imu.vertical
        vf = imu.vertical_fit
        values["accel_rate_hz"] = imu.timing.rate_hz
        values["accel_noise_mps2"] = vf.white_sigma.value
        if vf.rrw.resolved:
            values["accel_bias_rw_mps2_sqrt_s"] = vf.rrw.value
        else:
            notes.append(
                "accelerometer bias random walk not resolved (the Allan curve does not rise): "
                f"K < {vf.rrw.hi:.3g} m/s²/√s; accel_bias_rw_mps2_sqrt_s kept; a longer recording resolves it"
            )
        notes.append(
            "accel_bias_sigma_mps2 (the turn-on bias) is one draw of a random constant in one recording: "
            f"kept; the in-run bias instability is {v.bias_instability.value:.3g} m/s²"
            + ("" if v.bias_instability.resolved else " (upper bound)")
        )
    if cols["baro"]:
        b = _clean_rows(cols["baro"], 2, "baro", notes)
        try:
            baro = identify_baro(b[:, 0], b[:, 1], rng, confidence, bootstrap_runs)
        except ValueError as exc:
            failures.append(str(exc))
            notes.append(f"{exc}: baro keys kept")
    else:
        notes.append("no baro samples: baro keys kept")
    if baro is not None:
        notes += _gap_note(baro.timing, "baro")
        e = baro.estimate
        values["baro_noise_m"] = e.white_sigma.value
        if _gm_resolved(e):
            values["baro_bias_sigma_m"] = e.gm_sigma.value
            values["baro_bias_tau_s"] = e.gm_tau_s.value
        else:
            notes.append(
                "baro Gauss–Markov bias not resolved by the Allan curve (record longer than several "
                "correlation times): baro_bias_sigma_m and baro_bias_tau_s kept"
            )
    if cols["gps"]:
        g = _clean_rows(cols["gps"], 2, "GPS", notes)
        vz = g[:, 2] if np.all(np.isfinite(g[:, 2])) else None
        try:
            gps = identify_gps(g[:, 0], g[:, 1], vz, confidence)
        except ValueError as exc:
            failures.append(str(exc))
            notes.append(f"{exc}: GPS keys kept")
    else:
        notes.append("no valid GPS fixes: GPS keys kept")
    if gps is not None:
        notes += _gap_note(gps.timing, "GPS")
        values["gps_alt_noise_m"] = gps.alt_noise_m.value
        if gps.vz_noise_mps is not None:
            values["gps_vel_noise_mps"] = gps.vz_noise_mps.value
        else:
            notes.append("the receiver gives no vertical velocity (NMEA): gps_vel_noise_mps kept")
    if imu is None and baro is None and gps is None:
        raise ValueError("nothing could be identified: " + "; ".join(failures))
    noise = dataclasses.replace(base, **values)
    identified = tuple(k for k in NOISE_KEYS if k in values)
    kept = tuple(k for k in NOISE_KEYS if k not in values)
    return NoiseReport(noise, identified, kept, tuple(notes), confidence, imu, baro, gps)


# ---------------------------------------------------------------------------------------- summary
def _ci(r: Readout | Interval, scale: float = 1.0, fmt: str = ".4g") -> str:
    if isinstance(r, Readout) and not r.resolved:
        return f"< {r.hi * scale:{fmt}} (not resolved)"
    return f"{r.value * scale:{fmt}} [{r.lo * scale:{fmt}}, {r.hi * scale:{fmt}}]"


_DEG = 180.0 / math.pi


def _summary(rep: NoiseReport) -> str:
    pct = f"{100 * rep.confidence:.0f} %"
    lines = [f"Noise identification (intervals: {pct} confidence)"]
    if rep.imu is not None:
        imu = rep.imu
        t = imu.timing
        lines.append(f"IMU: {t.n_samples} samples, {t.duration_s:.0f} s at {t.rate_hz:.4g} Hz, {t.gaps} gaps; "
                     f"|f| = {imu.specific_force_mps2:.5g} m/s²")
        lines.append("  axis            white (VRW m/s/√s | ARW deg/√h)     bias instability (m/s² | deg/h)"
                     "      rate random walk (m/s²/√s | deg/h/√h)")
        for ax in (*imu.accel, imu.vertical):
            lines.append(f"  {ax.name:15s} {_ci(ax.white):34s} {_ci(ax.bias_instability):34s} "
                         f"{_ci(ax.rate_random_walk)}")
        vf = imu.vertical_fit
        lines.append(
            f"  vertical model fit (white + flicker + rate random walk, {vf.bootstrap_runs} bootstrap runs): "
            f"white {_ci(vf.white_sigma)} m/s² per sample, K {_ci(vf.rrw)} m/s²/√s"
        )
        for ax in imu.gyro:
            lines.append(f"  {ax.name:15s} {_ci(ax.white, _DEG * 60.0):34s} "
                         f"{_ci(ax.bias_instability, _DEG * 3600.0):34s} "
                         f"{_ci(ax.rate_random_walk, _DEG * 3600.0 * 60.0)}")
    if rep.baro is not None:
        e = rep.baro.estimate
        t = rep.baro.timing
        lines.append(f"baro: {t.n_samples} samples, {t.duration_s:.0f} s at {t.rate_hz:.4g} Hz, {t.gaps} gaps")
        lines.append(f"  white noise per sample {_ci(e.white_sigma)} m")
        state = "" if _gm_resolved(e) else " (not resolved)"
        lines.append(f"  Gauss–Markov bias σ {_ci(e.gm_sigma)} m, τ {_ci(e.gm_tau_s, fmt='.4g')} s{state} "
                     f"({e.bootstrap_runs} bootstrap runs)")
        ac = rep.baro.autocorrelation
        lines.append(f"  cross-check, autocorrelation (lags to {ac.max_lag_s:.0f} s): bias σ {ac.sigma:.4g} m, "
                     f"τ {ac.tau_s:.4g} s")
    if rep.gps is not None:
        g = rep.gps
        t = g.timing
        lines.append(f"GPS: {t.n_samples} fixes, {t.duration_s:.0f} s at {t.rate_hz:.4g} Hz")
        lines.append(f"  altitude noise per fix {_ci(g.alt_noise_m)} m")
        if g.vz_noise_mps is not None:
            lines.append(f"  vertical velocity noise per fix {_ci(g.vz_noise_mps)} m/s")
    lines.append("noise model ([nav]):")
    for k in NOISE_KEYS:
        tag = "measured" if k in rep.identified else "kept"
        lines.append(f"  {k} = {getattr(rep.noise, k):.6g}   ({tag})")
    for n in rep.notes:
        lines.append(f"note: {n}")
    return "\n".join(lines)


__all__ = [
    "AxisReport",
    "BaroReport",
    "GpsReport",
    "ImuReport",
    "NoiseModel",
    "NoiseReport",
    "identify_baro",
    "identify_gps",
    "identify_imu",
    "identify_static",
]
