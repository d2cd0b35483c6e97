"""A study's errors reduced to what its figures are made of: what a part returns instead of its arrays.

A :class:`~hilnav.study.runner.StudyResult` holds every error and 1σ at every statistics instant of every
run: (rows, runs, times) × 4 arrays, ~1.3 MB per run with the default table, 130 GB for a 10⁵-run point.
The table, the NEES, the exact-value check and the figures need far less, and :class:`StudyStats` keeps
only that, per statistics window (whole run, with GPS, in the outages, each after settling):

* per run, per row and quantity: the mean square error (the paired improvements and the exact check
  are over runs), the sum and count of the finite squared errors (the table's rms ignores a non-finite
  sample, as :func:`hilnav.errstats.error_stats` does) and the mean of e²/σ² (the NEES);
* per row and quantity: the largest and smallest finite error (the table's max / min);
* per block of runs: the sum over its runs of e² at every instant (the rms-over-runs figures);
* run 0's records (baro error, damping loop), the counters and the exact variances, as the study gave them.

That is 192 bytes per run and row, and 2 × 8 bytes per instant and row per block of
:data:`RUN_BLOCK` runs (none in a sweep, which draws no curve). Reduced per run, the statistics do
not depend on how the runs were cut into parts: a part is a whole number of blocks
(:func:`run_blocks`), per-run values are concatenated in run order, extremes are exact, and the
per-instant sums are kept per block and added in block order when asked for, so the result is bit
for bit the same whatever ran it (hilnav.study.parts).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilnav.study.runner import StudyResult
from hilnav.study.scenario import OPTIMUM_ROW, Scenario
from hilnav.study.table import QUANTITIES, WINDOWS, mean_ci, paired_improvement, window_mask

#: runs per block: a part holds whole blocks; a worker's arrays are (rows, block, times) × 4 (~0.65 MB
#: per run and 500 runs with the default table: ~330 MB), the caller keeps 2 × 8 bytes per row and
#: instant per block (~0.7 MB per block with the default table: ~130 MB for 10⁵ runs)
RUN_BLOCK = 500
#: the fewest runs in a block (one run makes the optimum filter's ``w @ accel_err`` a matrix-vector
#: product, summed by BLAS in another order: hilnav.study.parts)
MIN_BLOCK_RUNS = 2
#: the windows the statistics are kept for (the table's, and the NEES's "gps")
STAT_WINDOWS: tuple[str, ...] = ("whole", "gps", "outage")


def run_blocks(runs: int, block_runs: int = RUN_BLOCK) -> list[tuple[int, int]]:
    """The study's runs in blocks of ``block_runs`` (lo, hi), the last one taking a remainder smaller than
    MIN_BLOCK_RUNS; a function of the number of runs alone, so every cutting agrees on it."""
    edges = [*range(0, runs, block_runs), runs]
    if len(edges) > 2 and edges[-1] - edges[-2] < MIN_BLOCK_RUNS:
        del edges[-2]
    return list(itertools.pairwise(edges))


def window_masks(t_s: np.ndarray, scen: Scenario) -> dict[str, np.ndarray]:
    """The statistics windows after settling: whole run, with GPS, in the outages."""
    whole = window_mask(t_s, None, scen.settle_s)
    outage = window_mask(t_s, scen.outages, scen.settle_s)
    return {"whole": whole, "gps": whole & ~outage, "outage": outage}


@dataclass(frozen=True)
class WindowStats:
    """One window's reductions; arrays (rows, runs, 2), the last axis altitude then velocity (QUANTITIES)."""

    ms: np.ndarray  # per-run mean of e² (NaN when the run has a non-finite error in the window)
    finite_sq: np.ndarray  # per-run sum of the finite e²
    finite_n: np.ndarray  # per-run count of them (int64)
    nees: np.ndarray  # per-run mean of (e/σ)²
    hi: np.ndarray  # (rows, 2) the largest finite error (NaN when there is none)
    lo: np.ndarray  # (rows, 2) the smallest

    @classmethod
    def of(cls, errs: Sequence[np.ndarray], stds: Sequence[np.ndarray], mask: np.ndarray) -> WindowStats:
        """From (rows, runs, times) errors and 1σ of the two quantities, over the times in ``mask``."""
        per: dict[str, list[np.ndarray]] = {k: [] for k in ("ms", "finite_sq", "finite_n", "nees", "hi", "lo")}
        for err, std in zip(errs, stds, strict=True):
            # (a boolean index puts the time axis outermost in memory, so the sums over it below run
            # in time order: a view of the same instants would sum pairwise, other bits)
            e = err[:, :, mask]
            sq = e * e
            ok = np.isfinite(e)
            per["ms"].append(np.mean(sq, axis=2))
            if ok.all():  # (the common case) the masks below would keep every value: the same sums,
                # over an array of the same values and layout
                per["finite_sq"].append(np.sum(sq, axis=2))
                per["finite_n"].append(np.full(e.shape[:2], e.shape[2], dtype=np.int64))
                per["hi"].append(np.max(e, axis=(1, 2)))
                per["lo"].append(np.min(e, axis=(1, 2)))
            else:
                per["finite_sq"].append(np.sum(np.where(ok, sq, 0.0), axis=2))
                per["finite_n"].append(np.asarray(np.sum(ok, axis=2, dtype=np.int64)))
                per["hi"].append(np.max(np.where(ok, e, -np.inf), axis=(1, 2)))
                per["lo"].append(np.min(np.where(ok, e, np.inf), axis=(1, 2)))
            per["nees"].append(np.mean((e / std[:, :, mask]) ** 2, axis=2))
        hi, lo = np.stack(per.pop("hi"), axis=-1), np.stack(per.pop("lo"), axis=-1)
        return cls(**{k: np.stack(v, axis=-1) for k, v in per.items()},
                   hi=np.where(np.isfinite(hi), hi, np.nan), lo=np.where(np.isfinite(lo), lo, np.nan))

    @staticmethod
    def merge(parts: Sequence[WindowStats], axis: int) -> WindowStats:
        """Side by side along ``axis`` (1: runs, in run order; 0: rows, in row order)."""
        per_run = {k: np.concatenate([getattr(p, k) for p in parts], axis=axis)
                   for k in ("ms", "finite_sq", "finite_n", "nees")}
        if axis == 0:
            return WindowStats(**per_run, hi=np.concatenate([p.hi for p in parts]),
                               lo=np.concatenate([p.lo for p in parts]))
        return WindowStats(**per_run, hi=functools.reduce(np.fmax, [p.hi for p in parts]),
                           lo=functools.reduce(np.fmin, [p.lo for p in parts]))

    def error_stats(self, r: int, q: int) -> dict[str, float]:
        """max, min and rms of row r's quantity q over every run and instant of the window (the finite
        ones: hilnav.errstats.error_stats's convention)."""
        n = int(np.sum(self.finite_n[r, :, q]))
        if n == 0:
            nan = float("nan")
            return {"max": nan, "min": nan, "rms": nan}
        return {"max": float(self.hi[r, q]), "min": float(self.lo[r, q]),
                "rms": math.sqrt(float(np.sum(self.finite_sq[r, :, q])) / n)}

    def per_run_rms(self, r: int, q: int) -> np.ndarray:
        return np.sqrt(self.ms[r, :, q])


@dataclass(frozen=True)
class StudyStats:
    """A study's figures (module docstring): :meth:`of` a StudyResult, or parts put together
    (:func:`merge_rows`, :func:`merge_runs`)."""

    scenario: Scenario
    names: tuple[str, ...]
    t_s: np.ndarray  # (times,) the statistics instants
    first_run: int  # the first run this holds (0 once merged)
    runs: int
    windows: dict[str, WindowStats | None]  # None: no instant in the window
    #: per block of runs, (rows, times, 2): the sum over its runs of e² at each instant
    sq_blocks: tuple[np.ndarray, ...]
    baro_t_s: np.ndarray
    baro_err_run0_m: np.ndarray
    loop_run0: np.ndarray
    counters: dict[str, dict[str, int]] = field(default_factory=dict)
    exact_var: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    exact_note: str | None = None
    wall_s: float = 0.0

    @classmethod
    def of(cls, res: StudyResult, first_run: int = 0, block_runs: int = RUN_BLOCK, curves: bool = True) -> StudyStats:
        """The reductions of ``res``, which holds runs ``first_run`` .. of ``res.scenario`` (a whole
        number of its blocks, or the whole study); without ``curves``, no per-instant sums (a sweep
        tabulates its points, it draws no rms curve)."""
        scen = res.scenario
        runs = res.err_alt_m.shape[1]
        errs = (res.err_alt_m, res.err_vz_mps)
        stds = (res.alt_std_m, res.vz_std_mps)
        windows = {w: WindowStats.of(errs, stds, m) if m.any() else None
                   for w, m in window_masks(res.t_s, scen).items()}
        blocks = [(lo - first_run, hi - first_run) for lo, hi in run_blocks(scen.runs, block_runs)
                  if first_run <= lo and hi <= first_run + runs]
        if sum(hi - lo for lo, hi in blocks) != runs:
            raise ValueError(f"runs {first_run}..{first_run + runs - 1} are not whole blocks of "
                             f"{block_runs} runs of a study of {scen.runs}")
        sq_blocks = tuple(np.stack([np.sum(e[:, lo:hi] * e[:, lo:hi], axis=1) for e in errs], axis=-1)
                          for lo, hi in blocks) if curves else ()
        return cls(scenario=scen, names=res.names, t_s=res.t_s, first_run=first_run, runs=runs,
                   windows=windows, sq_blocks=sq_blocks, baro_t_s=res.baro_t_s,
                   baro_err_run0_m=res.baro_err_run0_m, loop_run0=res.loop_run0, counters=res.counters,
                   exact_var=res.exact_var, exact_note=res.exact_note, wall_s=res.wall_s)

    # ------------------------------------------------------------------ figures
    def summary(self) -> dict[str, Any]:
        """The table (:func:`summarize`) of this study's rows against its reference row."""
        sc = self.scenario
        return summarize(self.names, self.windows, sc.reference_row, sc.confidence)

    def nees(self) -> dict[str, dict[str, dict[str, float] | None]]:
        """Mean normalized squared error e²/σ² per row and window (whole, gps, outage) after settling:
        1.0 for an honest 1σ (SPEC §6 [A]); None for a window without samples."""
        out: dict[str, dict[str, dict[str, float] | None]] = {}
        for r, name in enumerate(self.names):
            out[name] = {}
            for w in STAT_WINDOWS:
                ws = self.windows[w]
                out[name][w] = None if ws is None else {
                    "altitude": float(np.mean(ws.nees[r, :, 0])), "velocity": float(np.mean(ws.nees[r, :, 1]))}
        return out

    def exact_summary(self) -> dict[str, Any]:
        """Per row with an exact variance: per window and quantity, the exact rms, the Monte Carlo rms,
        their ratio and the confidence interval of that ratio (from the per-run mean squares)."""
        out: dict[str, Any] = {}
        masks = window_masks(self.t_s, self.scenario)
        for name, variances in self.exact_var.items():
            r = self.names.index(name)
            entry: dict[str, Any] = {}
            for w in STAT_WINDOWS:
                ws = self.windows[w]
                if ws is None:
                    entry[w] = None
                    continue
                entry[w] = {}
                for i, ((q, _), var) in enumerate(zip(QUANTITIES, variances, strict=True)):
                    exact_ms = float(np.mean(var[masks[w]]))
                    m, lo, hi = mean_ci(ws.ms[r, :, i], self.scenario.confidence)
                    entry[w][q] = {
                        "exact_rms": math.sqrt(exact_ms),
                        "mc_rms": math.sqrt(m),
                        "ratio": math.sqrt(m / exact_ms),
                        "ratio_ci": [math.sqrt(max(lo, 0.0) / exact_ms), math.sqrt(hi / exact_ms)],
                    }
            out[name] = entry
        return out

    def rms_over_runs(self) -> tuple[np.ndarray, np.ndarray]:
        """rms over runs at each instant (Figs. 5-7): altitude and velocity, (rows, times)."""
        if not self.sq_blocks:
            raise ValueError("these statistics were reduced without the per-instant sums (curves=False)")
        total = functools.reduce(np.add, self.sq_blocks)  # block by block, in run order
        ms = total / self.runs
        return np.sqrt(ms[..., 0]), np.sqrt(ms[..., 1])


def summarize(names: Sequence[str], windows: dict[str, WindowStats | None], reference: str,
              level: float) -> dict[str, Any]:
    """The table as a mapping: {row: {window: {quantity: {max, min, rms}}, "improvement": ...}}: max / min
    / rms over all runs and instants of each window, and the paired improvement over the ``reference``
    row at confidence ``level`` (hilnav.study.table); a window without an instant is None."""
    if reference not in names:
        raise ValueError(f"reference row {reference!r} is not among the rows {list(names)}")
    ref = list(names).index(reference)
    out: dict[str, Any] = {}
    for r, name in enumerate(names):
        entry: dict[str, Any] = {}
        improvement: dict[str, Any] = {}
        for w in WINDOWS:
            ws = windows[w]
            if ws is None:
                entry[w] = improvement[w] = None
                continue
            entry[w] = {q: ws.error_stats(r, i) for i, (q, _) in enumerate(QUANTITIES)}
            improvement[w] = {q: paired_improvement(ws.per_run_rms(ref, i), ws.per_run_rms(r, i), level)
                              for i, (q, _) in enumerate(QUANTITIES)}
        entry["improvement"] = improvement
        out[name] = entry
    return out


def _in_study_order(names: Sequence[str], exact_var: dict[str, Any]) -> dict[str, Any]:
    """The exact variances in the order the whole study gives them: the optimum's, then the rows'."""
    return dict(sorted(exact_var.items(), key=lambda kv: (kv[0] != OPTIMUM_ROW, names.index(kv[0]))))


def _merge_windows(parts: Sequence[StudyStats], axis: int) -> dict[str, WindowStats | None]:
    out: dict[str, WindowStats | None] = {}
    for w in STAT_WINDOWS:
        got = [p.windows[w] for p in parts]
        out[w] = None if got[0] is None else WindowStats.merge([g for g in got if g is not None], axis)
    return out


def merge_rows(parts: Sequence[StudyStats]) -> StudyStats:
    """Groups of rows of the same runs (in row order) as one."""
    first = parts[0]
    counters: dict[str, dict[str, int]] = {}
    exact_var: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for p in parts:
        counters.update(p.counters)
        exact_var.update(p.exact_var)
    names = tuple(n for p in parts for n in p.names)
    return dataclasses.replace(
        first, names=names, windows=_merge_windows(parts, 0),
        sq_blocks=tuple(np.concatenate(b, axis=0) for b in zip(*(p.sq_blocks for p in parts), strict=True)),
        loop_run0=np.concatenate([p.loop_run0 for p in parts], axis=0), counters=counters,
        exact_var=_in_study_order(names, exact_var),
        wall_s=sum(p.wall_s for p in parts))


def merge_runs(scen: Scenario, parts: Sequence[StudyStats]) -> StudyStats:
    """Consecutive blocks of runs (in run order, the first holding run 0) as one: per-run values side by
    side, extremes combined, the per-block sums kept, counters summed, run 0's records and the exact
    variances of the first."""
    first = parts[0]
    counters = {row: {key: sum(p.counters[row][key] for p in parts) for key in c} for row, c in first.counters.items()}
    return dataclasses.replace(
        first, scenario=scen, first_run=0, runs=sum(p.runs for p in parts), windows=_merge_windows(parts, 1),
        sq_blocks=tuple(b for p in parts for b in p.sq_blocks), counters=counters,
        wall_s=sum(p.wall_s for p in parts))


__all__ = ["MIN_BLOCK_RUNS", "RUN_BLOCK", "STAT_WINDOWS", "StudyStats", "WindowStats", "merge_rows", "merge_runs",
           "run_blocks", "summarize", "window_masks"]
