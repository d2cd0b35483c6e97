"""The Allan deviation figure of ``hilnav calibrate --plot`` (matplotlib, the ``plot`` extra).

Drawn as the field draws it: log-log axes, one curve per axis with its confidence band, and the
fitted read-out lines: the -1/2 white-noise line (its value at τ = 1 s is N), the flat bias-instability
line at 0.664 B, the +1/2 rate-random-walk line (its value at τ = 3 s is K); for the baro the fitted
white and Gauss–Markov parts and their sum.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hilnav.calib.allan import BIAS_INSTABILITY_FACTOR, AllanCurve, TermFit
from hilnav.calib.identify import AxisReport, NoiseReport


def _band(ax: Any, c: AllanCurve, label: str, color: str, scale: float = 1.0) -> None:
    ax.loglog(c.taus_s, c.adev * scale, "o-", ms=3, lw=1.2, color=color, label=label)
    ax.fill_between(c.taus_s, c.adev_lo * scale, c.adev_hi * scale, color=color, alpha=0.15, lw=0)


def _readout_lines(ax: Any, a: AxisReport, color: str, scale: float = 1.0) -> None:
    tau = a.curve.taus_s
    span = np.logspace(np.log10(tau[0]), np.log10(tau[-1]), 50)
    if a.white.resolved:
        ax.loglog(span, a.white.value / np.sqrt(span) * scale, "--", color=color, lw=0.8)
    b = a.bias_instability
    if b.resolved:
        ax.loglog(span, np.full_like(span, BIAS_INSTABILITY_FACTOR * b.value * scale), ":", color=color, lw=0.8)
    k = a.rate_random_walk
    if k.resolved:
        ax.loglog(span, k.value * np.sqrt(span / 3.0) * scale, "-.", color=color, lw=0.8)


def _fit_lines(ax: Any, c: AllanCurve, fit: TermFit, scale: float = 1.0) -> None:
    span = np.logspace(np.log10(c.taus_s[0]), np.log10(c.taus_s[-1]), 80)
    styles = {"white": ("--", "white"), "flicker": (":", "flicker floor"), "rrw": ("-.", "rate random walk"),
              "gm": ((0, (5, 2, 1, 2)), "Gauss–Markov bias")}
    for term in fit.terms:
        part = fit.model_adev(span, c.rate_hz, term) * scale
        if np.any(part > 0):
            style, name = styles[term]
            ax.loglog(span, part, linestyle=style, color="k", lw=0.9, label=f"fit: {name}")
    ax.loglog(span, fit.model_adev(span, c.rate_hz) * scale, "-", color="k", lw=1.4, label="fit: sum")


def plot_report(report: NoiseReport, path: str | Path) -> Path:
    """Write the figure to ``path`` (format from the suffix: .png, .svg, .pdf) and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [p for p in ("accel", "gyro", "baro", "gps") if
              (p in ("accel", "gyro") and report.imu is not None) or
              (p == "baro" and report.baro is not None) or (p == "gps" and report.gps is not None)]
    if not panels:
        raise ValueError("nothing to plot: the report has no sensor data")
    cols = 2 if len(panels) > 1 else 1
    rows = (len(panels) + 1) // 2
    fig, axes = plt.subplots(rows, cols, figsize=(6.4 * cols, 4.6 * rows), squeeze=False)
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    pct = f"{100 * report.confidence:.0f} %"
    for ax, panel in zip(axes.ravel(), panels):
        if panel == "accel" and report.imu is not None:
            for a, color in zip((*report.imu.accel, report.imu.vertical), colors):
                _band(ax, a.curve, a.name, color)
                _readout_lines(ax, a, color)
            _fit_lines(ax, report.imu.vertical.curve, report.imu.vertical_fit.fit)
            ax.set_ylabel("Allan deviation (m/s²)")
            ax.set_title("accelerometer: -1/2 white (N at τ=1 s), flat 0.664·B, +1/2 K")
        elif panel == "gyro" and report.imu is not None:
            deg = 180.0 / np.pi * 3600.0
            for a, color in zip(report.imu.gyro, colors):
                _band(ax, a.curve, a.name, color, deg)
                _readout_lines(ax, a, color, deg)
            ax.set_ylabel("Allan deviation (deg/h)")
            ax.set_title("gyro: -1/2 ARW, flat bias instability, +1/2 RRW")
        elif panel == "baro" and report.baro is not None:
            _band(ax, report.baro.curve, "baro altitude", colors[0])
            _fit_lines(ax, report.baro.curve, report.baro.estimate.fit)
            ax.set_ylabel("Allan deviation (m)")
            ax.set_title("baro: white noise + Gauss–Markov bias (SPEC §3)")
        elif panel == "gps" and report.gps is not None:
            g = report.gps
            _band(ax, g.alt_curve, "GPS altitude (m)", colors[0])
            ax.loglog(g.alt_curve.taus_s, g.alt_noise_m.value / np.sqrt(g.alt_curve.taus_s / g.alt_curve.taus_s[0]),
                      "--", color=colors[0], lw=0.8, label="white per fix")
            if g.vz_curve is not None and g.vz_noise_mps is not None:
                _band(ax, g.vz_curve, "GPS vertical velocity (m/s)", colors[1])
                ax.loglog(g.vz_curve.taus_s,
                          g.vz_noise_mps.value / np.sqrt(g.vz_curve.taus_s / g.vz_curve.taus_s[0]),
                          "--", color=colors[1], lw=0.8)
            ax.set_ylabel("Allan deviation")
            ax.set_title("GPS: white noise per fix")
        ax.set_xlabel("averaging time τ (s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in axes.ravel()[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"hilnav calibrate: Allan deviation with {pct} intervals and fitted slopes", fontsize=11)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
