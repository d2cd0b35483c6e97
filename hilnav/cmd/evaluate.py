"""``hilnav evaluate LOG [LOG ...]``: every mode against two naive baselines and the autopilot, on many logs.

GPS is removed in windows (``--windows auto``: airborne, steady GPS, no glitch; or ``--windows A:B,C:D``
in seconds from each log's start), each window as a separate replay (see
:mod:`hilnav.replay.evaluate`). The noise model is identified from each log before navigating
(``--noise auto``, the default) or taken from the config (``--noise config``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

from hilnav.cmd.replay import load_nav_config
from hilnav.nav.config import MODES
from hilnav.parallel import add_engine_arguments, engine_from_args, run_units

HELP = "evaluate the modes on flight logs: GPS removed in windows, against naive baselines and the autopilot"


def _windows(text: str) -> tuple[tuple[float, float], ...] | None:
    if text == "auto":
        return None
    out = []
    for part in text.split(","):
        try:
            a, b = (float(x) for x in part.split(":"))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"windows {text!r}: expected auto or START:END[,START:END...] in seconds, e.g. 120:145,200:225"
            ) from None
        if not (math.isfinite(a) and math.isfinite(b) and b > a >= 0):
            raise argparse.ArgumentTypeError(f"window {part!r}: need 0 <= START < END (seconds from the log start)")
        out.append((a, b))
    return tuple(sorted(out))


def _mode(text: str) -> str:
    if text != "all" and text not in MODES:
        raise argparse.ArgumentTypeError(f"mode {text!r}: choose from {', '.join(MODES)} or all")
    return text


def _bounded(lo: float, hi: float, kind: type = float) -> Any:
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a number within [{lo}, {hi}]") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}: must be within [{lo}, {hi}]")
        return v

    return parse


def add_window_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments ``evaluate`` and ``fit`` share: the modes, the windows and the noise source."""
    parser.add_argument("--mode", action="append", type=_mode, default=[], metavar="MODE",
                        help=f"estimator mode ({', '.join(MODES)} or all); repeatable; default: all")
    parser.add_argument("--windows", type=_windows, default=None, metavar="auto|A:B,C:D",
                        help="GPS outage windows: auto (default) or seconds from the log start")
    parser.add_argument("--outage-s", type=_bounded(1.0, 600.0), default=25.0, metavar="S",
                        help="length of the automatic windows (default 25 s; with --preset paper-experiment "
                             "each window is its protocol's 46 s: outages of 11 s and 25 s, 10 s apart)")
    parser.add_argument("--max-windows", type=_bounded(1, 100, int), default=4, metavar="N",
                        help="automatic windows per log, at most (default 4)")
    parser.add_argument("--noise", choices=("auto", "config"), default=None,
                        help="auto (the default without --preset): identify the noise model from each log "
                        "(causally: from its samples before the first window) and design the gains from it; "
                        "config (the default with --preset): the config's")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from hilnav.cli import add_json_argument
    from hilnav.presets import add_preset_argument
    from hilnav.replay.fetch import SOURCE_HELP

    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help=f"flight logs (.bin, .log, .ulg, recordings), each {SOURCE_HELP}")
    parser.add_argument("--config", metavar="FILE", help="service config whose [nav] table sets the estimator "
                        "(e.g. the one hilnav fit writes)")
    add_preset_argument(parser)
    add_window_arguments(parser)
    parser.add_argument("--outage-at", type=_bounded(0.0, 1e6), default=None, metavar="S",
                        help="with --preset paper-experiment: one protocol per log, its first outage at S "
                             "(seconds from the log start) instead of placed automatically in flight")
    parser.add_argument("--cv", action="store_true",
                        help="leave-one-flight-out: each log evaluated with what hilnav fit finds on the "
                        "other logs (on top of the config), plus --noise auto's causal identification")
    add_engine_arguments(parser)
    add_json_argument(parser, "the per-window and summary figures")
    parser.add_argument("--csv", metavar="PATH", help="one row per log, window and estimate")
    parser.add_argument("--plot", metavar="DIR", help="per-window error traces and the ratios as a bar chart (PNG)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (none without a tty anyway)")


def settings_from_args(args: argparse.Namespace, prog: str) -> Any:
    """The EvalSettings the arguments ask for, or None (the reason printed) when they are refused."""
    from hilnav.presets import nav_for
    from hilnav.replay.evaluate import EvalSettings, NoiseSource
    from hilnav.study import experiment

    preset = getattr(args, "preset", None)
    nav = nav_for(preset, load_nav_config(args.config) if args.config else None)
    noise: NoiseSource = args.noise or ("config" if preset else "auto")
    modes = tuple(MODES) if not args.mode or "all" in args.mode else tuple(dict.fromkeys(args.mode))
    try:
        return EvalSettings(nav=nav, modes=modes, outage_s=args.outage_s, max_windows=args.max_windows,
                            windows=args.windows, noise=noise,
                            protocol=experiment.PROTOCOL if preset == experiment.PRESET else None,
                            outage_at_s=getattr(args, "outage_at", None))
    except ValueError as exc:
        print(f"hilnav {prog}: {exc}", file=sys.stderr)
        return None


def report_failed(failed: list[tuple[str, str]], prog: str) -> None:
    """Each log (unit) that failed, named on stderr with why: the run goes on without it."""
    for path, why in failed:
        print(f"\nhilnav {prog}: {path}: {why}", file=sys.stderr)


def _f(v: float | None, width: int = 7) -> str:
    return f"{'-':>{width}s}" if v is None else f"{v:{width}.2f}"


def _ap(w: Any, key: str) -> float | None:
    return None if w.autopilot is None else w.autopilot[key]


def print_tables(logs: list[Any], summ: dict[str, dict[str, Any]], modes: tuple[str, ...], out: Any) -> None:
    names = [*modes, "autopilot"]
    head = "  window (s)      n  " + " ".join(f"{n[:9]:>9s}" for n in names) + "  baro+off"
    for lg in logs:
        print(f"{lg.path}", file=out)
        for note in lg.notes:
            print(f"  note: {note}", file=out)
        for m, why in lg.refused.items():
            print(f"  {m} refused: {why}", file=out)
        if not lg.windows:
            continue
        print("  altitude rms (m)" + head[17:], file=out)
        for w in lg.windows:
            vals = [w.modes[m]["alt_rms_m"] for m in modes] + [_ap(w, "alt_rms_m")]
            print(f"  {w.start_s:6.1f}-{w.end_s:6.1f} {w.n:4d}  " + " ".join(f"{_f(v, 9)}" for v in vals)
                  + f"  {_f(w.baselines['baro_offset']['alt_rms_m'], 8)}", file=out)
        print("  vertical velocity rms (m/s)" + " " * max(0, len("  window (s)      n  ") - 29)
              + " ".join(f"{n[:9]:>9s}" for n in names) + "  baro d/dt", file=out)
        for w in lg.windows:
            vals = [w.modes[m]["vz_rms_mps"] for m in modes] + [_ap(w, "vz_rms_mps")]
            print(f"  {w.start_s:6.1f}-{w.end_s:6.1f} {w.n:4d}  " + " ".join(f"{_f(v, 9)}" for v in vals)
                  + f"  {_f(w.baselines['baro_derivative']['vz_rms_mps'], 8)}", file=out)
        for w in lg.windows:
            for m in modes:
                if "error" in w.modes[m] and m not in lg.refused:
                    print(f"  {m} in {w.start_s:.1f}-{w.end_s:.1f}: {w.modes[m]['error']}", file=out)
    print("summary (geometric mean over windows of rms / baseline rms; < 1 beats the baseline)", file=out)
    print(f"  {'estimate':<10s} {'alt_ratio':>9s} {'vz_ratio':>9s} {'windows':>8s} {'failed':>7s}", file=out)
    for name, s in summ.items():
        print(f"  {name:<10s} {_f(s['alt_ratio'], 9)} {_f(s['vz_ratio'], 9)} {s['windows']:8d} {s['failed']:7d}",
              file=out)


class Progress:
    """A one-line progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled and sys.stderr.isatty()
        self.done = 0

    def show(self, what: str) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {what[-40:]:<40s}")
        sys.stderr.flush()

    def step(self, what: str) -> None:
        self.done += 1
        self.show(what)
        if self.enabled and self.done >= self.total:
            sys.stderr.write("\n")


def run(args: argparse.Namespace) -> int:
    from hilnav.cli import write_json_output
    from hilnav.replay.evaluate import pooled_table3, report, summary
    from hilnav.replay.evaluate_out import write_csv, write_plots
    from hilnav.study import experiment

    settings = settings_from_args(args, "evaluate")
    if settings is None:
        return 2
    if args.cv and settings.paper_experiment:
        print("hilnav evaluate: --cv fits the vehicle model on the other logs; it does not take "
              "--preset paper-experiment (the paper's protocol is judged with the config's model)", file=sys.stderr)
        return 2
    modes = settings.modes
    out = sys.stdout  # under --json - hilnav.cli.main has sent it to stderr
    start = time.perf_counter()
    extra: dict[str, Any] = {}
    engine = engine_from_args(args)
    try:
        if args.cv:
            from hilnav.replay.vehicle import cross_validate

            # two units per log: its scores under every candidate, then its fold's evaluation
            progress = Progress(2 * len(args.logs), not args.no_progress)
            cv = cross_validate(args.logs, settings.nav, settings, progress=progress.step, engine=engine)
            results = cv["results"]
            failed = cv["failed"]
            extra = {"folds": cv["folds"], "per_log": cv["per_log"]}
        else:
            progress = Progress(len(args.logs), not args.no_progress)
            from hilnav.replay.vehicle import evaluate_source

            outcomes = run_units(partial(evaluate_source, settings=settings), args.logs, engine, progress.step,
                                 args.logs)
            results = [o.value for o in outcomes if o.ok]
            failed = [(p, str(o.error)) for p, o in zip(args.logs, outcomes, strict=True) if not o.ok]
    except (RuntimeError, OSError) as exc:  # --dask without distributed, or no scheduler at the address
        print(f"hilnav evaluate: {exc}", file=sys.stderr)
        return 2
    failed_logs = len(failed)
    report_failed(failed, "evaluate")
    wall = time.perf_counter() - start
    summ = summary(results, modes)
    print_tables(results, summ, modes, out)
    if args.cv:
        print_cv(extra["folds"], extra["per_log"], modes, out)
    if settings.paper_experiment:
        print("over every window of every log: ", end="", file=out)
        print(experiment.format_table3(pooled_table3(results, experiment.PROTOCOL)), end="", file=out)
    print(f"{len(results)} logs, {sum(len(r.windows) for r in results)} windows, {wall:.1f} s"
          + (" (leave-one-flight-out)" if args.cv else ""), file=out)
    try:
        if args.json:
            doc = report(results, settings, wall)
            if args.cv:
                doc["settings"]["cv"] = True
                doc.update(extra)
            write_json_output(doc, args.json)
        if args.csv:
            write_csv(results, args.csv)
        if args.plot:
            write_plots(results, summ, args.plot)
    except (OSError, ImportError) as exc:
        print(f"hilnav evaluate: cannot write output: {exc}", file=sys.stderr)
        return 1
    return 1 if failed_logs and not results else 0


def print_cv(folds: list[dict[str, Any]], per_log: list[dict[str, Any]], modes: tuple[str, ...],
             out: Any) -> None:
    """Each fold's fit (mode and bias walk chosen on the other logs) and the held-out log's ratios."""
    print("leave-one-flight-out: each log with the fit on the others (alt_ratio/vz_ratio per mode)", file=out)
    print(f"  {'held-out log':<34s} {'fit':>14s}  " + " ".join(f"{m[:11]:>11s}" for m in [*modes, "autopilot"]),
          file=out)
    for fold, per in zip(folds, per_log, strict=True):
        path = fold["path"]
        fit = fold["fit"]
        what = f"{fit['mode'][:5]} {fit['nav']['accel_bias_rw_mps2_sqrt_s']:.0e}" if fit else "(no fit)"
        s = per["summary"]
        cells = []
        for m in [*modes, "autopilot"]:
            e = s.get(m)
            cells.append(f"{_f(e['alt_ratio'], 5)}/{_f(e['vz_ratio'], 4).strip():<5s}" if e else f"{'-':>11s}")
        print(f"  {Path(path).name[-34:]:<34s} {what:>14s}  " + " ".join(f"{c:>11s}" for c in cells), file=out)
