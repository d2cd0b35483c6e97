"""What ``hilnav docs`` generates: the golden commands and the tables made from their JSON.

A table function takes the golden outputs by name and returns Markdown; a doc asks for it with a
``<!-- generated: NAME -->`` block (see :mod:`hilnav.docgen`). Nothing in a generated block is typed
by hand, so a number in the docs is always the number the command gives.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from hilnav.docgen import Golden, TableFn
from hilnav.nav import NavConfig

_NAV = NavConfig()

FLIGHTS: tuple[str, ...] = (
    "flights/pxf_copter_09-10-2014_30.BIN", "flights/pxf_copter_09-10-2014_31.BIN",
    "flights/pxf_copter_10-11-2014_103.BIN", "flights/pxf_copter_10-11-2014_104.BIN",
    "flights/pxf_copter_11-2-2015_112.BIN", "flights/pxf_copter_14-11-2014_118.BIN",
    "flights/pxf_copter_15-12-2014_16.BIN", "flights/pxf_copter_26-11-2014_181.BIN",
    "flights/pxf_copter_6-11-2014_GPS_issues3.BIN",
    "flights/pxf_copter_8-10-2014_10.BIN", "log171.bin",
)
#: float results of the replays are deterministic on one machine; across machines numpy's SIMD paths may
#: round differently, and the estimator's gates turn a last-digit difference into a different decision
#: only near a threshold: a tolerance of 1e-6 relative catches every behaviour change seen so far
REPLAY_RTOL = 1e-6

#: the Monte Carlo study's figures on another machine: numpy's SIMD paths (AVX-512 or not) and OpenBLAS's
#: kernels (picked by CPU) round differently, which moves an rms by ~3e-9 of itself and a mode's excess over
#: a near-identical one (kalman over optimum: -0.6 %, a difference of near-equal numbers) by up to 1.1e-6
#: of itself, 3e-9 in absolute terms; the draws themselves do not depend on it (hilnav.study.strata fixes
#: the eigenvectors' signs). A real change of the study moves its figures by far more
STUDY_RTOL = 1e-6
STUDY_ATOL = 1e-8

#: what a fit's golden does not compare: timings, and the paths of the logs (the data folder's place)
_TIMING_AND_PATHS = frozenset({"elapsed_s", "wall_s", "path", "speed", "paths", "candidates_wall_s"})

#: The golden outputs. ``ci=False``: refreshed by ``hilnav docs --refresh`` only (too slow for the suite).
GOLDENS: tuple[Golden, ...] = (
    Golden("montecarlo_short", ("montecarlo", "--runs", "8", "--seed", "1", "--duration-s", "600",
                                "--no-progress", "--json", "{json}"), rtol=STUDY_RTOL, atol=STUDY_ATOL),
    # the README's study table: re-run by the suite too (about 8 s), so every headline number is checked
    Golden("montecarlo_full", ("montecarlo", "--runs", "100", "--seed", "1", "--no-progress",
                               "--json", "{json}"), rtol=STUDY_RTOL, atol=STUDY_ATOL),
    Golden("evaluate_corpus", ("evaluate", *(f"{{data}}/{f}" for f in FLIGHTS), "--mode", "all",
                               "--no-progress", "--json", "{json}"), needs=FLIGHTS, rtol=REPLAY_RTOL),
    # the README's headline: leave-one-flight-out, each log judged with the fit on the others
    Golden("evaluate_corpus_cv", ("evaluate", "--cv", *(f"{{data}}/{f}" for f in FLIGHTS), "--mode", "all",
                                  "--no-progress", "--json", "{json}"), needs=FLIGHTS, rtol=REPLAY_RTOL,
           ignore=_TIMING_AND_PATHS),
    # the shipped noise model, bias walk and mode: `hilnav fit` on the corpus (a test holds NavConfig to it)
    Golden("fit_corpus", ("fit", *(f"{{data}}/{f}" for f in FLIGHTS), "-o", "-", "--no-progress",
                          "--json", "{json}"), needs=FLIGHTS, rtol=REPLAY_RTOL, ignore=_TIMING_AND_PATHS),
    Golden("replay_log171", ("replay", "{data}/log171.bin", "--to", "215", "--outage", "120:150",
                             "--mode", "all", "--json", "{json}"), needs=("log171.bin",), rtol=REPLAY_RTOL),
    Golden("replay_log171_paper_experiment", ("replay", "{data}/log171.bin", "--preset", "paper-experiment",
                                              "--to", "215", "--json", "{json}"), needs=("log171.bin",),
           rtol=REPLAY_RTOL),
    Golden("replay_px4_sitl", ("replay", "{data}/sample_px4_events.ulg", "--outage", "12:20", "--mode", "all",
                               "--json", "{json}"), needs=("sample_px4_events.ulg",), rtol=REPLAY_RTOL),
    Golden("evaluate_corpus_noise_config", ("evaluate", *(f"{{data}}/{f}" for f in FLIGHTS), "--mode", "all",
                                            "--noise", "config", "--no-progress", "--json", "{json}"),
           needs=FLIGHTS, ci=False),
    Golden("evaluate_corpus_paper", ("evaluate", *(f"{{data}}/{f}" for f in FLIGHTS), "--mode", "all",
                                     "--preset", "paper", "--no-progress", "--json", "{json}"),
           needs=FLIGHTS, ci=False),
    # the speed figures of docs/benchmarks.md: measured, never compared (they are the machine's)
    Golden("bench", ("bench", "--what", "nav,study,replay,service", "--service-seconds", "40", "--json", "{json}"),
           ci=False),
    # the shipped [nav] gains (a real board), read from the defaults so the golden follows them
    Golden("gains_default", ("gains", "--c1", repr(_NAV.c1), "--c2", repr(_NAV.c2), "--c3", repr(_NAV.c3),
                             "--dmax", repr(_NAV.dmax_m), "--json", "{json}")),
    Golden("gains_paper_experiment", ("gains", "--c1", "0.04", "--c2", "0.8e-3", "--c3", "1.25e-6", "--dmax", "1.25",
                                      "--json", "{json}")),
)


def _f(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}"


def _m(x: float, digits: int) -> str:
    """A number with a true minus sign, as the docs' prose writes it."""
    return f"{x:.{digits}f}".replace("-", "−")


def _mmr(s: Mapping[str, Any], digits: int, rms_digits: int) -> str:
    return f"{_m(s['max'], digits)} / {_m(s['min'], digits)} / **{_m(s['rms'], rms_digits)}**"


def table2(goldens: Mapping[str, Any]) -> str:
    """Paper Table 2 as measured: whole-run and outage errors of every study row (max / min / rms)."""
    mc = goldens["montecarlo_full"]
    ref = mc["reference_row"]
    out: list[str] = []
    for window, title in (("whole", "whole run"), ("outage", "GPS outages")):
        out += [f"| {title} | altitude max / min / rms (m) | velocity up max / min / rms (m/s) "
                f"| altitude rms vs {ref} (95 % CI) |", "|---|---|---|---|"]
        for name, m in mc["modes"].items():
            w = m[window]
            imp = m["improvement"][window]["altitude_m"]
            ci = ("—" if name == ref else
                  f"{_m(imp['pct'], 1) if imp['pct'] < 0 else '+' + _m(imp['pct'], 1)} % "
                  f"[{imp['pct_ci_low']:+.1f}, {imp['pct_ci_high']:+.1f}]".replace("-", "−"))
            out.append(f"| {name} | {_mmr(w['altitude_m'], 2, 3)} | {_mmr(w['velocity_mps'], 3, 4)} | {ci} |")
        out.append("")
    for r in mc.get("refused", []):
        out.append(f"* refused: {r.get('name', r) if isinstance(r, dict) else r} "
                   f"{r.get('reason', '') if isinstance(r, dict) else ''}")
    return "\n".join(out).rstrip()


def exact_check(goldens: Mapping[str, Any]) -> str:
    """The linear rows' Monte Carlo rms against the exact covariance recursion of the same model."""
    mc = goldens["montecarlo_full"]
    lines = ["| row | outage altitude (m) | outage velocity (m/s) |", "|---|---|---|"]
    for name, per in mc.get("exact", {}).items():
        cells = []
        for q, d in (("altitude_m", 4), ("velocity_mps", 4)):
            a = per["outage"][q]
            lo, hi = a["ratio_ci"]
            cells.append(f"{a['exact_rms']:.{d}f} / {a['mc_rms']:.{d}f} = {a['ratio']:.3f} [{lo:.3f}, {hi:.3f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def nees(goldens: Mapping[str, Any]) -> str:
    """NEES of every study row per window (1.0 is a consistent filter), altitude / velocity."""
    mc = goldens["montecarlo_full"]
    lines = ["| row | with GPS | in outages | whole run |", "|---|---|---|---|"]
    for row, v in mc["nees"].items():
        cells = [f"{_f(v[w]['altitude'], 2)} / {_f(v[w]['velocity'], 2)}" for w in ("gps", "outage", "whole")]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table3(goldens: Mapping[str, Any]) -> str:
    """The paper's experiment (Table 3) on log171, beside the paper's own figures."""
    t3 = goldens["replay_log171_paper_experiment"]["paper_experiment"]["table3"]
    lines = ["| Table 3 | altitude max / min / rms (m) | velocity down max / min / rms (m/s) |", "|---|---|---|"]

    def cells(m: Mapping[str, Any]) -> str:
        return (f"{_m(m['alt_m']['max'], 2)} / {_m(m['alt_m']['min'], 2)} / {_m(m['alt_m']['rms'], 3)} | "
                f"{_m(m['vz_mps']['max'], 2)} / {_m(m['vz_mps']['min'], 2)} / {_m(m['vz_mps']['rms'], 3)}")

    for name, m in t3["modes"].items():
        label = "sinh (adaptive)" if name == "sinh" else name
        lines.append(f"| {label}, log171 | {cells(m['both'])} |")
    for name, m in t3["paper"].items():
        lines.append(f"| paper, {name} | {cells(m)} |")
    return "\n".join(lines)


def _ratio(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def evaluate_summary(goldens: Mapping[str, Any]) -> str:
    """hilnav evaluate on the corpus with the defaults: geometric-mean rms ratios against the baselines."""
    ev = goldens["evaluate_corpus"]
    logs = ev["logs"]
    nwin = sum(len(lg["windows"]) for lg in logs)
    lines = [
        f"{len(logs)} real flights, {nwin} GPS outages of {ev['settings']['outage_s']:.0f} s, no `--config` "
        "(what a user gets). Ratio = geometric mean over the outages of the estimate's rms ÷ the baseline's "
        "(< 1 beats it): altitude against baro+offset, vertical velocity against the smoothed baro derivative.",
        "",
        "| estimate | altitude ratio | vertical velocity ratio | outages | failed |",
        "|---|---|---|---|---|",
    ]
    default_mode = _NAV.mode
    for name, v in ev["summary"].items():
        label = f"{name} (default)" if name == default_mode else name
        lines.append(f"| {label} | {_ratio(v['alt_ratio'])} | {_ratio(v['vz_ratio'])} | {v['windows']} "
                     f"| {v['failed']} |")
    return "\n".join(lines)


def evaluate_windows(goldens: Mapping[str, Any]) -> str:
    """Per outage: altitude rms of every estimate and the baseline (m)."""
    ev = goldens["evaluate_corpus"]
    modes = list(ev["settings"]["modes"])
    lines = ["| log | outage (s) | " + " | ".join(modes) + " | autopilot | baro+offset |",
             "|---|---|" + "---|" * (len(modes) + 2)]
    for lg in ev["logs"]:
        name = lg["path"].rsplit("/", 1)[-1]
        if not lg["windows"]:
            lines.append(f"| {name} | none qualifies | " + " | ".join("" for _ in modes) + " | | |")
        for w in lg["windows"]:
            ap = w["autopilot"]["alt_rms_m"] if w["autopilot"] else None
            cells = [_ratio(w["modes"].get(m, {}).get("alt_rms_m")) for m in modes]
            lines.append(f"| {name} | {w['start_s']:.1f}–{w['end_s']:.1f} | " + " | ".join(cells)
                         + f" | {_ratio(ap)} | {_ratio(w['baselines']['baro_offset']['alt_rms_m'])} |")
    return "\n".join(lines)


def evaluate_variants(goldens: Mapping[str, Any]) -> str:
    """The corpus summary with the defaults, with the config's noise (no identification) and the paper's settings."""
    runs = [("defaults", goldens["evaluate_corpus"]), ("`--noise config`", goldens["evaluate_corpus_noise_config"]),
            ("`--preset paper`", goldens["evaluate_corpus_paper"])]
    lines = ["| estimate | " + " | ".join(f"alt / vz, {label}" for label, _ in runs) + " | outages |",
             "|---|" + "---|" * (len(runs) + 1)]
    for name, v in runs[0][1]["summary"].items():
        label = f"{name} (default mode)" if name == _NAV.mode else name
        cells = [f"{_ratio(r['summary'][name]['alt_ratio'])} / {_ratio(r['summary'][name]['vz_ratio'])}"
                 for _, r in runs]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {v['windows']} |")
    return "\n".join(lines)


def replay_shared(goldens: Mapping[str, Any]) -> str:
    """The two shared logs replayed with one GPS outage: rms of every mode and of the autopilot."""
    runs = [("log171.bin (ArduCopter 3.3)", goldens["replay_log171"]),
            ("PX4 SITL ULog (a 2 m hop)", goldens["replay_px4_sitl"])]
    modes = list(runs[0][1]["modes"])
    lines = ["| log, GPS removed | quantity | " + " | ".join(modes) + " | autopilot |",
             "|---|---|" + "---|" * (len(modes) + 1)]
    for label, r in runs:
        win = ", ".join(f"{a:g}–{b:g} s" for a, b in r["settings"]["outages_s"])
        ap = r["autopilot"]["outage"] if r.get("autopilot") else None
        for q, title in (("alt_m", "altitude rms (m)"), ("vz_mps", "vertical velocity rms (m/s)")):
            cells = [f"{r['modes'][m]['outage'][q]['rms']:.2f}" for m in modes]
            ap_rms = "—" if ap is None else f"{ap[q]['rms']:.2f}"
            lines.append(f"| {label}, {win} | {title} | " + " | ".join(cells) + f" | {ap_rms} |")
    return "\n".join(lines)


def benchmarks(goldens: Mapping[str, Any]) -> str:
    """`hilnav bench` as last recorded: each figure beside its target."""
    b = goldens["bench"]
    nav, st, rp, sv = b["nav"], b["study"], b["replay"], b["service"]
    modes = nav["modes"]
    per = " / ".join(f"{m['update_us_per_imu_sample']:.2f}" for m in modes.values())
    sol = " / ".join(f"{m['update_plus_solution_at_50hz_us']:.2f}" for m in modes.values())
    speedup = " / ".join(f"{x:.1f}×" for x in nav["speedup_vs_filterpy"].values())
    rec, df, ul = rp["hilnav_recording"], rp["dataflash"], rp["ulog"]
    thr = ", ".join(f"{n} {t['cpu_percent']:.1f} % at {t['wakeups_per_s']:.0f}/s" for n, t in sv["threads"].items()
                    if t["wakeups_per_s"] > 0)
    targets = nav["targets"]
    # the target is on the update alone in a bench.json before issue 27, on the service's case (+ NavSolution
    # at 50 Hz) since
    upd_t, sol_t = targets.get("update_us_per_imu_sample"), targets.get("update_plus_solution_at_50hz_us")
    rows = [
        (f"estimator per IMU sample ({' / '.join(modes)}), median over blocks of {nav['block_imu_samples']}",
         f"{per} µs", "" if upd_t is None else f"≤ {upd_t:g} µs"),
        ("the same plus a NavSolution at 50 Hz", f"{sol} µs", "" if sol_t is None else f"≤ {sol_t:g} µs"),
        ("FilterPy's KalmanFilter on the same vertical filter, same run", f"{nav['filterpy_us_per_imu_sample']:.1f} µs "
         f"(hilnav {speedup} faster)", f"≥ {nav['targets']['speedup_vs_filterpy']:g}×"),
        ("the arithmetic floor: the estimator's float operations on locals and nothing else, same run",
         "—" if nav.get("floor_us_per_imu_sample") is None else
         f"{nav['floor_us_per_imu_sample']:.2f} µs ({nav.get('floor_speedup_vs_filterpy', math.nan):.1f}× FilterPy; "
         "update ÷ floor " + " / ".join(f"{m.get('update_over_floor', math.nan):.2f}" for m in modes.values()) + ")",
         ""),
        ("the floor with a NavSolution at 50 Hz built from its state (the service's case at the least), same run",
         "—" if nav.get("floor_with_solution_at_50hz_us") is None else
         f"{nav['floor_with_solution_at_50hz_us']:.2f} µs", ""),
        ("the estimator's IMU step alone (the same blocks' IMU samples, no baro, no GPS), same run",
         "—" if nav.get("imu_step_alone_us_per_imu_sample") is None else
         f"{nav['imu_step_alone_us_per_imu_sample']:.2f} µs ({nav['imu_step_alone_over_floor']:.2f}× the floor's "
         "whole per-sample work)", ""),
        (f"Monte Carlo: {st['what']}", f"{st['wall_s']:.1f} s", f"≤ {st['budget_s']:g} s"),
        (f"the same study at {st.get('floor_runs', 2)} runs on the same cores: its fixed cost, this batch "
         "design's floor, same run", "—" if st.get("floor_wall_s") is None else f"{st['floor_wall_s']:.1f} s", ""),
        (f"what the host's {st['jobs']} cores give at once (a pure-Python loop alone and on every core, before "
         "and after the study): the study's one-process time over it, the least wall time of any cut, same run",
         "—" if st.get("parallel_floor_s") is None else
         f"{st['parallel_floor_s']:.1f} s (one process {st['one_process_s']:.1f} s; the cores give "
         + " and ".join(f"{c['speedup']:.2f}×" for c in st["cores_before_after"]) + ")", ""),
        ("replay of hilnav's own 200 Hz recording, reading included", f"{rec['replay_x']:.0f}× real time "
         f"(reading alone {rec['read_x']:.0f}×, all four modes {rec['replay_all_modes_x']:.0f}×)",
         f"≥ {rec['target_x']:g}×" + (f" (all modes ≥ {rec['target_all_modes_x']:g}×)"
                                      if "target_all_modes_x" in rec else "")),
        ("the same with the arithmetic floor in place of the estimator (reading included), same run",
         "—" if rec.get("replay_floor_x") is None else f"{rec['replay_floor_x']:.0f}× (all four modes over "
         f"{rec['replay_all_modes_jobs']} processes "
         + ("—" if rec.get("replay_all_modes_floor_x") is None else f"{rec['replay_all_modes_floor_x']:.0f}×") + ")",
         ""),
        ("replay of log171.bin (DataFlash), parsing included", f"{df['replay_x']:.0f}×", f"≥ {df['target_x']:g}×"),
        ("replay of the PX4 ULog, parsing included", f"{ul['replay_x']:.0f}×"
         + ("" if ul.get("library_parse_x") is None else f" (pyulog's parse alone {ul['library_parse_x']:.0f}×, "
            "same run)"), f"≥ {ul['target_x']:g}×"),
        (f"`hilnav --sim` at real time for {sv['seconds']:g} s, whole process with simulators",
         f"{sv['cpu_percent_of_one_core']:.1f} % of one core ({thr})",
         f"≤ {sv['targets']['cpu_percent_of_one_core']:g} %"),
        ("the same work on a virtual clock, back to back", f"{sv['virtual_clock_cpu_percent']:.1f} %", ""),
        ("sample time → MAVLink datagram latency, from 10 s after the first datagram",
         f"median {sv['latency_median_ms']:.2f} ms, p99 {sv['latency_p99_ms']:.2f} ms, max "
         f"{sv.get('latency_max_ms', math.nan):.1f} ms", f"p99 ≤ {sv['targets']['latency_p99_ms']:g} ms"),
        ("the same over the whole run, the start's one-off work included",
         f"median {sv.get('latency_whole_run_median_ms', math.nan):.2f} ms, p99 "
         f"{sv.get('latency_whole_run_p99_ms', math.nan):.2f} ms", ""),
        ("a bare 15 ms sleep loop in the bench process, same seconds", f"wakes late by p99 "
         f"{sv['host_sleep_15ms_late_p99_ms']:.1f} ms, max {sv['host_sleep_15ms_late_max_ms']:.1f} ms; costs "
         f"{sv['host_sleep_15ms_loop_cpu_percent']:.2f} % of a core", ""),
    ]
    lines = ["| what | measured | target |", "|---|---|---|"] + [f"| {a} | {m} | {t} |" for a, m, t in rows]
    found = b.get("verdicts")
    if found:
        lines += ["", "Each target against the floor (a cost) or ceiling (a speed) measured in the same run "
                  "(`verdicts` in the JSON: *beyond the floor* where the floor itself misses the target):", "",
                  "| target | measured | floor or ceiling, same run | in this run |", "|---|---|---|---|"]
        def num(x: float) -> str:
            return f"{x:.0f}" if abs(x) >= 100 else f"{x:.3g}"

        for v in found:
            sign = "≤" if v["lower_is_better"] else "≥"
            floor = "—" if v["floor"] is None else f"{num(v['floor'])} ({v['floor_is']})"
            lines.append(f"| {v['what']} {sign} {v['target']:g} | {num(v['measured'])} | {floor} | {v['status']} |")
    return "\n".join(lines)


def _within(v: Mapping[str, Any]) -> str:
    w = v.get("within_1sigma")
    if not w or w.get("alt") is None:
        return "—"
    return f"{w['alt']:.2f} / {w['vz']:.2f}" if w.get("vz") is not None else f"{w['alt']:.2f} / —"


def cv_table(goldens: Mapping[str, Any]) -> str:
    """Leave-one-flight-out beside the in-sample run: ratios per mode, the share within ±1σ, the worst log."""
    cv = goldens["evaluate_corpus_cv"]
    ins = goldens["evaluate_corpus"]["summary"]
    worst: dict[str, float] = {}
    for per in cv["per_log"]:
        for name, v in per["summary"].items():
            if v.get("vz_ratio") is not None:
                worst[name] = max(worst.get(name, 0.0), v["vz_ratio"])
    lines = [
        "| estimate | held-out alt / vz | worst log's vz | within ±1σ alt / vz | in-sample alt / vz |",
        "|---|---|---|---|---|",
    ]
    for name, v in cv["summary"].items():
        label = f"hilnav {name}" + (" (default)" if name == _NAV.mode else "")
        if name == "autopilot":
            label = "the autopilot's own EKF"
        i = ins.get(name, {})
        lines.append(f"| {label} | {_ratio(v['alt_ratio'])} / {_ratio(v['vz_ratio'])} | "
                     f"{_ratio(worst.get(name))} | {_within(v)} | "
                     f"{_ratio(i.get('alt_ratio'))} / {_ratio(i.get('vz_ratio'))} |")
    return "\n".join(lines)


def headline(goldens: Mapping[str, Any]) -> str:
    """The README's results: real flights judged leave-one-flight-out, and the paper's study (Monte Carlo)."""
    cv = goldens["evaluate_corpus_cv"]
    nwin = cv["summary"][_NAV.mode]["windows"]
    nlogs = sum(1 for lg in cv["logs"] if lg["windows"])
    mc = goldens["montecarlo_full"]
    lines = [
        f"**Real flights, judged on flights the fit has not seen** (`hilnav evaluate --cv`: {nwin} GPS outages "
        f"of 25 s on the {nlogs} of {len(cv['logs'])} real logs that have one; each log evaluated with `hilnav fit` "
        "on the other logs, plus what it learns of itself before its first outage). Rms error ÷ the naive "
        "baseline's, geometric mean over the outages (< 1 is better): altitude against baro + offset, "
        "vertical velocity against the smoothed baro derivative. *In-sample* is plain `hilnav evaluate` with "
        "the shipped defaults, which are `hilnav fit` on these same logs: it is not a fair score.",
        "",
        cv_table(goldens),
        "",
        f"**The paper's simulation study** (`hilnav montecarlo`, {mc['runs']} runs, Table 1 noise): outage "
        "altitude rms.",
        "",
        "| row | outage altitude rms (m) |",
        "|---|---|",
    ]
    for name, m in mc["modes"].items():
        lines.append(f"| {name} | {_f(m['outage']['altitude_m']['rms'])} |")
    return "\n".join(lines)


TABLES: dict[str, TableFn] = {
    "headline": headline,
    "cv_table": cv_table,
    "table2": table2,
    "exact_check": exact_check,
    "nees": nees,
    "table3": table3,
    "evaluate_summary": evaluate_summary,
    "evaluate_windows": evaluate_windows,
    "evaluate_variants": evaluate_variants,
    "replay_shared": replay_shared,
    "benchmarks": benchmarks,
}
