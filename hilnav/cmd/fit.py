"""``hilnav fit LOG [LOG ...] -o vehicle.toml``: a vehicle's estimator config fitted from its own logs.

What is fitted and how: :mod:`hilnav.replay.vehicle` (the noise model's medians over the logs, the
accelerometer bias's random walk and the mode chosen by the outage score over the logs' GPS-removed
windows). The output is a service config holding a ``[nav]`` table, read by ``hilnav --config``,
``hilnav replay --config`` and ``hilnav evaluate --config``; how well such a fit does on a flight it
has not seen is what ``hilnav evaluate --cv`` measures.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

HELP = "fit a vehicle's noise and bias model and mode from its logs and write it as a config"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from hilnav.cli import add_json_argument
    from hilnav.cmd.evaluate import add_window_arguments
    from hilnav.parallel import add_engine_arguments
    from hilnav.replay.fetch import SOURCE_HELP

    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help=f"the vehicle's logs (.bin, .log, .ulg, recordings), each {SOURCE_HELP}")
    parser.add_argument("-o", "--out", metavar="FILE", required=True,
                        help="the config to write (TOML with a [nav] table); '-' for stdout")
    parser.add_argument("--config", metavar="FILE", help="a config whose [nav] table is the starting point")
    add_window_arguments(parser)
    add_engine_arguments(parser)
    add_json_argument(parser, "the fit: the chosen keys, each candidate's score, each log's identification")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (none without a tty anyway)")


def config_text(fit: Any, n_logs: int) -> str:
    """The TOML the fit writes: its [nav] table, under a comment saying where it came from."""
    from hilnav.configload import dumps_toml

    head = [f"# hilnav fit on {n_logs} log(s): mode {fit.mode}, accelerometer bias walk "
            f"{fit.nav['accel_bias_rw_mps2_sqrt_s']:g} m/s2/sqrt(s), outage score "
            f"{fit.score_by_mode[fit.mode]:.3f} (geometric mean of sqrt(alt ratio * vz ratio) over the windows)",
            "# judge it on flights it has not seen: hilnav evaluate --cv LOG..."]
    nav = {k: float(f"{v:.4g}") if isinstance(v, float) else v for k, v in fit.nav.items()}
    return "\n".join(head) + "\n" + dumps_toml({"nav": nav})


def run(args: argparse.Namespace) -> int:
    from hilnav.cli import write_json_output
    from hilnav.cmd.evaluate import Progress, report_failed, settings_from_args
    from hilnav.configload import to_mapping
    from hilnav.parallel import engine_from_args
    from hilnav.replay.vehicle import fit_vehicle

    settings = settings_from_args(args, "fit")
    if settings is None:
        return 2
    progress = Progress(len(args.logs), not args.no_progress)  # one unit per log: its scores
    try:
        fit, cands = fit_vehicle(args.logs, settings.nav, settings, progress=progress.step,
                                 engine=engine_from_args(args))
    except (RuntimeError, OSError) as exc:  # --dask without distributed, or no scheduler at the address
        print(f"hilnav fit: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"hilnav fit: {exc}", file=sys.stderr)
        return 1
    report_failed(cands.failed, "fit")
    text = config_text(fit, len(fit.paths))
    if args.out == "-":
        sys.stdout.write(text)
    else:
        try:
            Path(args.out).write_text(text, encoding="utf-8")
        except OSError as exc:
            print(f"hilnav fit: cannot write {args.out}: {exc}", file=sys.stderr)
            return 1
    out = sys.stderr if args.out == "-" else sys.stdout
    print(f"fitted on {len(fit.paths)} logs in {cands.wall_s:.1f} s: mode {fit.mode}", file=out)
    print(f"  {'mode':<10s} {'bias walk':>10s} {'score':>7s}", file=out)
    for m in settings.modes:
        print(f"  {m:<10s} {fit.rw_by_mode[m]:10.0e} {fit.score_by_mode[m]:7.3f}", file=out)
    if args.out != "-":
        print(f"wrote {args.out}: use it with hilnav --config / replay --config / evaluate --config", file=out)
    if args.json:
        try:
            write_json_output({"fit": fit.as_json(), "grid": list(cands.grid),
                               "settings": {"modes": list(settings.modes), "noise": settings.noise,
                                            "nav": to_mapping(settings.nav)},
                               "wall_s": cands.wall_s}, args.json)
        except OSError as exc:
            print(f"hilnav fit: cannot write {args.json}: {exc}", file=sys.stderr)
            return 1
    return 0
