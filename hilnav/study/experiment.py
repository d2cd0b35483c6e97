"""The paper's experiment as a protocol for a recorded flight (SPEC §8, issue 14): ``--preset paper-experiment``.

The paper processed a recorded flight afterwards: 6 min of initialisation, then navigation with GPS
removed twice, for 11 s (839–850 s) and for 25 s (860–885 s), 10 s apart, with the gains of its Table 3
(the ``paper-experiment`` preset of :mod:`hilnav.presets`), and tabulated max / min / rms of the altitude
and velocity errors for the constant and the adaptive loop (Table 3). Here:

* the outages: two windows of :data:`OUTAGES_S` = (11, 25) s with :data:`GAP_S` = 10 s between them,
  starting at ``--outage-at`` (s from the log start) or, without it, placed automatically in flight:
  the first start, at least :data:`INIT_S` = 360 s after the first valid GPS fix, at which the whole
  46 s span qualifies as a window of ``hilnav evaluate`` (airborne, steady GPS before and in it, no GPS
  glitch: :func:`hilnav.replay.evaluate.window_ok`); a log with less GPS-aided flight before any such
  span gets the qualifying start with the longest initialisation it has, and a note says how long;
* the initialisation regime is what the log has before the first outage: the estimator's own
  alignment, then GPS-aided navigation from the first valid fix (the paper's 6 min, when the log has them);
* the errors are against the removed GPS fixes (what the paper could compare with), altitude m and
  vertical velocity down m/s; the adaptive mode is sinh (SPEC §5: Dmax = 1.25 m reproduces C1KF ≈ 0.031
  with sinh, against the paper's 0.035; with tanh the floored set of these gains is unstable).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.logdata import LogData, median_rate_hz
from hilnav.nav.config import NavConfig
from hilnav.replay.evaluate import PRE_S, START_STEP_S, Streams, takeoff_level_m, window_ok
from hilnav.replay.run import ReplayResult, cut, mode_config
from hilnav.study.plots import save_error_traces, save_loop_figure

#: the preset's name in hilnav.presets
PRESET = "paper-experiment"
#: the two outages (s) and the time between them (SPEC §8: 839–850 s and 860–885 s)
OUTAGES_S: tuple[float, float] = (11.0, 25.0)
GAP_S = 10.0
#: the paper's initialisation regime before navigation (SPEC §8: 6 min)
INIT_S = 360.0
#: the modes of Table 3: the constant loop and the adaptive one
MODES: tuple[str, str] = ("constant", "sinh")
#: the paper's Table 3 (SPEC §8), (max, min, rms); its velocity is the down velocity
PAPER_TABLE3: dict[str, dict[str, tuple[float, float, float]]] = {
    "constant": {"alt_m": (0.75, -0.95, 1.114), "vz_mps": (0.13, -0.35, 0.035)},
    "adaptive": {"alt_m": (1.38, -0.45, 0.32), "vz_mps": (0.05, -0.2, 0.025)},
}


def span_s() -> float:
    """Length of the protocol: first outage, gap, second outage."""
    return OUTAGES_S[0] + GAP_S + OUTAGES_S[1]


def windows_from(start_s: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The two outage windows starting at ``start_s``."""
    a = (start_s, start_s + OUTAGES_S[0])
    b0 = a[1] + GAP_S
    return a, (b0, b0 + OUTAGES_S[1])


def plan(log: LogData, t_from_s: float | None, t_to_s: float | None,
         outage_at_s: float | None) -> tuple[tuple[tuple[float, float], ...], list[str]]:
    """The two outage windows (s from the log start) and notes on how they were placed.

    ValueError (naming the option) when ``--outage-at`` does not fit the log or no span qualifies.
    """
    t0 = log.t0_s
    samples = cut(log.samples, t0, t_from_s, t_to_s)
    st = Streams.of(samples)
    if st.gps_t_s.size < 2 or st.baro_t_s.size < 2:
        raise ValueError(f"{log.path}: the paper-experiment protocol needs GPS fixes and baro samples "
                         "(the outages remove GPS and the errors are taken against it)")
    first_fix = float(st.gps_t_s[0])
    end = min(float(st.gps_t_s[-1]), float(st.baro_t_s[-1]))
    notes = []
    if outage_at_s is not None:
        start = t0 + outage_at_s
        if not (first_fix < start and start + span_s() <= end):
            raise ValueError(
                f"--outage-at {outage_at_s:g}: the two outages (11 s, 10 s gap, 25 s) must lie after the first "
                f"valid GPS fix ({first_fix - t0:.1f} s) and end before the last fix ({end - t0:.1f} s)")
        notes.append(f"outages placed by --outage-at at {outage_at_s:g} s")
    else:
        rate = median_rate_hz(st.gps_t_s.tolist())
        level = takeoff_level_m(st)
        starts = np.arange(first_fix + PRE_S, end - span_s() + 1e-9, START_STEP_S)
        good = [float(s) for s in starts if window_ok(st, s, s + span_s(), level, rate)]
        if not good:
            raise ValueError(
                f"{log.path}: no {span_s():g} s span in flight with steady GPS for the two outages "
                "(airborne, GPS at its rate, no glitch); place them with --outage-at S")
        late = [s for s in good if s - first_fix >= INIT_S]
        start = late[0] if late else good[-1]
        notes.append(f"outages placed automatically in flight at {start - t0:.1f} s (the whole {span_s():g} s "
                     "airborne with steady GPS)")
    notes.append(init_note(start - first_fix))
    w1, w2 = windows_from(start - t0)
    return (w1, w2), notes


def init_note(init_s: float) -> str:
    """What the initialisation regime was: ``init_s`` of GPS-aided navigation (after the estimator's own
    alignment) before the first outage, against the paper's INIT_S."""
    if init_s < INIT_S:
        return (f"initialisation: {init_s:.0f} s of GPS-aided navigation before the first outage, not the "
                f"paper's {INIT_S:.0f} s (the log has no more)")
    return (f"initialisation: {init_s:.0f} s of GPS-aided navigation before the first outage "
            f"(the paper's {INIT_S:.0f} s)")


def runnable_modes(nav: NavConfig, modes: Sequence[str]) -> tuple[tuple[str, ...], list[tuple[str, str]]]:
    """The modes whose config is accepted with these gains, and (mode, reason) for the refused ones (tanh
    with the experiment's outage set: its floored set is unstable). ValueError when none is left."""
    kept: list[str] = []
    refused: list[tuple[str, str]] = []
    for m in modes:
        try:
            mode_config(nav, m)
            kept.append(m)
        except ValueError as exc:
            refused.append((m, str(exc)))
    if not kept:
        raise ValueError("every mode is refused with these gains: " + "; ".join(f"{m}: {w}" for m, w in refused))
    return tuple(kept), refused


def table3(modes: dict[str, Any], refused: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
    """Table 3 from the replay report's ``modes`` (hilnav.replay.output.report; hilnav evaluate gives
    the same layout): per mode, the outage error statistics of both windows together and of each, beside
    the paper's; ``refused`` (mode, reason): the modes whose config these gains make unstable, as rows."""
    out: dict[str, Any] = {"modes": {}, "paper": {k: {q: dict(zip(("max", "min", "rms"), v)) for q, v in m.items()}
                                                 for k, m in PAPER_TABLE3.items()},
                           "refused": dict(refused)}
    for name, entry in modes.items():
        out["modes"][name] = {"both": entry["outage"], "windows": entry["windows"]}
    return out


#: what each mode is in Table 3's terms (tanh and sinh: the adaptive loop)
_KIND = {"constant": "constant", "kalman": "Kalman filter"}


def _cells(stats: dict[str, Any]) -> str:
    def one(d: dict[str, Any]) -> str:
        return " / ".join("   -  " if d.get(k) is None else f"{d[k]:6.3f}" for k in ("max", "min", "rms"))

    return f"{one(stats['alt_m'])}   {one(stats['vz_mps'])}"


def format_table3(tab: dict[str, Any]) -> str:
    """Table 3 as text: both outages together, then each, and the paper's figures."""
    lines = ["Table 3 (paper-experiment): error against the removed GPS fixes",
             f"  {'':<22} altitude m: max / min / rms     vz down m/s: max / min / rms"]
    for name, entry in tab["modes"].items():
        label = f"{name} ({_KIND.get(name, 'adaptive')})"
        lines.append(f"  {label:<22} {_cells(entry['both'])}   n={entry['both']['n']}")
    for name, why in tab.get("refused", {}).items():
        lines.append(f"  {name + ' (' + _KIND.get(name, 'adaptive') + ')':<22} refused: {why}")
    for kind, vals in tab["paper"].items():
        lines.append(f"  {'paper ' + kind:<22} {_cells({'alt_m': vals['alt_m'], 'vz_mps': vals['vz_mps']})}")
    for i, _ in enumerate(next(iter(tab["modes"].values()))["windows"] if tab["modes"] else ()):
        for name, entry in tab["modes"].items():
            w = entry["windows"][i]
            lines.append(f"  {name:<10} {w['start_s']:6.1f}-{w['end_s']:6.1f} s {_cells(w)}   n={w['n']}")
    return "\n".join(lines) + "\n"


def error_traces(res: ReplayResult, margin_s: float = 20.0) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Fig. 8: each mode's error against every valid fix (fed and removed) from ``margin_s`` before the
    first outage to ``margin_s`` after the last; times in s from the log start."""
    fixes = sorted((f for f in [*res.gps_fed, *res.gps_removed] if f.valid), key=lambda f: f.t_s)
    if not res.windows_s:
        return {}
    lo = res.windows_s[0][0] - margin_s
    hi = res.windows_s[-1][1] + margin_s
    sel = [f for f in fixes if lo <= f.t_s < hi]
    t = np.array([f.t_s for f in sel], dtype=float)
    alt = np.array([f.alt_msl_m for f in sel], dtype=float)
    vz = np.array([f.vz_down_mps for f in sel], dtype=float)
    out = {}
    for name, mr in res.modes.items():
        ea, ev = mr.at(t)
        out[name] = (t - res.t0_s, ea - alt, ev - vz)
    return out


def write_figures(res: ReplayResult, plot_path: str | Path) -> list[Path]:
    """Fig. 8 (error traces) and Fig. 4 (the loop) next to ``plot_path``: <stem>_fig8.png, <stem>_fig4.png."""
    p = Path(plot_path)
    stem = p.with_suffix("")
    windows = [(a - res.t0_s, b - res.t0_s) for a, b in res.windows_s]
    written = [save_error_traces(error_traces(res), windows, f"{stem}_fig8.png",
                                 f"{Path(res.log.path).name}: error against GPS around the outages (Fig. 8)")]
    traces = {}
    for name, mr in res.modes.items():
        if mr.loop is not None and mr.loop.size:
            tr = mr.loop.copy()
            tr[:, 0] -= res.t0_s
            traces[name] = tr
    if traces:
        written.append(save_loop_figure(np.zeros(0), traces, windows, f"{stem}_fig4.png",
                                        f"{Path(res.log.path).name}: the damping loop (Fig. 4)"))
    return written


@dataclass(frozen=True)
class PaperProtocol:
    """The protocol as ``hilnav evaluate`` runs it in every window: the window plan and the tabulation
    that :class:`hilnav.replay.evaluate.EvalSettings` takes (its ``OutagePlan``), this module's functions."""

    outages_s: tuple[float, ...] = OUTAGES_S
    gap_s: float = GAP_S
    init_s: float = INIT_S

    def span_s(self) -> float:
        return span_s()

    def windows_from(self, start_s: float) -> tuple[tuple[float, float], ...]:
        return windows_from(start_s)

    def plan(self, log: LogData, t_from_s: float | None, t_to_s: float | None,
             outage_at_s: float | None) -> tuple[tuple[tuple[float, float], ...], list[str]]:
        return plan(log, t_from_s, t_to_s, outage_at_s)

    def init_note(self, init_s: float) -> str:
        return init_note(init_s)

    def table3(self, modes: dict[str, Any], refused: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
        return table3(modes, refused)


#: the paper's experiment (Table 3): what ``--preset paper-experiment`` hands to hilnav.replay.evaluate
PROTOCOL = PaperProtocol()
