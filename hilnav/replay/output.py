"""Replay outputs: a CSV time series, a JSON report of the error statistics, a plot.

CSV: one row per IMU step of the navigation solution. Columns: ``t_s`` (the log's own clock),
``t_log_s`` (seconds from the log start), ``outage`` (1 inside a window); per mode ``<mode>_alt_m``,
``<mode>_alt_std_m``, ``<mode>_vz_down_mps``, ``<mode>_vz_std_mps``, ``<mode>_gps_valid``;
``gps_alt_msl_m`` and ``gps_vz_down_mps`` on the row of each valid fix (fed or removed; empty
elsewhere), ``gps_removed``; ``baro_alt_m`` on the row of each baro sample as the log gives it and
``baro_aligned_m`` (the estimator's datum applied); ``ap_alt_m`` and ``ap_vz_down_mps``, the
autopilot's estimate interpolated. Empty cells are missing values.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.configload import to_mapping
from hilnav.errstats import clean_json
from hilnav.replay.run import ReplayResult


def _grid(res: ReplayResult) -> np.ndarray:
    first = next(iter(res.modes.values()))
    return first.t_s


def _rows_at(grid: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the first row at or after each time (-1 beyond the grid)."""
    idx = np.searchsorted(grid, times, side="left")
    idx[idx >= grid.size] = -1
    return idx


def write_csv(res: ReplayResult, path: str | Path) -> None:
    grid = _grid(res)
    n = grid.size
    cols: dict[str, np.ndarray] = {"t_s": grid, "t_log_s": grid - res.t0_s}
    outage = np.zeros(n)
    for a, b in res.windows_s:
        outage[(grid >= a) & (grid < b)] = 1
    cols["outage"] = outage
    for name, mr in res.modes.items():
        same = mr.t_s.size == n and np.array_equal(mr.t_s, grid)
        for key, arr in (
            ("alt_m", mr.alt_m),
            ("alt_std_m", mr.alt_std_m),
            ("vz_down_mps", mr.vz_down_mps),
            ("vz_std_mps", mr.vz_std_mps),
            ("gps_valid", mr.gps_valid.astype(float)),
        ):
            cols[f"{name}_{key}"] = arr if same else np.interp(grid, mr.t_s, arr, left=np.nan, right=np.nan)
    for key in ("gps_alt_msl_m", "gps_vz_down_mps", "gps_removed", "baro_alt_m", "baro_aligned_m"):
        cols[key] = np.full(n, np.nan)
    for fixes, removed in ((res.gps_fed, 0.0), (res.gps_removed, 1.0)):
        valid = [f for f in fixes if f.valid]
        rows = _rows_at(grid, np.array([f.t_s for f in valid], dtype=float))
        for f, r in zip(valid, rows):
            if r >= 0:
                cols["gps_alt_msl_m"][r] = f.alt_msl_m
                cols["gps_vz_down_mps"][r] = f.vz_down_mps
                cols["gps_removed"][r] = removed
    rows = _rows_at(grid, np.array([b.t_s for b in res.baro], dtype=float))
    first = next(iter(res.modes.values()))
    for bs, r in zip(res.baro, rows):
        if r >= 0:
            cols["baro_alt_m"][r] = bs.alt_m
            if first.t_s.size == n:
                cols["baro_aligned_m"][r] = first.baro_alt_m[r]
    ref = res.log.reference
    if ref is not None:
        cols["ap_alt_m"], cols["ap_vz_down_mps"] = ref.at(grid)
    else:
        cols["ap_alt_m"] = cols["ap_vz_down_mps"] = np.full(n, np.nan)
    names = list(cols)
    table = np.column_stack([cols[k] for k in names])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in table.tolist():
            w.writerow(["" if not math.isfinite(v) else repr(v) for v in row])


def report(res: ReplayResult) -> dict[str, Any]:
    """The JSON report: the log, the settings, the statistics and the speed."""
    log = res.log
    s = res.settings
    return clean_json(
        {
            "log": {
                "path": log.path,
                "format": log.format,
                "start_s": res.t0_s,
                "duration_s": res.duration_s,
                "first_fix_s": None if log.first_fix_t_s is None else log.first_fix_t_s - res.t0_s,
                "samples_fed": res.samples_fed,
                "gps_removed": len(res.gps_removed),
                "rates_hz": log.rates_hz,
                "counters": log.counters,
                "notes": log.notes,
                "reference": None if log.reference is None else log.reference.name,
            },
            "settings": {
                "modes": list(s.mode_list),
                "outages_s": [list(w) for w in s.outages],
                "outage_origin": "first valid GPS fix" if s.outage_origin == "gps" else "log start",
                "windows_from_log_start_s": [[a - res.t0_s, b - res.t0_s] for a, b in res.windows_s],
                "from_s": s.t_from_s,
                "to_s": s.t_to_s,
                "nav": to_mapping(s.nav),
            },
            "modes": res.stats["modes"],
            "autopilot": res.stats["autopilot"],
            "speed": {"load_s": res.load_s, "replay_s": res.wall_s, "x_real_time": res.x_real_time},
        }
    )


def write_json(res: ReplayResult, path: str | Path) -> None:
    Path(path).write_text(json.dumps(report(res), indent=2, sort_keys=False) + "\n")


def write_plot(res: ReplayResult, path: str | Path) -> None:
    """Altitude, vertical velocity and altitude error against GPS, outages shaded."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - the plot extra is part of the test install
        raise ImportError("--plot needs matplotlib: pip install 'hilnav[plot]'") from None
    t0 = res.t0_s
    fig, (ax_h, ax_v, ax_e) = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for ax in (ax_h, ax_v, ax_e):
        for a, b in res.windows_s:
            ax.axvspan(a - t0, b - t0, color="0.85", zorder=0)
        ax.grid(True, lw=0.3)
    fed = [f for f in res.gps_fed if f.valid]
    rem = [f for f in res.gps_removed if f.valid]
    for fixes, label, style in ((fed, "GPS", "."), (rem, "GPS removed", "x")):
        if fixes:
            t = np.array([f.t_s for f in fixes]) - t0
            ax_h.plot(t, [f.alt_msl_m for f in fixes], style, ms=3, color="k", label=label)
            ax_v.plot(t, [f.vz_down_mps for f in fixes], style, ms=3, color="k", label=label)
    first = next(iter(res.modes.values()))
    if first.t_s.size:
        ax_h.plot(first.t_s - t0, first.baro_alt_m, color="0.6", lw=0.5, label="baro (aligned)")
    ref = res.log.reference
    if ref is not None:
        ax_h.plot(ref.t_s - t0, ref.alt_m, color="C7", lw=1.2, ls="--", label=f"autopilot ({ref.name})")
        ax_v.plot(ref.t_s - t0, ref.vz_down_mps, color="C7", lw=1.2, ls="--", label="autopilot")
    gt = np.array([f.t_s for f in fed + rem])
    order = np.argsort(gt)
    galt = np.array([f.alt_msl_m for f in fed + rem])[order]
    gt = gt[order]
    for i, (name, mr) in enumerate(res.modes.items()):
        c = f"C{i}"
        ax_h.plot(mr.t_s - t0, mr.alt_m, color=c, lw=0.9, label=name)
        ax_v.plot(mr.t_s - t0, mr.vz_down_mps, color=c, lw=0.9, label=name)
        if gt.size:
            ea, _ = mr.at(gt)
            ax_e.plot(gt - t0, ea - galt, color=c, lw=0.9, label=name)
    if ref is not None and gt.size:
        ra, _ = ref.at(gt)
        ax_e.plot(gt - t0, ra - galt, color="C7", lw=1.0, ls="--", label="autopilot")
    if galt.size:
        # before the first fix the estimate has no AMSL datum yet: keep the axis on the flight
        lo, hi = float(np.min(galt)), float(np.max(galt))
        pad = max(2.0, 0.15 * (hi - lo))
        ax_h.set_ylim(lo - pad, hi + pad)
    ax_h.set_ylabel("altitude AMSL (m)")
    ax_v.set_ylabel("vertical velocity, down (m/s)")
    ax_e.set_ylabel("altitude − GPS (m)")
    ax_e.set_xlabel("time from log start (s); grey: GPS outages")
    ax_h.set_title(f"hilnav replay of {Path(res.log.path).name} ({res.log.format})")
    ax_h.legend(fontsize=7, ncol=4, loc="best")
    ax_v.legend(fontsize=7, ncol=4, loc="best")
    ax_e.legend(fontsize=7, ncol=4, loc="best")
    # the alignment and datum transients would dwarf the outage errors: limit the error axis
    if gt.size:
        errs = []
        for mr in res.modes.values():
            ea, _ = mr.at(gt)
            e = (ea - galt)[np.isfinite(ea - galt)]
            if e.size:
                errs.append(np.percentile(np.abs(e), 99))
        if errs:
            lim = max(1.0, 1.5 * max(errs))
            ax_e.set_ylim(-lim, lim)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["report", "write_csv", "write_json", "write_plot"]
