"""``hilnav soak``: hours of simulated flight with faults injected (the harness is :mod:`hilnav.soak`).

The exit status is 0 when every check of :class:`hilnav.soak.Soak` holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from hilnav import config as hconfig
from hilnav.configload import ConfigError
from hilnav.soak import Soak, format_report

HELP = "soak test: hours of simulated flight with faults injected; counts, memory and error against truth"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hours", type=float, default=2.0, help="simulated hours to fly (default 2)")
    p.add_argument("--speed", type=float, default=0.0, metavar="N",
                   help="at most N times real time (default 0: as fast as the CPU allows)")
    p.add_argument("--faults", choices=("all", "none"), default="all",
                   help="all: every fault the simulators know, throughout the run (default); none: a clean run")
    p.add_argument("--seed", type=int, default=None, help="the simulation's seed")
    p.add_argument("--config", metavar="PATH", default=None, help="TOML config to start from (default: defaults)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, as for hilnav run (repeatable)")
    p.add_argument("--record", metavar="DIR", default=None, help="record every sample and solution to DIR")
    p.add_argument("--no-hostile-gcs", action="store_true", help="do not send hostile MAVLink traffic")
    p.add_argument("--report-every", type=float, default=600.0, metavar="S",
                   help="simulated seconds between progress lines (default 600)")
    from hilnav.cli import add_json_argument

    add_json_argument(p, "the report")


def build_config(args: argparse.Namespace) -> hconfig.HilnavConfig:
    from hilnav.cmd.run import _deep_set, _parse_value
    from hilnav.configload import read_toml

    data: dict[str, Any] = read_toml(args.config) if args.config else {}
    for item in args.set:
        if "=" not in item:
            raise ConfigError(item, "--set", "expected KEY=VALUE, e.g. nav.mode=tanh")
        key, text = item.split("=", 1)
        _deep_set(data, key.strip(), _parse_value(key, text.strip()))
    if args.seed is not None:
        _deep_set(data, "sim.seed", args.seed)
    if args.record is not None:
        _deep_set(data, "record.dir", args.record)
    return hconfig.from_dict(data, args.config or "<defaults>")


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.hours) and args.hours > 0):
        raise ConfigError("--hours", "command line", "a positive number of simulated hours, e.g. 2")
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise ConfigError("--speed", "command line", "0 (as fast as possible) or a positive factor")
    if not args.report_every > 0:
        raise ConfigError("--report-every", "command line", "a positive number of simulated seconds")
    cfg = build_config(args)
    from hilnav.daemon import StartupError, setup_logging

    setup_logging("warning")
    soak = Soak(cfg, args.hours, faults=args.faults, speed=args.speed, hostile_gcs=not args.no_hostile_gcs,
                report_every_s=args.report_every)
    try:
        res = soak.run()
    except StartupError as exc:
        print(f"hilnav soak: {exc}", file=sys.stderr)
        from hilnav.daemon import EX_UNAVAILABLE

        return EX_UNAVAILABLE
    print(format_report(res), flush=True)
    if args.json:
        from hilnav.cli import write_text_output

        write_text_output(json.dumps({k: v for k, v in vars(res).items()} | {"ok": res.ok}, indent=1,
                                     sort_keys=True, default=str) + "\n", args.json)
    return 0 if res.ok else 1
