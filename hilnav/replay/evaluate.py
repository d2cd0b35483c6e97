"""``hilnav evaluate``: the paper's experiment (GPS removed in windows, post-processing) on many logs.

For each log, windows of GPS outage are chosen (:func:`select_windows`, or given), every selected mode
navigates through each window with only that window's GPS removed, and its error against the removed
fixes is set beside two naive baselines and the autopilot's own estimate:

* **baro+offset** (:func:`baro_offset_alt`): the baro altitude plus the mean of (GPS altitude − baro
  altitude, baro interpolated to the fix times) over the ``PRE_S`` = 20 s before the window;
* **baro derivative** (:func:`baro_derivative_vz`): ``numpy.gradient`` of the baro altitude on its own
  time stamps, smoothed by a centred moving average of 1 s, up-positive, against the GPS vertical
  velocity (which the logs give down-positive). Both baselines are deliberately strong (the second is
  not even causal).

"Each window is a separate replay with only that window removed": the estimator is causal, so a replay
with only window W removed is identical, up to W's start, to the replay with GPS everywhere. One pass
per mode with all GPS therefore serves every window: at each window's start the estimator is copied
and the copy runs on through the window without its fixes (and 1 s past it, so that the last removed
fix lies inside its output). The result is bit for bit that of a separate replay, at a fraction of
the cost.

What ``--noise auto`` learns of a log (:func:`hilnav.calib.fromlog.nav_from_log`) it learns *causally*,
from the samples before the log's first window only (:func:`log_before`): no window is judged with a
model that has seen its own GPS or anything after it, as in the service, which knows only the past.

The summary ratios are geometric means over all windows of (the mode's rms ÷ the baseline's rms).
``within_1sigma`` is, per mode, the fraction of the removed fixes whose error lies within ±1σ at that
instant (altitude, and vertical velocity where the fix has one): 0.68 for an honest Gaussian 1σ. The
fix is itself noisy, so the σ is that of the difference: the estimator's own 1σ and the fix's (the
receiver's accuracy, or the config's GPS noise, as the filter takes it) in quadrature.
"""

from __future__ import annotations

import bisect
import copy
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from hilnav.configload import to_mapping
from hilnav.errstats import clean_json
from hilnav.logdata import LogData, Sample, median_rate_hz
from hilnav.nav import Estimator, NavConfig
from hilnav.nav.config import MODES
from hilnav.replay.run import error_table, mode_config
from hilnav.samples import BaroSample, GpsFix

#: the stretch before a window where GPS must be healthy and over which the baro+offset baseline is learnt
PRE_S = 20.0
#: airborne: the baro at least this far above its level at take-off
AIRBORNE_M = 1.5
#: GPS delivers at least this fraction of its median rate inside the window and in the PRE_S before it
GPS_RATE_FRACTION = 0.8
#: a GPS glitch: GPS altitude minus baro altitude changes by this much or more between consecutive fixes
GLITCH_M = 3.0
#: the take-off level of the baro: its median over this long from the first baro sample
TAKEOFF_LEVEL_S = 5.0
#: the estimator copy runs this far past the window's end (the last removed fix lies inside its output)
TAIL_S = 1.0
#: candidate window starts are tried on this grid
START_STEP_S = 0.5
#: centred moving average of the baro-derivative baseline (s)
SMOOTH_S = 1.0

NoiseSource = Literal["auto", "config"]


class OutagePlan(Protocol):
    """An outage protocol run in every window: where its outages go and how it tabulates them. The study
    gives one (hilnav.study.experiment.PROTOCOL, the paper's experiment); replay never imports the study."""

    @property
    def outages_s(self) -> tuple[float, ...]: ...
    @property
    def gap_s(self) -> float: ...
    @property
    def init_s(self) -> float: ...

    def span_s(self) -> float:
        """Length of the protocol's span (s)."""
        ...

    def windows_from(self, start_s: float) -> tuple[tuple[float, float], ...]:
        """The outage windows of a span that starts at ``start_s``."""
        ...

    def plan(self, log: LogData, t_from_s: float | None, t_to_s: float | None,
             outage_at_s: float | None) -> tuple[tuple[tuple[float, float], ...], list[str]]:
        """The outage windows (s from the log start) in ``log`` and notes on how they were placed."""
        ...

    def init_note(self, init_s: float) -> str:
        """What the initialisation regime before the first outage was."""
        ...

    def table3(self, modes: dict[str, Any], refused: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
        """The protocol's table from per-mode error statistics (``{"outage": ..., "windows": [...]}``)."""
        ...


@dataclass(frozen=True)
class EvalSettings:
    nav: NavConfig = field(default_factory=NavConfig)
    modes: tuple[str, ...] = MODES
    outage_s: float = 25.0
    max_windows: int = 4
    # explicit windows (seconds from the log start); None = chosen by select_windows
    windows: tuple[tuple[float, float], ...] | None = None
    noise: NoiseSource = "auto"
    #: an outage protocol in every window (the paper's experiment, hilnav.study.experiment.PROTOCOL, for
    #: ``--preset paper-experiment``): each window is the protocol's span, GPS removed in its outages (11 s
    #: and 25 s, 10 s apart), the Table 3 figures per window and over all of them; None = plain windows
    protocol: OutagePlan | None = None
    #: with paper_experiment: the first outage's start (s from each log's start) instead of automatic
    outage_at_s: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.outage_s) and 1.0 <= self.outage_s <= 600.0):
            raise ValueError(f"outage_s must be within [1, 600] s, got {self.outage_s!r}")
        if not 1 <= self.max_windows <= 100:
            raise ValueError(f"max_windows must be within [1, 100], got {self.max_windows!r}")
        if not self.modes:
            raise ValueError("give at least one mode")
        for m in self.modes:
            if m not in MODES:
                raise ValueError(f"unknown mode {m!r}: choose from {', '.join(MODES)} or all")
        for a, b in self.windows or ():
            if not (math.isfinite(a) and math.isfinite(b) and b > a >= 0):
                raise ValueError(f"window {a}:{b}: need 0 <= START < END (seconds from the log start)")
        if self.noise not in ("auto", "config"):
            raise ValueError(f"noise must be 'auto' or 'config', got {self.noise!r}")
        if self.outage_at_s is not None and not self.paper_experiment:
            raise ValueError("outage_at_s places the paper-experiment protocol's outages: it needs paper_experiment")
        if self.paper_experiment and self.windows is not None:
            raise ValueError("the paper-experiment protocol places its own outages (11 s, 10 s gap, 25 s): "
                             "give their start with outage_at_s (--outage-at), not windows")

    @property
    def paper_experiment(self) -> bool:
        """The windows run an outage protocol (``protocol`` is set)."""
        return self.protocol is not None


# ------------------------------------------------------------------------------------------ inputs
@dataclass(frozen=True)
class Streams:
    """The log's baro and valid GPS fixes as arrays (absolute sample times)."""

    baro_t_s: np.ndarray
    baro_alt_m: np.ndarray
    gps_t_s: np.ndarray
    gps_alt_m: np.ndarray
    gps_vz_down_mps: np.ndarray
    #: the receiver's own 1σ of each fix (NaN where it gives none)
    gps_alt_std_m: np.ndarray
    gps_vz_std_mps: np.ndarray

    @classmethod
    def of(cls, samples: Sequence[Sample]) -> Streams:
        baro = [s for s in samples if type(s) is BaroSample and math.isfinite(s.alt_m)]
        fixes = [s for s in samples if type(s) is GpsFix and s.valid and math.isfinite(s.alt_msl_m)]
        bt = np.array([s.t_s for s in baro], dtype=float)
        ba = np.array([s.alt_m for s in baro], dtype=float)
        order = np.argsort(bt, kind="stable")
        gt = np.array([f.t_s for f in fixes], dtype=float)
        gorder = np.argsort(gt, kind="stable")
        return cls(
            bt[order], ba[order], gt[gorder],
            np.array([f.alt_msl_m for f in fixes], dtype=float)[gorder],
            np.array([f.vz_down_mps for f in fixes], dtype=float)[gorder],
            np.array([f.alt_std_m for f in fixes], dtype=float)[gorder],
            np.array([f.vz_std_mps for f in fixes], dtype=float)[gorder],
        )

    def reference_std(self, win: slice, cfg: NavConfig) -> tuple[np.ndarray, np.ndarray]:
        """The 1σ of the fixes in ``win`` as ``cfg``'s filter models them (the receiver's accuracy where it
        gives one and the config takes it, floored; the config's noise otherwise)."""
        alt_own, vz_own = self.gps_alt_std_m[win], self.gps_vz_std_mps[win]
        alt = np.full(alt_own.shape, cfg.gps_alt_noise_m)
        vz = np.full(vz_own.shape, max(cfg.gps_vel_noise_mps, cfg.gps_vel_noise_floor_mps))
        if cfg.use_receiver_accuracy:
            alt = np.where(np.isfinite(alt_own), np.maximum(alt_own, cfg.gps_alt_noise_floor_m), alt)
            vz = np.where(np.isfinite(vz_own) & (vz_own > vz), vz_own, vz)
        return alt, vz

    def baro_at(self, t_s: np.ndarray) -> np.ndarray:
        if self.baro_t_s.size == 0:
            return np.full(np.shape(t_s), np.nan)
        return np.interp(t_s, self.baro_t_s, self.baro_alt_m, left=np.nan, right=np.nan)

    def fixes_in(self, a: float, b: float) -> slice:
        """The fixes with a <= t < b."""
        return slice(int(np.searchsorted(self.gps_t_s, a, "left")), int(np.searchsorted(self.gps_t_s, b, "left")))


# ------------------------------------------------------------------------------------------ baselines
def baro_offset_alt(st: Streams, a: float, b: float, pre_s: float = PRE_S) -> np.ndarray:
    """The baro+offset baseline at the fixes of [a, b): baro + mean(GPS − baro) over [a − pre_s, a)."""
    pre = st.fixes_in(a - pre_s, a)
    d = st.gps_alt_m[pre] - st.baro_at(st.gps_t_s[pre])
    d = d[np.isfinite(d)]
    win = st.fixes_in(a, b)
    if d.size == 0:
        return np.full(st.gps_t_s[win].shape, np.nan)
    return st.baro_at(st.gps_t_s[win]) + float(np.mean(d))


def smoothed_baro_vz_up(st: Streams, smooth_s: float = SMOOTH_S) -> np.ndarray:
    """d(baro)/dt by numpy.gradient on the baro's own times, then a centred moving average over
    ``smooth_s`` (each sample: the mean of the derivatives within ±smooth_s/2 of it), up-positive."""
    t, h = st.baro_t_s, st.baro_alt_m
    if t.size < 2:
        return np.full(t.shape, np.nan)
    d = np.gradient(h, t)
    c = np.concatenate(([0.0], np.cumsum(d)))
    half = 0.5 * smooth_s + 1e-6  # |t_j - t_i| <= smooth_s / 2, whatever the rounding of the stamps
    lo = np.searchsorted(t, t - half, "left")
    hi = np.searchsorted(t, t + half, "right")
    return np.asarray((c[hi] - c[lo]) / (hi - lo))


def baro_derivative_vz_down(st: Streams, t_s: np.ndarray, vz_up: np.ndarray | None = None) -> np.ndarray:
    """The baro-derivative baseline at ``t_s``, down-positive (to compare with the GPS's VZ)."""
    v = smoothed_baro_vz_up(st) if vz_up is None else vz_up
    if st.baro_t_s.size < 2:
        return np.full(np.shape(t_s), np.nan)
    return -np.interp(t_s, st.baro_t_s, v, left=np.nan, right=np.nan)


def rms(err: np.ndarray) -> float | None:
    e = np.asarray(err, dtype=float)
    if e.size == 0 or not np.all(np.isfinite(e)):
        return None
    return float(np.sqrt(np.mean(e * e)))


# ------------------------------------------------------------------------------------------ windows
def takeoff_level_m(st: Streams) -> float:
    """The baro's level at take-off: its median over the first TAKEOFF_LEVEL_S of baro samples."""
    if st.baro_t_s.size == 0:
        return math.nan
    sel = st.baro_t_s < st.baro_t_s[0] + TAKEOFF_LEVEL_S
    return float(np.median(st.baro_alt_m[sel]))


def window_ok(st: Streams, a: float, b: float, level_m: float, gps_rate_hz: float,
              pre_s: float = PRE_S) -> bool:
    """Whether [a, b) qualifies (module :func:`select_windows`)."""
    bsel = (st.baro_t_s >= a) & (st.baro_t_s < b)
    if not np.any(bsel) or not np.all(st.baro_alt_m[bsel] >= level_m + AIRBORNE_M):
        return False
    need = GPS_RATE_FRACTION * gps_rate_hz
    inside = st.fixes_in(a, b)
    before = st.fixes_in(a - pre_s, a)
    if inside.stop - inside.start < need * (b - a) or before.stop - before.start < need * pre_s:
        return False
    span = slice(before.start, inside.stop)
    d = st.gps_alt_m[span] - st.baro_at(st.gps_t_s[span])
    return bool(d.size >= 2 and np.all(np.isfinite(d)) and np.all(np.abs(np.diff(d)) < GLITCH_M))


def select_windows(st: Streams, outage_s: float = 25.0, max_windows: int = 4,
                   pre_s: float = PRE_S, not_before_s: float | None = None) -> list[tuple[float, float]]:
    """Non-overlapping windows of ``outage_s`` (absolute times) where the vehicle is airborne (baro ≥
    AIRBORNE_M above its take-off level throughout), GPS delivers ≥ GPS_RATE_FRACTION of its median
    rate inside the window and in the ``pre_s`` before it, and GPS − baro changes by less than GLITCH_M
    between consecutive fixes over both; at most ``max_windows``, spread over the flight: the qualifying
    starts are split into ``max_windows`` equal stretches of time and each takes the start nearest to
    its middle that overlaps no window already taken. ``not_before_s``: only starts from then on, when
    any qualifies (the paper-experiment protocol's initialisation), else every qualifying start."""
    if st.gps_t_s.size < 2 or st.baro_t_s.size < 2:
        return []
    rate = median_rate_hz(st.gps_t_s.tolist())
    level = takeoff_level_m(st)
    if not (math.isfinite(rate) and math.isfinite(level)):
        return []
    lo = max(st.gps_t_s[0], st.baro_t_s[0]) + pre_s
    hi = min(st.gps_t_s[-1], st.baro_t_s[-1]) - outage_s
    if hi < lo:
        return []
    starts = np.arange(lo, hi + 1e-9, START_STEP_S)
    good = np.array([s for s in starts if window_ok(st, s, s + outage_s, level, rate, pre_s)])
    if good.size == 0:
        return []
    if not_before_s is not None and np.any(good >= not_before_s):
        good = good[good >= not_before_s]
    first, last = float(good[0]), float(good[-1])
    chosen: list[float] = []
    k = max_windows
    for i in range(k):
        mid = first + (last - first) * (i + 0.5) / k
        free = [s for s in good if all(abs(s - c) >= outage_s for c in chosen)]
        if not free:
            break
        chosen.append(float(min(free, key=lambda s: abs(s - mid))))
    return sorted((s, s + outage_s) for s in chosen)


# ------------------------------------------------------------------------------------------ the modes
@dataclass
class Trace:
    """One mode's output through one window (and TAIL_S past it), or why there is none."""

    t_s: np.ndarray
    alt_m: np.ndarray
    vz_down_mps: np.ndarray
    error: str | None = None
    #: the estimator's own 1σ of each row (NaN where it gave none)
    alt_std_m: np.ndarray | None = None
    vz_std_mps: np.ndarray | None = None

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.t_s.size == 0:
            nan = np.full(np.shape(t_s), np.nan)
            return nan, nan.copy()
        return (np.interp(t_s, self.t_s, self.alt_m, left=np.nan, right=np.nan),
                np.interp(t_s, self.t_s, self.vz_down_mps, left=np.nan, right=np.nan))

    def std_at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 1σ of altitude and vertical velocity at ``t_s`` (interpolated like :meth:`at`)."""
        if self.t_s.size == 0 or self.alt_std_m is None or self.vz_std_mps is None:
            nan = np.full(np.shape(t_s), np.nan)
            return nan, nan.copy()
        return (np.interp(t_s, self.t_s, self.alt_std_m, left=np.nan, right=np.nan),
                np.interp(t_s, self.t_s, self.vz_std_mps, left=np.nan, right=np.nan))


def _failed(msg: str) -> Trace:
    empty = np.zeros(0)
    return Trace(empty, empty.copy(), empty.copy(), msg)


def _outage_copy(est: Estimator, samples: Sequence[Sample], i: int, a: float, b: float,
                 gaps: Sequence[tuple[float, float]] | None = None) -> Trace:
    """Run a copy of ``est`` from sample i on, without the fixes of [a, b) (of the ``gaps`` inside it, when
    given: the paper-experiment protocol's two outages), until b + TAIL_S."""
    removed = ((a, b),) if gaps is None else tuple(gaps)
    fork = copy.deepcopy(est)
    rows: list[float] = []
    if fork.vc is not None:  # the state at the last IMU step before the window: a fix at its very start
        t_last, h_last, v_last = fork.raw_state()[:3]  # lies inside the output, not before it
        var_h, var_v = fork.vc.output_var()
        rows.extend((t_last, h_last, -v_last, var_h, var_v))
    end = b + TAIL_S
    update = fork.update
    n = len(samples)
    while i < n:
        s = samples[i]
        i += 1
        t = s.t_s
        if t >= end:
            break
        if type(s) is GpsFix and a <= t < b and any(g0 <= t < g1 for g0, g1 in removed):
            continue
        if update(s) and fork.vc is not None:
            vc = fork.vc
            var_h, var_v = vc.output_var()
            rows.extend((t, vc.h, -vc.v, var_h, var_v))
    arr = np.array(rows, dtype=float).reshape(-1, 5)
    if arr.size == 0:
        return _failed("no navigation solution in the window (still aligning?)")
    if not np.all(np.isfinite(arr)):
        return Trace(arr[:, 0], arr[:, 1], arr[:, 2], "the estimate went non-finite")
    std = np.sqrt(np.maximum(arr[:, 3:5], 0.0))
    return Trace(arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy(), None, std[:, 0].copy(), std[:, 1].copy())


def run_windows(samples: Sequence[Sample], cfg: NavConfig, windows: Sequence[tuple[float, float]],
                gaps: Sequence[Sequence[tuple[float, float]]] | None = None) -> list[Trace]:
    """One mode through every window (absolute times, ascending): the module docstring's method; GPS is
    removed in the whole window, or in ``gaps[k]`` inside window k when given.
    An exception inside the estimator is caught and reported for the windows it spoils, never raised."""
    times = [s.t_s for s in samples]
    est = Estimator(cfg)
    out: list[Trace] = []
    pos = 0
    for k, (a, b) in enumerate(windows):
        i = bisect.bisect_left(times, a)
        try:
            update = est.update
            for s in samples[pos:i]:
                update(s)
        except Exception as exc:  # reported for this and every later window
            msg = f"the estimator raised before the window: {type(exc).__name__}: {exc}"
            out.extend(_failed(msg) for _ in range(len(windows) - len(out)))
            return out
        pos = i
        try:
            out.append(_outage_copy(est, samples, i, a, b, None if gaps is None else gaps[k]))
        except Exception as exc:  # reported for this window, never raised
            out.append(_failed(f"the estimator raised in the window: {type(exc).__name__}: {exc}"))
    return out


# ------------------------------------------------------------------------------------------ one log
@dataclass
class WindowResult:
    start_s: float  # from the log start
    end_s: float
    n: int  # removed valid fixes (the reference)
    modes: dict[str, dict[str, Any]]
    baselines: dict[str, dict[str, float | None]]
    autopilot: dict[str, float | None] | None
    # for the plots: the reference and each estimate's error at the removed fixes
    ref_t_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    errors_m: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    # the paper-experiment protocol: its outages (s from the log start), each mode's velocity error at the
    # removed fixes (down, m/s; Table 3 over all windows) and the window's Table 3 (hilnav.study.experiment)
    outages: list[tuple[float, float]] | None = None
    vz_errors_mps: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    table3: dict[str, Any] | None = None

    def as_json(self) -> dict[str, Any]:
        out = {"start_s": self.start_s, "end_s": self.end_s, "n": self.n, "modes": self.modes,
               "baselines": self.baselines, "autopilot": self.autopilot}
        if self.outages is not None:
            out.update(outages=[list(g) for g in self.outages], table3=self.table3)
        return out


@dataclass
class LogResult:
    path: str
    windows: list[WindowResult]
    nav: dict[str, NavConfig]  # the config each mode ran with
    noise: dict[str, Any]  # what the noise identification found (empty with noise = "config")
    notes: list[str]
    wall_s: float
    #: the modes whose config was refused (an unstable gain set their law can reach), and why: reported
    #: in every window as an error, and as a row of Table 3
    refused: dict[str, str] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        out = {"path": self.path, "windows": [w.as_json() for w in self.windows], "noise": self.noise,
               "notes": self.notes, "wall_s": self.wall_s}
        if self.refused:
            out["refused"] = self.refused
        return out


def within_1sigma_counts(alt_err_m: np.ndarray, vz_err_mps: np.ndarray, alt_std_m: np.ndarray,
                         vz_std_mps: np.ndarray) -> dict[str, int]:
    """How many of a window's removed fixes have an error within ±1σ, of how many that have both
    (altitude; vertical velocity where the fix has one): the summary's ``within_1sigma``. The error is
    against the fix, so the σ is that of the difference: the estimator's own and the fix's, as the
    filter models it, in quadrature (evaluate_log)."""
    ok_a = np.isfinite(alt_err_m) & np.isfinite(alt_std_m)
    ok_v = np.isfinite(vz_err_mps) & np.isfinite(vz_std_mps)
    return {"alt_n": int(np.sum(ok_a)), "alt_within": int(np.sum(np.abs(alt_err_m[ok_a]) <= alt_std_m[ok_a])),
            "vz_n": int(np.sum(ok_v)), "vz_within": int(np.sum(np.abs(vz_err_mps[ok_v]) <= vz_std_mps[ok_v]))}


def _err_rms(est_alt: np.ndarray, est_vz: np.ndarray, alt: np.ndarray, vz: np.ndarray) -> dict[str, float | None]:
    ok = np.isfinite(vz)
    return {"alt_rms_m": rms(est_alt - alt), "vz_rms_mps": rms((est_vz - vz)[ok]) if np.any(ok) else None}


Configure = Callable[[LogData, NavConfig, Sequence[str]], tuple[dict[str, "NavConfig | str"], dict[str, Any]]]


def log_before(log: LogData, t_s: float) -> LogData:
    """``log`` with only its samples before ``t_s`` (absolute): what an estimator knows at that time."""
    times = [x.t_s for x in log.samples]
    return dataclasses.replace(log, samples=log.samples[:bisect.bisect_left(times, t_s)])


def evaluate_log(log: LogData, settings: EvalSettings, configure: Configure | None = None) -> LogResult:
    """Every selected mode through every window of one log, with the baselines and the autopilot.

    ``configure(log, nav, modes)`` gives the config of each mode (or why there is none: that mode's
    windows report it) and a description of what it learnt (the noise identification of ``--noise
    auto``); None runs ``settings.nav`` in each mode.
    """
    start = time.perf_counter()
    st = Streams.of(log.samples)
    t0 = log.t0_s
    notes: list[str] = []
    gaps: list[tuple[tuple[float, float], ...]] | None = None
    if settings.protocol is not None:
        windows, gaps, notes = _protocol_windows(log, st, settings, settings.protocol)
    elif settings.windows is not None:
        windows = sorted((t0 + a, t0 + b) for a, b in settings.windows)
    else:
        windows = select_windows(st, settings.outage_s, settings.max_windows)
        if not windows:
            notes.append("no window qualifies (airborne, steady GPS, no glitch)")
    noise: dict[str, Any] = {}
    if configure is None:
        configs = {m: with_mode(settings.nav, m) for m in settings.modes}
    else:  # learnt causally: from the log up to its first window only (the module docstring)
        configs, noise = configure(log_before(log, windows[0][0] if windows else math.inf), settings.nav,
                                   settings.modes)
    traces: dict[str, list[Trace]] = {}
    for m, cfg in configs.items():
        if isinstance(cfg, str):
            traces[m] = [_failed(cfg) for _ in windows]
        elif windows:
            traces[m] = run_windows(log.samples, cfg, windows, gaps)
    refused = {m: cfg for m, cfg in configs.items() if isinstance(cfg, str)}
    vz_up = smoothed_baro_vz_up(st)
    results: list[WindowResult] = []
    for k, (a, b) in enumerate(windows):
        win = st.fixes_in(a, b)
        gt, ga, gv = st.gps_t_s[win], st.gps_alt_m[win], st.gps_vz_down_mps[win]
        bo = baro_offset_alt(st, a, b)  # learnt before the window: the protocol's gap is not used
        sel = np.ones(gt.size, dtype=bool)
        if gaps is not None:  # the reference: the fixes removed in the protocol's outages only
            sel[:] = False
            for g0, g1 in gaps[k]:
                sel |= (gt >= g0) & (gt < g1)
            gt, ga, gv, bo = gt[sel], ga[sel], gv[sel], bo[sel]
        errors: dict[str, np.ndarray] = {}
        vz_errors: dict[str, np.ndarray] = {}
        modes: dict[str, dict[str, Any]] = {}
        for m in settings.modes:
            tr = traces[m][k]
            ea, ev = tr.at(gt)
            entry: dict[str, Any] = _err_rms(ea, ev, ga, gv)
            if tr.error is not None:
                entry = {"alt_rms_m": None, "vz_rms_mps": None, "error": tr.error}
            elif entry["alt_rms_m"] is None:
                entry["error"] = "no estimate at every removed fix"
            else:
                cfg = configs[m]
                assert not isinstance(cfg, str)  # a refused mode's trace carries its error
                ref_a, ref_v = st.reference_std(win, cfg)
                std_a, std_v = tr.std_at(gt)
                entry.update(within_1sigma_counts(ea - ga, ev - gv, np.hypot(std_a, ref_a[sel]),
                                                  np.hypot(std_v, ref_v[sel])))
            modes[m] = entry
            errors[m] = ea - ga
            vz_errors[m] = ev - gv
        bd = baro_derivative_vz_down(st, gt, vz_up)
        ok = np.isfinite(gv)
        baselines = {"baro_offset": {"alt_rms_m": rms(bo - ga)},
                     "baro_derivative": {"vz_rms_mps": rms((bd - gv)[ok]) if np.any(ok) else None}}
        errors["baro_offset"] = bo - ga
        ap = None
        if log.reference is not None:
            ra, rv = log.reference.at(gt)
            ap = _err_rms(ra, rv, ga, gv)
            errors["autopilot"] = ra - ga
        wr = WindowResult(a - t0, b - t0, int(gt.size), modes, baselines, ap, gt - t0, errors)
        if gaps is not None:
            wr.outages = [(g0 - t0, g1 - t0) for g0, g1 in gaps[k]]
            wr.vz_errors_mps = vz_errors
            assert settings.protocol is not None  # gaps come from the protocol
            wr.table3 = _window_table3(wr, refused, settings.protocol)
        results.append(wr)
    nav = {m: c for m, c in configs.items() if not isinstance(c, str)}
    return LogResult(log.path, results, nav, noise, notes, time.perf_counter() - start, refused)


def _protocol_windows(log: LogData, st: Streams, settings: EvalSettings, experiment: OutagePlan) -> tuple[
        list[tuple[float, float]], list[tuple[tuple[float, float], ...]], list[str]]:
    """The protocol's windows (absolute times), the outages inside each, and notes on how they were placed
    and on the initialisation each had (what the log has)."""
    t0 = log.t0_s
    if settings.outage_at_s is not None:
        try:
            (w1, w2), notes = experiment.plan(log, None, None, settings.outage_at_s)
        except ValueError as exc:
            return [], [], [str(exc)]
        return [(t0 + w1[0], t0 + w2[1])], [((t0 + w1[0], t0 + w1[1]), (t0 + w2[0], t0 + w2[1]))], notes
    if st.gps_t_s.size < 2:
        return [], [], ["no GPS fixes: the protocol removes GPS and takes the errors against it"]
    first_fix = float(st.gps_t_s[0])
    spans = select_windows(st, experiment.span_s(), settings.max_windows, not_before_s=first_fix + experiment.init_s)
    if not spans:
        return [], [], [f"no {experiment.span_s():g} s span qualifies for the protocol (airborne, steady GPS, "
                        "no glitch)"]
    notes = [f"protocol at {a - t0:.1f} s (outages of 11 s and 25 s, 10 s apart): "
             + experiment.init_note(a - first_fix) for a, _ in spans]
    return spans, [experiment.windows_from(a) for a, _ in spans], notes


def _window_table3(w: WindowResult, refused: dict[str, str], experiment: OutagePlan) -> dict[str, Any]:
    """One window's Table 3: per mode that ran, both outages together and each (the protocol's table)."""
    assert w.outages is not None
    t = w.ref_t_s
    modes = {}
    for m, ea in w.errors_m.items():
        if m not in w.vz_errors_mps or "error" in w.modes.get(m, {"error": ""}):
            continue
        ev = w.vz_errors_mps[m]
        parts = []
        for g0, g1 in w.outages:
            sel = (t >= g0) & (t < g1)
            parts.append({"start_s": g0, "end_s": g1, **error_table(ea[sel], ev[sel])})
        modes[m] = {"outage": error_table(ea, ev), "windows": parts}
    return experiment.table3(modes, sorted(refused.items()))


def pooled_table3(logs: Sequence[LogResult], experiment: OutagePlan) -> dict[str, Any]:
    """Table 3 over every protocol window of every log: per mode, the errors at all removed fixes pooled
    (max, min, rms); the refused modes with their reasons."""
    alt: dict[str, list[np.ndarray]] = {}
    vz: dict[str, list[np.ndarray]] = {}
    refused: dict[str, str] = {}
    for lg in logs:
        refused.update(lg.refused)
        for w in lg.windows:
            if w.table3 is None:
                continue
            for m in w.table3["modes"]:
                alt.setdefault(m, []).append(w.errors_m[m])
                vz.setdefault(m, []).append(w.vz_errors_mps[m])
    modes = {m: {"outage": error_table(np.concatenate(alt[m]), np.concatenate(vz[m])), "windows": []} for m in alt}
    return experiment.table3(modes, sorted(refused.items()))


def with_mode(nav: NavConfig, mode: str) -> NavConfig | str:
    """``nav`` in ``mode`` with its gains resolved (replay.run.mode_config), or why the mode refuses it."""
    try:
        return mode_config(nav, mode)
    except ValueError as exc:
        return f"the config is refused in this mode: {exc}"


# ------------------------------------------------------------------------------------------ summary
def _geomean(values: list[float]) -> float | None:
    v = [x for x in values if x > 0 and math.isfinite(x)]
    return float(math.exp(sum(math.log(x) for x in v) / len(v))) if v else None


def summary(logs: Sequence[LogResult], modes: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per mode and for the autopilot: geometric means over all windows of rms ÷ the baseline's rms
    (altitude against baro+offset, vertical velocity against the baro derivative), the number of
    windows that entered each, and how many windows the mode failed on."""
    out: dict[str, dict[str, Any]] = {}
    for name in (*modes, "autopilot"):
        alt: list[float] = []
        vz: list[float] = []
        failed = 0
        n = 0
        within = {"alt_n": 0, "alt_within": 0, "vz_n": 0, "vz_within": 0}
        for lg in logs:
            for w in lg.windows:
                e = w.autopilot if name == "autopilot" else w.modes.get(name)
                if e is None:
                    continue
                n += 1
                if "error" in e:
                    failed += 1
                base_a = w.baselines["baro_offset"]["alt_rms_m"]
                base_v = w.baselines["baro_derivative"]["vz_rms_mps"]
                ea, ev = e.get("alt_rms_m"), e.get("vz_rms_mps")
                if ea is not None and base_a:
                    alt.append(ea / base_a)
                if ev is not None and base_v:
                    vz.append(ev / base_v)
                for key in within:
                    within[key] += int(e.get(key) or 0)
        if name == "autopilot" and n == 0:
            continue
        out[name] = {"alt_ratio": _geomean(alt), "vz_ratio": _geomean(vz), "windows": n,
                     "alt_windows": len(alt), "vz_windows": len(vz), "failed": failed}
        if name != "autopilot":  # the autopilot's log carries no 1σ
            out[name]["within_1sigma"] = {
                "alt": within["alt_within"] / within["alt_n"] if within["alt_n"] else None,
                "vz": within["vz_within"] / within["vz_n"] if within["vz_n"] else None}
    return out


def report(logs: Sequence[LogResult], settings: EvalSettings, wall_s: float) -> dict[str, Any]:
    """The ``--json`` document: ``{"logs": [...], "summary": {...}}`` and the settings and speed."""
    out: dict[str, Any] = {
        "logs": [lg.as_json() for lg in logs],
        "summary": summary(logs, settings.modes),
        "settings": {"modes": list(settings.modes), "outage_s": settings.outage_s,
                     "max_windows": settings.max_windows, "noise": settings.noise,
                     "windows": None if settings.windows is None else [list(w) for w in settings.windows],
                     "nav": to_mapping(settings.nav)},
        "wall_s": wall_s,
    }
    if settings.protocol is not None:
        plan = settings.protocol
        out["settings"].update(paper_experiment=True, outage_at_s=settings.outage_at_s)
        out["paper_experiment"] = {
            "protocol": {"outages_s": list(plan.outages_s), "gap_s": plan.gap_s, "init_s": plan.init_s},
            "table3": pooled_table3(logs, plan),
        }
    return clean_json(out)


__all__ = [
    "EvalSettings", "LogResult", "OutagePlan", "Streams", "Trace", "WindowResult", "baro_derivative_vz_down",
    "baro_offset_alt", "evaluate_log", "log_before", "pooled_table3", "report", "run_windows", "select_windows",
    "smoothed_baro_vz_up", "summary", "takeoff_level_m", "window_ok", "with_mode", "within_1sigma_counts",
]
