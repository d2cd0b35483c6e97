"""``hilnav`` / ``hilnav run``: the navigation service (``--sim`` on the simulators)."""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from typing import Any

from hilnav import config as hconfig
from hilnav.configload import ConfigError, read_toml

HELP = "run the navigation service (the default when no subcommand is given)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="PATH", default=None,
                   help=f"TOML config (default {hconfig.DEFAULT_PATH}; not needed with --sim)")
    p.add_argument("--sim", action="store_true",
                   help="run on the simulated I2C bus, GPS pseudo-terminal and 3-D truth world")
    p.add_argument("--speed", type=float, default=None, metavar="N",
                   help="with --sim: run N times faster than real time (default 1)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds of the service's clock (simulated seconds with --sim)")
    p.add_argument("--mavlink", action="append", default=None, metavar="URL",
                   help="MAVLink output (repeatable), e.g. udpout:127.0.0.1:14550, /dev/ttyAMA0,921600; "
                   "replaces [mavlink] outputs")
    p.add_argument("--identity", choices=("onboard", "bench"), default=None,
                   help="MAVLink identity: onboard (compid 191, beside an autopilot) or bench (compid 1, a "
                   "vehicle QGroundControl shows; never beside an autopilot)")
    p.add_argument("--record", metavar="DIR", default=None, help="record every sample and solution to DIR")
    p.add_argument("--mode", choices=("constant", "tanh", "sinh", "kalman"), default=None, help="estimator mode")
    p.add_argument("--seed", type=int, default=None, help="with --sim: the simulation's seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key with a TOML value, e.g. --set sim.faults.gps.garbage_rate=0.01 "
                   "or --set nav.dmax_m=1.5 (repeatable)")
    p.add_argument("--print-config", action="store_true", help="print the effective config as TOML and exit")
    from hilnav.presets import add_preset_argument

    add_preset_argument(p)


def _deep_set(data: dict[str, Any], dotted: str, value: Any) -> None:
    *path, last = dotted.split(".")
    node = data
    for part in path:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(dotted, "--set", f"'{part}' is not a table")
    node[last] = value


def _parse_value(key: str, text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string (--set nav.mode=tanh)


def build_config(args: argparse.Namespace) -> tuple[hconfig.HilnavConfig, str]:
    path = args.config or (None if args.sim else hconfig.DEFAULT_PATH)
    data: dict[str, Any] = {}
    source = "<defaults>"
    if path is not None:
        if not os.path.exists(path) and args.config is None:
            raise ConfigError("-", path, "file not found; pass --config PATH, create it (see systemd/hilnav.toml), "
                              "or run `hilnav --sim`")
        data = read_toml(path)
        source = path
    if getattr(args, "preset", None):  # over the file's [nav], under --set
        from hilnav.presets import get

        for key, value in get(args.preset).nav.items():
            _deep_set(data, f"nav.{key}", value)
        source = f"{source} with --preset {args.preset}"
    if args.set:  # an error in a --set value must say so, not blame the file
        source = f"{source} with --set" if path is not None else "--set"
    for item in args.set:
        if "=" not in item:
            raise ConfigError(item, "--set", "expected KEY=VALUE, e.g. nav.mode=tanh")
        key, text = item.split("=", 1)
        _deep_set(data, key.strip(), _parse_value(key, text.strip()))
    flags = {
        "sim.speed": args.speed, "sim.seed": args.seed, "nav.mode": args.mode, "record.dir": args.record,
        "mavlink.identity": args.identity, "mavlink.outputs": args.mavlink,
    }
    for key, value in flags.items():
        if value is not None:
            _deep_set(data, key, value)
    if args.speed is not None and not args.sim:
        raise ConfigError("--speed", "command line", "only makes sense with --sim")
    return hconfig.from_dict(data, source), source


def run(args: argparse.Namespace) -> int:
    cfg, source = build_config(args)
    if args.print_config:
        sys.stdout.write(hconfig.dump(cfg))
        return 0
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", "command line", "must be a positive number of seconds")
    from hilnav.daemon import run_service

    return run_service(cfg, sim=args.sim, duration_s=args.duration, config_source=source)
