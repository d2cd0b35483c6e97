"""``hilnav replay LOG``: run the service's estimator over a recorded flight, as fast as it goes.

LOG is a hilnav recording (a directory, or one ``.hrec`` file), an ArduPilot DataFlash log
(``.bin``/``.log``) or a PX4 ULog (``.ulg``), recognised by content. ``--outage START:END`` removes
GPS in a window (seconds from the log start, or from the first valid fix with ``--outage-origin
gps``), as the paper did; ``--from``/``--to`` cut the log (seconds from its start), e.g. before a
crash. ``--config FILE`` reads the estimator settings from the ``[nav]`` table of a service config,
``--preset NAME`` lays a named preset over them (``paper``: the paper's simulation), and ``--noise
auto`` (the default without --preset) identifies the noise model from the log itself and designs the
gains from it before navigating.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from hilnav.configload import ConfigError, from_mapping, read_toml
from hilnav.nav import NavConfig
from hilnav.nav.config import MODES

HELP = "replay a flight log (hilnav recording, ArduPilot .bin, PX4 .ulg) through the estimator"


def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"outage {text!r}: expected START:END in seconds, e.g. 120:150") from None
    if not (math.isfinite(a) and math.isfinite(b) and b > a):
        raise argparse.ArgumentTypeError(f"outage {text!r}: END must be greater than START")
    return a, b


def _mode(text: str) -> str:
    if text != "all" and text not in MODES:
        raise argparse.ArgumentTypeError(f"mode {text!r}: choose from {', '.join(MODES)} or all")
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from hilnav.replay.fetch import SOURCE_HELP

    parser.add_argument("log", nargs="?", metavar="LOG",
                        help=f"recording directory, .hrec, .bin, .log or .ulg: {SOURCE_HELP}")
    parser.add_argument("--config", metavar="FILE", help="service config whose [nav] table sets the estimator")
    from hilnav.presets import add_preset_argument

    add_preset_argument(parser)
    parser.add_argument("--noise", choices=("auto", "config"), default=None,
                        help="auto (the default without --preset): identify the noise model from the log and "
                        "design the gains from it before navigating; config (the default with --preset): the "
                        "config's noise and gains")
    parser.add_argument("--mode", action="append", type=_mode, default=[], metavar="MODE",
                        help=f"estimator mode ({', '.join(MODES)} or all); repeatable; default: the config's")
    parser.add_argument("--outage", action="append", type=_window, default=[], metavar="START:END",
                        help="remove GPS in this window (s); repeatable")
    parser.add_argument("--outage-at", type=float, metavar="S",
                        help="with --preset paper-experiment: start its two outages (11 s, 10 s gap, 25 s) at "
                        "S seconds from the log start (default: placed automatically in flight)")
    parser.add_argument("--outage-origin", choices=("log", "gps"), default="log",
                        help="outage times count from the log start (default) or the first valid GPS fix")
    parser.add_argument("--from", dest="t_from", type=float, metavar="S", help="start S seconds into the log")
    parser.add_argument("--to", dest="t_to", type=float, metavar="S", help="stop S seconds into the log")
    parser.add_argument("--csv", metavar="PATH", help="time series: estimates, 1 sigma, GPS, baro, autopilot")
    parser.add_argument("--json", metavar="PATH", help="error statistics per mode and outage window ('-' = stdout)")
    parser.add_argument("--plot", metavar="PATH", help="PNG of altitude and vertical velocity (needs matplotlib)")
    parser.add_argument("--output-hz", type=float, default=0.0, metavar="HZ",
                        help="keep solutions at this rate for the outputs and statistics (default: every "
                        "IMU step); the estimator still takes every sample")
    parser.add_argument("--imu-instance", type=int, default=0, metavar="N", help="IMU instance in the log (0)")
    parser.add_argument("--baro-instance", type=int, default=0, metavar="N", help="baro instance in the log (0)")
    parser.add_argument("--gps-instance", type=int, default=0, metavar="N", help="GPS instance in the log (0)")
    from hilnav.parallel import add_engine_arguments

    add_engine_arguments(parser)  # the modes of --mode all (or several --mode) are the units
    parser.add_argument("--bench", action="store_true",
                        help="measure replay speed (own recording, shared logs) and print it as JSON")


def load_nav_config(path: str | None) -> NavConfig:
    """The [nav] table of a service config (defaults for absent keys); defaults without a file."""
    if path is None:
        return NavConfig()
    data = read_toml(path)
    nav = data.get("nav", {})
    if "nav" not in data:
        print(f"hilnav replay: {path} has no [nav] table: estimator defaults", file=sys.stderr)
    cfg = from_mapping(NavConfig, nav, path, prefix="nav")
    from hilnav.nav.design import resolve_gains

    try:
        resolve_gains(cfg)  # gain_source = "noise": designed from the file's noise keys (checked here)
    except ValueError as exc:
        raise ConfigError("nav.gain_source", path, f"the gains designed from the noise model: {exc}") from None
    return cfg  # unresolved: replay designs the gains for each mode's own law (replay.run.mode_config)


def _identified(log: Any, nav: NavConfig) -> tuple[NavConfig, str]:
    """``--noise auto``: the config with the noise identified from the log and gains designed from it
    (hilnav.calib.fromlog); the config itself, and why, when the design is refused."""
    from hilnav.calib.fromlog import apply_noise, identify_log

    found = identify_log(log.samples, nav)
    try:
        out = apply_noise(nav, found)
    except ValueError as exc:
        return nav, f"the gains designed from the identified noise are refused ({exc}); the config's kept"
    text = (f"identified from the log: accel {out.accel_noise_mps2:.3g} m/s² per sample at {out.accel_rate_hz:.3g} Hz"
            f", baro {out.baro_noise_m:.3g} m, GPS altitude {out.gps_alt_noise_m:.3g} m ({found.gps_alt_source}), "
            f"GPS velocity {out.gps_vel_noise_mps:.3g} m/s; gains C1 {out.c1:.4g}, C2 {out.c2:.4g}, C3 {out.c3:.4g}")
    return out, "; ".join([text, *found.notes])


def _fmt(stats: dict[str, Any]) -> str:
    def one(d: dict[str, float | None]) -> str:
        vals = [d.get(k) for k in ("max", "min", "rms")]
        return " / ".join("   -  " if v is None else f"{v:6.2f}" for v in vals)

    return f"{one(stats['alt_m'])}   {one(stats['vz_mps'])}   n={stats['n']}"


def run(args: argparse.Namespace) -> int:
    if args.bench:
        from hilnav.bench import runner_floor
        from hilnav.replay.bench import run as bench_run

        print(json.dumps(bench_run(jobs=args.jobs, floor=runner_floor), indent=2))
        return 0
    if not args.log:
        print("hilnav replay: give a LOG to replay (or --bench)", file=sys.stderr)
        return 2
    from hilnav.parallel import engine_from_args
    from hilnav.presets import nav_for
    from hilnav.replay.detect import load_log
    from hilnav.replay.output import report, write_csv, write_json, write_plot
    from hilnav.replay.run import ReplaySettings, replay
    from hilnav.study import experiment

    preset = args.preset
    paper_exp = preset == experiment.PRESET
    if args.outage_at is not None and not paper_exp:
        print(f"hilnav replay: --outage-at places the outages of --preset {experiment.PRESET}; "
              "without it give the windows with --outage START:END", file=sys.stderr)
        return 2
    if paper_exp and args.outage:
        print(f"hilnav replay: --preset {experiment.PRESET} places its own two outages (11 s and 25 s, 10 s "
              "apart): move them with --outage-at S, not --outage", file=sys.stderr)
        return 2
    nav = nav_for(preset, load_nav_config(args.config))
    noise = args.noise or ("config" if preset else "auto")
    modes = tuple(MODES) if "all" in args.mode else tuple(dict.fromkeys(args.mode))
    noise_note = None
    notes: list[str] = []
    refused: list[tuple[str, str]] = []
    try:
        start = time.perf_counter()
        log = load_log(args.log, args.imu_instance, args.baro_instance, args.gps_instance)
        load_s = time.perf_counter() - start
        if noise == "auto":
            nav, noise_note = _identified(log, nav)
        outages = tuple(args.outage)
        if paper_exp:
            outages, notes = experiment.plan(log, args.t_from, args.t_to, args.outage_at)
            modes, refused = experiment.runnable_modes(nav, modes or experiment.MODES)
            notes += [f"mode {m} refused: {why}" for m, why in refused]
        settings = ReplaySettings(
            nav=nav, modes=modes, outages=outages, outage_origin="log" if paper_exp else args.outage_origin,
            t_from_s=args.t_from, t_to_s=args.t_to, output_hz=args.output_hz,
            loop_trace=paper_exp and bool(args.plot),
        )
        res = replay(log, settings, engine_from_args(args),
                     (args.imu_instance, args.baro_instance, args.gps_instance))
        res.load_s = load_s
    except (ValueError, ImportError, OSError, RuntimeError) as exc:  # RuntimeError: --dask without distributed
        print(f"hilnav replay: {exc}", file=sys.stderr)
        return 2
    rep = report(res)
    out = sys.stdout  # under --json - hilnav.cli.main has sent it to stderr
    print(f"{log.path}: {log.format}, {res.duration_s:.1f} s, {res.samples_fed} samples, "
          f"{len(res.gps_removed)} GPS fixes removed; read {res.load_s:.2f} s + replay {res.wall_s:.2f} s "
          f"({res.x_real_time:.0f}x real time)",
          file=out)
    for note in [*log.notes, *notes]:
        print(f"  note: {note}", file=out)
    if noise_note:
        print(f"  noise: {noise_note}", file=out)
    bookkeeping = ("recording_records", "recording_files", "recording_sessions")
    irregular = {
        k: v for k, v in log.counters.items() if v and not k.endswith("_samples") and k not in bookkeeping
    }
    if irregular:
        print(f"  counted: {irregular}", file=out)
    if res.windows_s:
        print("  outage error vs removed GPS   alt m: max / min / rms      vz m/s: max / min / rms", file=out)
        for name, entry in rep["modes"].items():
            print(f"  {name:<10s} {_fmt(entry['outage'])}", file=out)
        if rep["autopilot"] is not None:
            print(f"  {'reference':<10s} {_fmt(rep['autopilot']['outage'])}   ({rep['autopilot']['name']})",
                  file=out)
    print("  estimator faults   inputs refused   repairs (kinds)   re-inits (IMU gaps, clock resets)   "
          "gate re-acquisitions", file=out)
    for name, entry in rep["modes"].items():
        f = entry["faults"]
        kinds = ", ".join(f"{k} {v}" for k, v in f.items()
                          if v and k in ("state_repairs", "cov_repairs", "exceptions", "innov_var_floored"))
        print(f"  {name:<10s} {f['inputs_rejected']:14d}   {f['repairs']:7d}{f' ({kinds})' if kinds else ''}"
              f"   {f['reinits']:8d} ({f['imu_gap_reinits']}, {f['imu_clock_resets']})"
              f"   {f['gate_resets'] + f['baro_bias_resets'] + f['vel_resets']:8d}", file=out)
    if paper_exp:
        rep["paper_experiment"] = {"notes": notes, "table3": experiment.table3(rep["modes"], refused)}
        print(experiment.format_table3(rep["paper_experiment"]["table3"]), end="", file=out)
    for name, entry in rep["modes"].items():
        rr = entry.get("reproduces_recording")
        if rr:
            print(f"  {name}: {rr['identical']} of {rr['solutions']} recorded solutions reproduced exactly"
                  f" (max |alt diff| {rr['max_abs_alt_diff_m']} m)", file=out)
    try:
        if args.csv:
            write_csv(res, args.csv)
        if args.json == "-":
            from hilnav.cli import write_json_output

            write_json_output(rep, "-")
        elif args.json and paper_exp:  # the report with Table 3
            from hilnav.cli import write_json_output

            write_json_output(rep, args.json)
        elif args.json:
            write_json(res, args.json)
        if args.plot:
            write_plot(res, args.plot)
            if paper_exp:
                for p in experiment.write_figures(res, args.plot):
                    print(f"wrote {p}", file=out)
    except (OSError, ImportError) as exc:
        print(f"hilnav replay: cannot write output: {exc}", file=sys.stderr)
        return 1
    return 0
