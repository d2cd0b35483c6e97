"""The replay engine: a log's samples into the service's Estimator, once per mode, as fast as it goes.

GPS outages are made as the paper made them (SPEC §8): the fixes inside each window are simply not
fed, so the estimator runs with K = 0 and the adaptive law there, and the removed fixes are the
reference of the error statistics. Window times are seconds from the log start (the first sample),
or from the first valid GPS fix with ``outage_origin="gps"``; ``t_from_s``/``t_to_s`` cut the log,
always in seconds from the log start.

Statistics (max / min / rms as the paper's Tables 2 and 3, via :func:`hilnav.errstats.error_stats`),
per mode:

- ``outage`` and ``windows``: against the removed GPS fixes, over all windows and per window
  (altitude: estimate − GPS; vertical velocity: estimate − GPS, down-positive, where the receiver
  gives it);
- ``gps_valid``: against the fixes that were fed (tracking with GPS), from 10 s after the estimate
  first used GPS (before that it has no AMSL datum);
- ``vs_autopilot``: against the autopilot's own estimate, in the windows and over the run after
  the first valid fix;
- ``reproduces_recording`` (a hilnav recording replayed whole, in its recorded mode): how many of
  the service's recorded solutions came out identical;

and ``autopilot``: the autopilot's own error against the removed fixes, for comparison.
"""

from __future__ import annotations

import itertools
import math
import operator
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from hilnav.errstats import error_stats
from hilnav.logdata import LogData, Sample
from hilnav.nav import Estimator, NavConfig
from hilnav.nav.config import MODES
from hilnav.nav.design import resolve_gains
from hilnav.nav.estimator import fault_summary
from hilnav.parallel import Engine, run_units
from hilnav.replay.detect import load_log
from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution


@dataclass(frozen=True)
class ReplaySettings:
    nav: NavConfig = field(default_factory=NavConfig)
    modes: tuple[str, ...] = ()  # empty: the config's mode
    outages: tuple[tuple[float, float], ...] = ()
    outage_origin: Literal["log", "gps"] = "log"
    t_from_s: float | None = None
    t_to_s: float | None = None
    # solutions kept for the outputs and statistics; 0 = every IMU step (the estimator always runs
    # on every sample: this only skips building NavSolutions, the larger part of a replay's time)
    output_hz: float = 0.0
    # record the damping loop at every baro sample (ModeResult.loop: Fig. 4 of replay --plot)
    loop_trace: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.output_hz) and self.output_hz >= 0):
            raise ValueError(f"output_hz must be >= 0 (0 = every IMU step), got {self.output_hz}")
        for m in self.modes:
            if m not in MODES:
                raise ValueError(f"unknown mode {m!r}: choose from {', '.join(MODES)} or all")
        for a, b in self.outages:
            if not (math.isfinite(a) and math.isfinite(b) and b > a):
                raise ValueError(f"outage {a}:{b}: END must be greater than START (seconds)")
        if self.outage_origin not in ("log", "gps"):
            raise ValueError(f"outage_origin must be 'log' or 'gps', got {self.outage_origin!r}")
        if self.t_from_s is not None and self.t_to_s is not None and self.t_to_s <= self.t_from_s:
            raise ValueError(f"--to ({self.t_to_s}) must be after --from ({self.t_from_s})")

    @property
    def mode_list(self) -> tuple[str, ...]:
        return self.modes or (self.nav.mode,)


@dataclass
class ModeResult:
    """One mode's output at every IMU step after alignment (arrays of equal length)."""

    mode: str
    t_s: np.ndarray
    alt_m: np.ndarray
    vz_down_mps: np.ndarray
    alt_std_m: np.ndarray
    vz_std_mps: np.ndarray
    gps_valid: np.ndarray
    baro_alt_m: np.ndarray
    counters: dict[str, int]
    wall_s: float
    # the solutions at the checkpoint times (hilnav recordings: the times of the service's own), their
    # CHECKED_FIELDS; None where the replay had no solution at that time
    at_checkpoints: list[Checkpoint | None] = field(default_factory=list)
    # (n, 5) at each fused baro sample: t_s, Dh m, C1, C2, C3 in force (ReplaySettings.loop_trace)
    loop: np.ndarray | None = None

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimate (alt, vz down) interpolated at ``t_s``; NaN outside the navigation span."""
        if self.t_s.size == 0:
            nan = np.full(np.shape(t_s), np.nan)
            return nan, nan.copy()
        alt = np.interp(t_s, self.t_s, self.alt_m, left=np.nan, right=np.nan)
        vz = np.interp(t_s, self.t_s, self.vz_down_mps, left=np.nan, right=np.nan)
        return alt, vz


@dataclass
class ReplayResult:
    log: LogData
    settings: ReplaySettings
    t0_s: float  # the log start (absolute sample time)
    windows_s: list[tuple[float, float]]  # outage windows in absolute sample time
    modes: dict[str, ModeResult]
    gps_fed: list[GpsFix]
    gps_removed: list[GpsFix]
    baro: list[BaroSample]
    samples_fed: int
    duration_s: float
    wall_s: float = 0.0  # the replay (all modes and the statistics)
    load_s: float = 0.0  # importing the log, when the caller measured it
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def x_real_time(self) -> float:
        """Log duration over wall time, import included when ``load_s`` is set."""
        wall = self.wall_s + self.load_s
        return self.duration_s / wall if wall > 0 else math.inf


def cut(samples: Sequence[Sample], t0_s: float, t_from_s: float | None, t_to_s: float | None) -> list[Sample]:
    """The samples with ``t_from_s <= t - t0_s < t_to_s`` (either bound optional)."""
    if t_from_s is None and t_to_s is None:
        return list(samples)
    lo = -math.inf if t_from_s is None else t0_s + t_from_s
    hi = math.inf if t_to_s is None else t0_s + t_to_s
    return [s for s in samples if lo <= s.t_s < hi]


def _in_windows(t: float, windows: Sequence[tuple[float, float]]) -> bool:
    return any(a <= t < b for a, b in windows)


def mode_config(nav: NavConfig, mode: str) -> NavConfig:
    """``nav`` in ``mode``, ready to run: with gains designed from the noise model (``gain_source =
    "noise"``), designed for that mode's own law (the outage set of one law is not the other's: sinh's
    set floored at tanh's ``adaptive_min_ratio`` is unstable). ValueError names a refused gain set."""
    return resolve_gains(nav.with_(mode=mode))


# the numbers of a solution that a reproduction compares (each field with ==)
CHECKED_FIELDS = ("t_s", "alt_m", "vz_down_mps", "alt_std_m", "vz_std_mps")
Checkpoint = tuple[float, float, float, float, float]  # CHECKED_FIELDS of one solution


def run_mode(
    samples: Sequence[Sample],
    cfg: NavConfig,
    output_interval_s: float = 0.0,
    checkpoints_s: Sequence[float] = (),
    loop_trace: bool = False,
) -> ModeResult:
    """Feed the samples to a fresh Estimator; collect its navigation solutions.

    With ``output_interval_s`` > 0 a solution is built at the first IMU step at least that long
    after the previous one kept; the estimator itself still takes every sample. ``checkpoints_s``
    (ascending sample times) also take the solution right after the IMU step of each of those times,
    as the service takes the solutions it records (its :data:`CHECKED_FIELDS`); a time with no such
    step gives None. ``loop_trace`` keeps the damping loop's Dh and coefficients after every baro
    sample (Fig. 4).
    """
    est = Estimator(cfg)
    loop: list[float] | None = [] if loop_trace else None
    # the raw state of each kept step, flat, turned into the solution's numbers at the end (by numpy)
    rows: list[float] = []
    # per checkpoint: its solution's numbers, or (every step kept) len(rows) after its step, or None
    at: list[Checkpoint | int | None] = []
    update = est.update
    state = est.raw_state  # the solution's numbers without building a NavSolution every step
    keep = rows.extend
    marks = iter(checkpoints_s)
    mark = next(marks, math.inf)
    start = time.perf_counter()
    if output_interval_s > 0 or loop is not None:
        checked = operator.attrgetter(*CHECKED_FIELDS)
        next_out = -math.inf
        for s in samples:
            # only IMU steps make solutions (a GPS fix may carry a later time than the IMU samples
            # that follow it in the stream: its time says nothing about the checkpoints)
            if update(s):  # True only after an IMU sample
                t_s = s.t_s
                if t_s >= next_out:
                    keep(state())
                    if output_interval_s > 0:
                        next_out = t_s + output_interval_s
                if mark <= t_s:
                    while mark < t_s:  # the service had a solution the replay did not: a difference
                        at.append(None)
                        mark = next(marks, math.inf)
                    while mark == t_s:
                        at.append(checked(est.solution()))
                        mark = next(marks, math.inf)
            elif loop is not None and type(s) is BaroSample and est.vc is not None:
                vc = est.vc
                loop.extend((s.t_s, vc.baro_innov_m, vc.c1_eff, vc.c2_eff, vc.c3_eff))
            elif mark <= s.t_s and type(s) is ImuSample:  # an IMU sample without a solution
                while mark < s.t_s:
                    at.append(None)
                    mark = next(marks, math.inf)
    else:
        # every IMU step kept: the loop above without its per-step tests; a checkpoint's solution
        # is its step's row of the columns (bit for bit the numbers of est.solution(), as
        # Estimator.state_columns says), not a NavSolution built at the step
        for s in samples:
            if update(s):
                keep(state())
                if s.t_s >= mark:
                    t_s = s.t_s
                    while mark < t_s:
                        at.append(None)
                        mark = next(marks, math.inf)
                    while mark == t_s:
                        at.append(len(rows))
                        mark = next(marks, math.inf)
            elif s.t_s >= mark and type(s) is ImuSample:
                t_s = s.t_s
                while mark < t_s:
                    at.append(None)
                    mark = next(marks, math.inf)
    while mark < math.inf:
        at.append(None)
        mark = next(marks, math.inf)
    wall = time.perf_counter() - start
    t, h, v, hs, vs, ok, hb = est.state_columns(rows)
    checkpoints: list[Checkpoint | None] = at  # type: ignore[assignment]
    if t.size and any(type(x) is int for x in at):
        width = len(rows) // t.size
        pos = [x // width - 1 for x in at if type(x) is int]
        found = zip(*(c[pos].tolist() for c in (t, h, v, hs, vs)), strict=True)
        checkpoints = [next(found) if type(x) is int else x for x in at]  # type: ignore[misc]
    loop_arr = None if loop is None else np.array(loop, dtype=float).reshape(-1, 5)
    return ModeResult(cfg.mode, t, h, v, hs, vs, ok, hb, est.all_counters(), wall, checkpoints, loop_arr)


def reproduction(recorded: Sequence[NavSolution], replayed: Sequence[Checkpoint | None]) -> dict[str, Any]:
    """How exactly a replay reproduced the service's recorded solutions (same settings, same order):
    ``replayed`` holds :data:`CHECKED_FIELDS` of the replay's solution at each recorded one's time."""
    pairs = [(a, b) for a, b in zip(recorded, replayed) if b is not None]
    key = operator.attrgetter(*CHECKED_FIELDS)
    # field by field with ==, so that a NaN is never identical (a tuple compare accepts the same object)
    identical = sum(1 for a, b in pairs if all(map(operator.eq, key(a), b)))
    diff = [abs(a.alt_m - b[1]) for a, b in pairs]
    return {
        "solutions": len(recorded),
        "compared": len(pairs),
        "identical": identical,
        "max_abs_alt_diff_m": max(diff) if diff else math.nan,
    }


@dataclass(frozen=True)
class FedStream:
    """What a replay feeds its estimators, from a log and the settings (the same in every process)."""

    samples: list[Sample]  # the cut log
    windows_s: list[tuple[float, float]]  # outage windows in absolute sample time
    fed: list[Sample]  # the cut log without the fixes inside the windows
    gps_fed: list[GpsFix]
    gps_removed: list[GpsFix]
    baro: list[BaroSample]
    marks: list[float]  # the recorded solutions' times, when the stream is the recorded one unchanged


def fed_stream(log: LogData, settings: ReplaySettings) -> FedStream:
    """The cut log with the GPS outages taken out (ValueError naming the log for an empty cut or a
    first-fix origin without a fix)."""
    t0 = log.t0_s
    samples = cut(log.samples, t0, settings.t_from_s, settings.t_to_s)
    if not samples:
        raise ValueError(
            f"{log.path}: no samples between --from {settings.t_from_s} and --to {settings.t_to_s} "
            f"(the log spans 0 to {log.t_end_s - t0:.1f} s from its start)"
        )
    if settings.outage_origin == "gps":
        first = log.first_fix_t_s
        if first is None:
            raise ValueError(f"{log.path}: no valid GPS fix, so outage times cannot count from the first fix")
        origin = first
    else:
        origin = t0
    windows = [(origin + a, origin + b) for a, b in settings.outages]
    fed: list[Sample] = []
    gps_fed: list[GpsFix] = []
    gps_removed: list[GpsFix] = []
    baro: list[BaroSample] = []
    for s in samples:
        kind = type(s)
        if kind is GpsFix:
            if windows and _in_windows(s.t_s, windows):
                gps_removed.append(s)  # type: ignore[arg-type]
                continue
            gps_fed.append(s)  # type: ignore[arg-type]
        elif kind is BaroSample:
            baro.append(s)  # type: ignore[arg-type]
        fed.append(s)
    # the recorded solutions can be reproduced only from the very same sample stream
    unchanged = len(fed) == len(log.samples)
    marks = [r.t_s for r in log.recorded] if unchanged else []
    if any(b < a for a, b in itertools.pairwise(marks)):
        marks = []  # not in time order (a directory with several runs): no claim either way
    return FedStream(samples, windows, fed, gps_fed, gps_removed, baro, marks)


# The streams of the replays running now in this process, by token, for the mode units of their worker
# processes: a forked worker inherits them (no copy: pickling 70 000 samples costs more than a mode's
# run), any other worker (spawned, Dask) loads the log from its path and finds the same stream.
_STREAMS: dict[str, FedStream] = {}
# the stream a worker loaded last (a worker usually runs several modes of one log)
_LOADED: dict[str, FedStream] = {}
_tokens = itertools.count()


@dataclass(frozen=True)
class ModeUnit:
    """One mode of one replay, as a unit of :func:`hilnav.parallel.run_units`."""

    token: str
    path: str  # the log as the replay was given it, for a worker that must load it
    instances: tuple[int, int, int]  # IMU, baro, GPS
    settings: ReplaySettings
    cfg: NavConfig  # the mode's resolved config


def run_mode_unit(unit: ModeUnit) -> ModeResult:
    """A worker's run of one mode: the stream inherited from the replay's process, else loaded."""
    stream = _STREAMS.get(unit.token) or _LOADED.get(unit.token)
    if stream is None:
        stream = fed_stream(load_log(unit.path, *unit.instances), unit.settings)
        _LOADED.clear()
        _LOADED[unit.token] = stream
    return _run_fed(stream, unit.settings, unit.cfg)


def _run_fed(stream: FedStream, settings: ReplaySettings, cfg: NavConfig) -> ModeResult:
    """One mode over the fed stream at the settings' output rate (in the replay's process or a worker)."""
    interval = 1.0 / settings.output_hz if settings.output_hz > 0 else 0.0
    return run_mode(stream.fed, cfg, interval, stream.marks, settings.loop_trace)


def replay(log: LogData, settings: ReplaySettings, engine: Engine | None = None,
           instances: tuple[int, int, int] = (0, 0, 0)) -> ReplayResult:
    """Run every selected mode over the (cut) log with the outage windows removed; compute stats.

    The modes are independent units: with ``engine`` (``Engine(jobs=N)``, a Dask cluster) they run
    in its workers, in this process without it or with one mode; the result is the same, bit for
    bit, and in the order of ``settings.mode_list``. A worker that is not forked from this process
    loads ``log.path`` itself (with the sensor ``instances`` the log was loaded with): it must reach
    that path or URL. A mode that fails in a worker raises ValueError naming it."""
    start = time.perf_counter()
    stream = fed_stream(log, settings)
    # designed here, so that a refused gain set is the same error whatever runs the modes
    cfgs = {m: mode_config(settings.nav, m) for m in settings.mode_list}
    if engine is None or len(cfgs) == 1 or (engine.dask is None and engine.jobs == 1):
        modes = {m: _run_fed(stream, settings, cfg) for m, cfg in cfgs.items()}
    else:
        token = f"{os.getpid()}-{next(_tokens)}"
        units = [ModeUnit(token, log.path, instances, settings, cfg) for cfg in cfgs.values()]
        _STREAMS[token] = stream
        try:
            outcomes = run_units(run_mode_unit, units, engine, labels=list(cfgs))
        finally:
            del _STREAMS[token]
        modes = {}
        for m, out in zip(cfgs, outcomes, strict=True):
            if not out.ok:
                raise ValueError(f"{log.path}: mode {m} failed in a worker process: {out.error}")
            modes[m] = out.value
    samples = stream.samples
    result = ReplayResult(
        log, settings, log.t0_s, stream.windows_s, modes, stream.gps_fed, stream.gps_removed, stream.baro,
        len(stream.fed), samples[-1].t_s - samples[0].t_s,
    )
    result.stats = statistics(result)
    result.wall_s = time.perf_counter() - start
    return result


def _fix_arrays(fixes: Sequence[GpsFix]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    valid = [f for f in fixes if f.valid]
    return (
        np.array([f.t_s for f in valid], dtype=float),
        np.array([f.alt_msl_m for f in valid], dtype=float),
        np.array([f.vz_down_mps for f in valid], dtype=float),
    )


def error_table(err_alt_m: np.ndarray, err_vz_mps: np.ndarray) -> dict[str, Any]:
    """max / min / rms of the altitude and velocity errors and their number (one cell of Table 3)."""
    return {
        "alt_m": error_stats(err_alt_m),
        "vz_mps": error_stats(err_vz_mps),
        "n": int(np.sum(np.isfinite(err_alt_m))),
    }


def _err(est_alt: np.ndarray, est_vz: np.ndarray, ref_alt: np.ndarray, ref_vz: np.ndarray) -> dict[str, Any]:
    return error_table(est_alt - ref_alt, est_vz - ref_vz)


def statistics(res: ReplayResult) -> dict[str, Any]:
    """Error statistics of every mode (and of the autopilot) as described in the module docstring."""
    gt, ga, gv = _fix_arrays(res.gps_removed)
    ft, fa, fv = _fix_arrays(res.gps_fed)
    ref = res.log.reference
    first_fix = next((f.t_s for f in res.gps_fed + res.gps_removed if f.valid), math.inf)
    settle_s = 10.0
    out: dict[str, Any] = {"modes": {}, "autopilot": None}
    for name, mr in res.modes.items():
        ea, ev = mr.at(gt)
        windows = []
        for a, b in res.windows_s:
            sel = (gt >= a) & (gt < b)
            windows.append({"start_s": a - res.t0_s, "end_s": b - res.t0_s, **_err(ea[sel], ev[sel], ga[sel], gv[sel])})
        # tracking with GPS: fixes from settle_s after the estimate first used GPS (its datum is set)
        first_ok = mr.t_s[mr.gps_valid][0] if np.any(mr.gps_valid) else math.inf
        tr = ft >= first_ok + settle_s
        fa_est, fv_est = mr.at(ft[tr])
        entry: dict[str, Any] = {
            "outage": _err(ea, ev, ga, gv),
            "windows": windows,
            "gps_valid": _err(fa_est, fv_est, fa[tr], fv[tr]),
            "counters": mr.counters,
            "faults": fault_summary(mr.counters),  # inputs refused, numerical faults repaired (issue 12)
            "wall_s": mr.wall_s,
        }
        if mr.at_checkpoints and res.log.recorded and res.log.recorded[0].mode == name:
            entry["reproduces_recording"] = reproduction(res.log.recorded, mr.at_checkpoints)
        if ref is not None:
            ra, rv = ref.at(mr.t_s)
            inw = np.zeros(mr.t_s.size, dtype=bool)
            for a, b in res.windows_s:
                inw |= (mr.t_s >= a) & (mr.t_s < b)
            after = mr.t_s >= first_fix
            entry["vs_autopilot"] = {
                "outage": _err(mr.alt_m[inw], mr.vz_down_mps[inw], ra[inw], rv[inw]),
                "whole": _err(mr.alt_m[after], mr.vz_down_mps[after], ra[after], rv[after]),
            }
        out["modes"][name] = entry
    if ref is not None:
        ra, rv = ref.at(gt)
        windows = []
        for a, b in res.windows_s:
            sel = (gt >= a) & (gt < b)
            windows.append({"start_s": a - res.t0_s, "end_s": b - res.t0_s, **_err(ra[sel], rv[sel], ga[sel], gv[sel])})
        tr = ft >= first_fix + settle_s
        fra, frv = ref.at(ft[tr])
        out["autopilot"] = {
            "name": ref.name,
            "outage": _err(ra, rv, ga, gv),
            "windows": windows,
            "gps_valid": _err(fra, frv, fa[tr], fv[tr]),
        }
    return out


__all__ = [
    "FedStream", "ModeResult", "ModeUnit", "ReplayResult", "ReplaySettings", "cut", "error_table", "fed_stream",
    "mode_config", "replay", "reproduction", "run_mode", "run_mode_unit", "statistics",
]
