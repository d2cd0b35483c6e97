"""Figures of the study (paper Figs. 3 and 5-7), with matplotlib (the optional extra ``plot``).

* ``profile.png`` (Fig. 3): the truth altitude with run 0's baro altitude, the vertical velocity and
  run 0's baro error dh_B;
* ``rms_<row>.png`` (Figs. 5, 6): rms over runs versus time of one row against the reference row;
* ``rms_adaptive.png`` (Fig. 7): the adaptive rows (tanh/sinh modes) against each other;
* ``rms_all.png``: every row; ``sweep.png``: outage rms versus outage length;
* ``loop.png`` (Fig. 4): run 0's control signals u1, u2, u3 and the coefficients C1, C2, C3 in force
  over time, for the constant row and the adaptive rows (:func:`save_loop_figure`, shared with
  ``hilnav replay --preset paper-experiment --plot``, which also draws :func:`save_error_traces`, Fig. 8).
GPS outage windows are shaded in every time plot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.study.report import sweep_names
from hilnav.study.stats import StudyStats
from hilnav.study.table import QUANTITIES


def matplotlib_missing() -> str | None:
    """None when the figures can be drawn, else what to install."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return "--plot needs matplotlib: pip install 'hilnav[plot]'"
    return None


def _pyplot() -> Any:
    problem = matplotlib_missing()
    if problem:
        raise RuntimeError(problem)
    import matplotlib

    matplotlib.use("Agg")  # files only; never a window (CI, a headless board)
    import matplotlib.pyplot as plt

    return plt


def _shade(ax: Any, outages: Sequence[tuple[float, float]]) -> None:
    for i, (start_s, end_s) in enumerate(outages):
        ax.axvspan(start_s, end_s, color="0.85", zorder=0, label="GPS outage" if i == 0 else None)


def _rms_figure(plt: Any, res: StudyStats, rows: Sequence[str], title: str, path: Path) -> Path:
    rms_alt, rms_vz = res.rms_over_runs()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for ax, rms, label in zip(axes, (rms_alt, rms_vz), ("altitude error rms (m)", "velocity error rms (m/s)")):
        _shade(ax, res.scenario.outages)
        for name in rows:
            ax.plot(res.t_s, rms[res.names.index(name)], lw=1.0, label=name)
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[0].set_title(f"{title} ({res.scenario.runs} runs, seed {res.scenario.seed})")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_figures(res: StudyStats, outdir: str | Path) -> list[Path]:
    """Write the study's figures into ``outdir`` (created); returns the files written."""
    plt = _pyplot()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    sc = res.scenario
    written: list[Path] = []

    t_full = np.concatenate(([0.0], res.t_s))
    alt_full, vz_full, _ = sc.profile.truth(t_full)
    alt_b, _, _ = sc.profile.truth(res.baro_t_s)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 7.5))
    _shade(axes[0], sc.outages)
    axes[0].plot(res.baro_t_s, alt_b + res.baro_err_run0_m, ".", ms=1.0, color="tab:orange",
                 label="baro altitude (run 0)")
    axes[0].plot(t_full, alt_full, color="tab:blue", lw=1.2, label="truth")
    axes[0].set_ylabel("altitude (m)")
    axes[0].legend(loc="upper right", fontsize="small")
    axes[0].set_title("truth profile and baro-altimeter error (SPEC §7, Fig. 3 analogue)")
    _shade(axes[1], sc.outages)
    axes[1].plot(t_full, vz_full, color="tab:blue", lw=1.2)
    axes[1].set_ylabel("vertical velocity up (m/s)")
    _shade(axes[2], sc.outages)
    axes[2].plot(res.baro_t_s, res.baro_err_run0_m, lw=0.5, color="tab:orange")
    axes[2].set_ylabel("baro error dh_B (m)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    written.append(out / "profile.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    ref = sc.reference_row
    for name in res.names:
        if name != ref:
            written.append(_rms_figure(plt, res, [ref, name], f"rms error, {name} vs {ref}",
                                       out / f"rms_{name}.png"))
    adaptive = [r.name for r in sc.rows if r.nav.mode in ("tanh", "sinh")]
    if len(adaptive) >= 2:
        written.append(_rms_figure(plt, res, adaptive, "rms error of the adaptive laws",
                                   out / "rms_adaptive.png"))
    written.append(_rms_figure(plt, res, list(res.names), "rms error, every row", out / "rms_all.png"))
    shown = [r.name for r in sc.rows if r.nav.mode in ("constant", "tanh", "sinh") and r.name != "constant-designed"]
    traces = {name: res.loop_run0[res.names.index(name)] for name in shown}
    written.append(save_loop_figure(res.baro_t_s, traces, sc.outages, out / "loop.png",
                                    f"damping loop of run 0 (seed {sc.seed}), Fig. 4"))
    return written


def _save(plt: Any, fig: Any, path: str | Path) -> Path:
    """Lay out, write (creating the directory) and close a figure."""
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def save_loop_figure(t_s: np.ndarray, traces: dict[str, np.ndarray], outages: Sequence[tuple[float, float]],
                     path: str | Path, title: str) -> Path:
    """Fig. 4: u1 = C1·Dh, u2 = C2·Dh, u3 = C3·Dh (left) and C1, C2, C3 in force (right) over time.

    ``traces`` maps a name to an (n, 4) array of (Dh m, C1 1/s, C2 1/s², C3 1/s³) at the times ``t_s``
    (or to an (n, 5) array whose first column is its own time). Outages shaded."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, sharex=True, figsize=(11, 7.5))
    labels_u = ("u1 = C1·Dh (m/s)", "u2 = C2·Dh (m/s²)", "u3 = C3·Dh (m/s³)")
    labels_c = ("C1 in force (1/s)", "C2 in force (1/s²)", "C3 in force (1/s³)")
    for name, tr in traces.items():
        a = np.asarray(tr, dtype=float)
        t = a[:, 0] if a.shape[1] == 5 else np.asarray(t_s, dtype=float)
        cols = a[:, 1:] if a.shape[1] == 5 else a
        dh = cols[:, 0]
        for i in range(3):
            axes[i, 0].plot(t, cols[:, i + 1] * dh, lw=0.6, label=name)
            axes[i, 1].plot(t, cols[:, i + 1], lw=0.9, label=name)
    for i in range(3):
        for j, lab in enumerate((labels_u[i], labels_c[i])):
            ax = axes[i, j]
            _shade(ax, outages)
            ax.set_ylabel(lab, fontsize="small")
            ax.grid(True, alpha=0.3)
    axes[0, 1].legend(loc="upper right", fontsize="small")
    for j in range(2):
        axes[-1, j].set_xlabel("time (s)")
    fig.suptitle(title)
    return _save(plt, fig, path)


def save_error_traces(traces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                      outages: Sequence[tuple[float, float]], path: str | Path, title: str) -> Path:
    """Fig. 8: altitude and vertical-velocity error against the reference over time, one curve per name.

    ``traces`` maps a name to (t_s, altitude error m, velocity error m/s); outages shaded."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for name, (t, ea, ev) in traces.items():
        axes[0].plot(t, ea, lw=0.9, label=name)
        axes[1].plot(t, ev, lw=0.9, label=name)
    for ax, lab in zip(axes, ("altitude error (m)", "vertical velocity error, down (m/s)")):
        _shade(ax, outages)
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper left", fontsize="small")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    return _save(plt, fig, path)


def save_sweep_figure(points: list[dict[str, Any]], key: str, outdir: str | Path, runs: int) -> Path:
    """Outage rms of every row versus the swept value."""
    plt = _pyplot()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    names = sweep_names(points)
    lengths = [p["value"] for p in points]
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for ax, (q, label) in zip(axes, QUANTITIES):
        for name in names:
            # a refused point (an unstable gain set) is a gap in the curve
            vals = [p["modes"][name]["outage"][q]["rms"]
                    if name in p["modes"] and p["modes"][name]["outage"] else np.nan for p in points]
            ax.plot(lengths, vals, marker="o", ms=3, label=name)
        ax.set_ylabel(f"outage rms, {label}")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize="small")
    axes[0].set_title(f"error during GPS outages versus {key} ({runs} runs)")
    axes[-1].set_xlabel("length of each outage window (s)" if key == "outage_length_s" else key)
    fig.tight_layout()
    path = out / "sweep.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
