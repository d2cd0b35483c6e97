"""The arithmetic of the study's figures (the table itself: hilnav.study.stats.StudyStats.summary): Table
2-like max / min / rms per row, paired improvements with confidence intervals.

Errors are estimate minus truth, altitude in m and vertical velocity *up* in m/s (the paper tabulates the
down velocity, whose error is the negative: its max is our -min). max / min are extremes over all runs
and sampled times, rms is over all of them (SPEC §7). The improvement of a row over the reference row
is paired: per run, the reference's rms minus the row's rms (the same draws went into both), and its
mean with a Student-t interval over runs, mean ± t·sd/sqrt(N). Positive = the row is better.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

QUANTITIES: tuple[tuple[str, str], ...] = (
    ("altitude_m", "altitude (m)"),
    ("velocity_mps", "velocity up (m/s)"),
)
WINDOWS: tuple[str, ...] = ("whole", "outage")


def _t_abs_cdf(t: float, dof: int) -> float:
    """P(|T| < t) for Student's t with integer ``dof`` (Abramowitz & Stegun 26.7.3 / 26.7.4, exact)."""
    theta = math.atan(t / math.sqrt(dof))
    c2 = math.cos(theta) ** 2
    s = math.sin(theta)
    if dof % 2 == 1:
        total, term = 0.0, math.cos(theta)
        if dof > 1:
            total = term
            for k in range(3, dof - 1, 2):
                term *= c2 * (k - 1) / k
                total += term
        return 2.0 / math.pi * (theta + s * total)
    total, term = 1.0, 1.0
    for k in range(2, dof - 1, 2):
        term *= c2 * (k - 1) / k
        total += term
    return s * total


@functools.lru_cache(maxsize=64)
def t_quantile(p: float, dof: int) -> float:
    """The ``p`` quantile (0.5 < p < 1) of Student's t with integer ``dof`` >= 1, by bisection of the CDF;
    kept per (p, dof): a CDF costs ``dof`` terms, and a table asks for the same quantile once per row,
    window and quantity (at 10⁵ runs, seconds each)."""
    if not 0.5 < p < 1.0:
        raise ValueError(f"t_quantile needs 0.5 < p < 1, got {p}")
    if dof < 1:
        raise ValueError(f"t_quantile needs dof >= 1, got {dof}")
    target = 2.0 * p - 1.0
    lo, hi = 0.0, 1.0
    while _t_abs_cdf(hi, dof) < target:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _t_abs_cdf(mid, dof) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_ci(x: Sequence[float] | np.ndarray, level: float) -> tuple[float, float, float]:
    """(mean, low, high): the two-sided Student-t confidence interval of the mean of ``x`` at ``level``."""
    a = np.asarray(x, dtype=float)
    n = a.size
    if n < 2:
        raise ValueError(f"a confidence interval needs at least 2 values, got {n}")
    m = float(a.mean())
    half = t_quantile(0.5 + level / 2.0, n - 1) * float(a.std(ddof=1)) / math.sqrt(n)
    return m, m - half, m + half


def window_mask(
    t_s: np.ndarray, windows: Sequence[tuple[float, float]] | None, settle_s: float
) -> np.ndarray:
    """Sampled times after ``settle_s`` and, if ``windows`` is given, inside one of them ([start, end))."""
    t = np.asarray(t_s, dtype=float)
    mask = t >= settle_s
    if windows is not None:
        inside = np.zeros(t.shape, dtype=bool)
        for start_s, end_s in windows:
            inside |= (t >= start_s) & (t < end_s)
        mask &= inside
    return mask


def paired_improvement(ref_rms: np.ndarray, row_rms: np.ndarray, level: float) -> dict[str, float]:
    """Per-run rms of the reference minus the row's: mean, CI, and the same relative to the reference's mean.

    ``runs_better`` counts the runs in which the row's rms is below the reference's.
    """
    d = np.asarray(ref_rms, dtype=float) - np.asarray(row_rms, dtype=float)
    m, lo, hi = mean_ci(d, level)
    ref_mean = float(np.mean(ref_rms))
    scale = 100.0 / ref_mean if ref_mean > 0 else math.nan
    return {
        "mean": m,
        "ci_low": lo,
        "ci_high": hi,
        "pct": m * scale,
        "pct_ci_low": lo * scale,
        "pct_ci_high": hi * scale,
        "runs_better": int(np.sum(d > 0)),
    }


def _fmt(x: float, width: int = 7) -> str:
    return f"{x:{width}.3f}" if math.isfinite(x) else f"{'-':>{width}}"


def format_table(modes: dict[str, Any], reference: str, level: float) -> str:
    """The table as text, Table 2 style, one block per window."""
    lines: list[str] = []
    nw = max([14, *(len(n) for n in modes)])
    for w in WINDOWS:
        lines.append(f"{w}:")
        head = f"  {'row':<{nw}}"
        for _, label in QUANTITIES:
            head += f" | {label:^26}"
        head += f" | rms improvement over {reference} ({level:.0%} CI)"
        lines.append(head)
        sub = f"  {'':<{nw}}" + (" | " + f"{'max':>8}{'min':>9}{'rms':>9}") * len(QUANTITIES) + " |"
        lines.append(sub)
        for name, entry in modes.items():
            stats = entry[w]
            if stats is None:
                lines.append(f"  {name:<{nw}} | (no samples in this window)")
                continue
            line = f"  {name:<{nw}}"
            for q, _ in QUANTITIES:
                s = stats[q]
                line += f" | {_fmt(s['max'], 8)}{_fmt(s['min'], 9)}{_fmt(s['rms'], 9)}"
            imps = []
            for q, _ in QUANTITIES:
                imp = entry["improvement"][w][q]
                imps.append(f"{imp['pct']:+6.1f}% [{imp['pct_ci_low']:+.1f}, {imp['pct_ci_high']:+.1f}]")
            line += " | alt " + imps[0] + "  vel " + imps[1]
            lines.append(line)
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def excess_over(modes: dict[str, Any], refs: Sequence[str]) -> dict[str, Any]:
    """rms of each row over that of each reference row present, minus 1, in % per window and quantity
    ({row: {ref: {window: {quantity: pct}}}}): how far a row is from hilnav's ``kalman`` mode and from
    the exact ``optimum`` (issue 14). Positive = the row's error is larger."""
    out: dict[str, Any] = {}
    present = [r for r in refs if r in modes]
    for name, entry in modes.items():
        out[name] = {}
        for ref in present:
            out[name][ref] = {}
            for w in WINDOWS:
                a, b = entry[w], modes[ref][w]
                out[name][ref][w] = None if a is None or b is None else {
                    q: 100.0 * (a[q]["rms"] / b[q]["rms"] - 1.0) if b[q]["rms"] > 0 else math.nan
                    for q, _ in QUANTITIES
                }
    return out


def format_extras(report: dict[str, Any]) -> str:
    """The study's checks beside Table 2 (issue 14): the filter's noise model against the truth, the
    refused rows, the exact rms against the Monte Carlo one, the distance to kalman and to the optimum,
    and the NEES per window."""
    lines: list[str] = []
    mismatch = report.get("model_mismatch") or []
    if mismatch:
        lines.append("filter noise model differs from the truth's ([nav] set on purpose):")
        lines.extend(f"  {m}" for m in mismatch)
    else:
        lines.append("filter noise model: the truth's ([errors] and [rates]) in every row")
    refused = report.get("refused") or []
    for name, why in refused:
        lines.append(f"refused row {name}: {why}")
    if report.get("exact_note"):
        lines.append(f"no exact rows: {report['exact_note']}")
    exact = report.get("exact") or {}
    if exact:
        level = report.get("confidence", 0.95)
        lines.append("")
        lines.append("exact rms (covariance recursion of the closed loop with the true noise; optimum: its own P) "
                     f"against the Monte Carlo rms, ratio ({level:.0%} CI"
                     + ("; the intervals assume independent runs: conservative under stratified sampling"
                        if report.get("sampling") == "stratified" else "") + "):")
        for name, entry in exact.items():
            for w in ("whole", "outage"):
                e = entry.get(w)
                if e is None:
                    continue
                cells = []
                for q, label in (("altitude_m", "alt"), ("velocity_mps", "vel")):
                    c = e[q]
                    cells.append(f"{label} {c['exact_rms']:.4f} / {c['mc_rms']:.4f} "
                                 f"({c['ratio']:.3f} [{c['ratio_ci'][0]:.3f}, {c['ratio_ci'][1]:.3f}])")
                lines.append(f"  {name:<18} {w:<7} " + "   ".join(cells))
    rel = report.get("excess") or {}
    refs = sorted({ref for v in rel.values() for ref in v}, key=lambda r: (r != "kalman", r))
    if refs:
        lines.append("")
        lines.append("rms over " + " and over ".join(refs) + " (rms / rms_ref - 1): whole alt, outage alt, outage vel")
        for name, per_ref in rel.items():
            cells = []
            for ref in refs:
                d = per_ref[ref]
                vals = [d["whole"]["altitude_m"] if d["whole"] else math.nan,
                        d["outage"]["altitude_m"] if d["outage"] else math.nan,
                        d["outage"]["velocity_mps"] if d["outage"] else math.nan]
                cells.append(f"{ref}: " + " ".join(f"{v:+7.1f}%" for v in vals))
            lines.append(f"  {name:<18} " + "   ".join(cells))
    nees = report.get("nees") or {}
    if nees:
        lines.append("")
        lines.append("NEES e²/σ² per window (1 = honest 1σ): alt / vel")
        for name, per in nees.items():
            cells = []
            for w in ("whole", "gps", "outage"):
                v = per.get(w)
                cells.append(f"{w} " + ("-" if v is None else f"{v['altitude']:.2f} / {v['velocity']:.2f}"))
            lines.append(f"  {name:<18} " + "   ".join(cells))
    return "\n".join(lines) + "\n"
