"""Outputs of ``hilnav evaluate`` besides its JSON: a CSV of the figures and the plots.

CSV: one row per log, window and estimate (each mode, ``autopilot``, ``baro_offset``,
``baro_derivative``): ``log, start_s, end_s, n, estimate, alt_rms_m, vz_rms_mps, alt_ratio, vz_ratio,
error``; empty cells are missing values. Plots (``--plot DIR``): ``<log>_<start>.png`` per window, the
altitude error of each estimate against the removed GPS fixes, and ``ratios.png``, the summary's
ratios as a bar chart (1 = the baseline).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hilnav.replay.evaluate import LogResult

COLUMNS = ("log", "start_s", "end_s", "n", "estimate", "alt_rms_m", "vz_rms_mps", "alt_ratio", "vz_ratio", "error")


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return repr(v) if isinstance(v, float) else str(v)


def csv_rows(logs: Sequence[LogResult]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for lg in logs:
        for w in lg.windows:
            base_a = w.baselines["baro_offset"]["alt_rms_m"]
            base_v = w.baselines["baro_derivative"]["vz_rms_mps"]
            entries: list[tuple[str, dict[str, Any]]] = list(w.modes.items())
            if w.autopilot is not None:
                entries.append(("autopilot", w.autopilot))
            entries.append(("baro_offset", {"alt_rms_m": base_a}))
            entries.append(("baro_derivative", {"vz_rms_mps": base_v}))
            for name, e in entries:
                a, v = e.get("alt_rms_m"), e.get("vz_rms_mps")
                rows.append({
                    "log": lg.path, "start_s": w.start_s, "end_s": w.end_s, "n": w.n, "estimate": name,
                    "alt_rms_m": a, "vz_rms_mps": v,
                    "alt_ratio": a / base_a if a is not None and base_a else None,
                    "vz_ratio": v / base_v if v is not None and base_v else None,
                    "error": e.get("error"),
                })
    return rows


def write_csv(logs: Sequence[LogResult], path: str | Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in csv_rows(logs):
            w.writerow([_cell(row[c]) for c in COLUMNS])


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - the plot extra is part of the test install
        raise ImportError("--plot needs matplotlib: pip install 'hilnav[plot]'") from None
    return plt


def write_plots(logs: Sequence[LogResult], summ: dict[str, dict[str, Any]], directory: str | Path) -> list[Path]:
    """Per-window error traces and the ratio bar chart into ``directory`` (created); the files written."""
    plt = _pyplot()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for lg in logs:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(lg.path).stem)
        for w in lg.windows:
            fig, ax = plt.subplots(figsize=(8, 4))
            for i, (name, err) in enumerate(w.errors_m.items()):
                style = {"baro_offset": ("k", ":"), "autopilot": ("C7", "--")}.get(name, (f"C{i}", "-"))
                ax.plot(w.ref_t_s, err, color=style[0], ls=style[1], lw=1.0, label=name)
            ax.axhline(0.0, color="0.5", lw=0.5)
            ax.set_xlabel("time from log start (s)")
            ax.set_ylabel("altitude − removed GPS (m)")
            ax.set_title(f"{Path(lg.path).name}: GPS removed {w.start_s:.1f}–{w.end_s:.1f} s")
            ax.grid(True, lw=0.3)
            ax.legend(fontsize=7, ncol=3)
            fig.tight_layout()
            p = out / f"{stem}_{w.start_s:.0f}.png"
            fig.savefig(p, dpi=100)
            plt.close(fig)
            written.append(p)
    names = [n for n, s in summ.items() if s["alt_ratio"] is not None or s["vz_ratio"] is not None]
    fig, ax = plt.subplots(figsize=(8, 4))
    x = range(len(names))
    ax.bar([i - 0.2 for i in x], [summ[n]["alt_ratio"] or 0.0 for n in names], 0.4,
           label="altitude ÷ baro+offset")
    ax.bar([i + 0.2 for i in x], [summ[n]["vz_ratio"] or 0.0 for n in names], 0.4,
           label="vertical velocity ÷ baro derivative")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(list(x), names)
    ax.set_ylabel("geometric mean of rms ratios")
    ax.set_title(f"hilnav evaluate: {len(logs)} logs, {sum(len(lg.windows) for lg in logs)} windows")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", lw=0.3)
    fig.tight_layout()
    p = out / "ratios.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)
    return written


__all__ = ["COLUMNS", "csv_rows", "write_csv", "write_plots"]
