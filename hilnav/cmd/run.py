"""``hilnav`` / ``hilnav run``: the navigation service (``--sim`` on the simulators)."""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from typing import Any

from hilnav import config as hconfig
from hilnav.configload import ConfigError, read_toml
from hilnav.telemetry.config import parse_link_url

HELP = "run the navigation service (the default when no subcommand is given)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="PATH", default=None,
                   help=f"TOML config (default {hconfig.DEFAULT_PATH}; not needed with --sim)")
    p.add_argument("--sim", action="store_true",
                   help="run on the simulated I2C bus, GPS pseudo-terminal and 3-D truth world")
    p.add_argument("--speed", type=float, default=None, metavar="N",
                   help="with --sim: run N times faster than real time (default 1)")
    p.add_argument("--sim-start", type=float, default=0.0, metavar="S",
                   help="with --sim: start S seconds into the simulated profile, e.g. in a climbing turn (a "
                   "service restarted in flight: it aligns in motion instead of waiting for a static start)")
    p.add_argument("--sim-truth", metavar="URL", default=None,
                   help="with --sim: the vehicle's true motion from an external simulator's MAVLink stream on URL "
                   "(ArduPilot SITL's SIM_STATE or PX4's HIL_STATE_QUATERNION, requested with SET_MESSAGE_INTERVAL) "
                   "drives the simulated chips instead of the built-in profile; URL may be one of --mavlink's "
                   "(docs/sitl.md)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds of the service's clock (simulated seconds with --sim)")
    p.add_argument("--mavlink", action="append", default=None, metavar="URL",
                   help="MAVLink output (repeatable), e.g. udpout:127.0.0.1:14550, /dev/ttyAMA0,921600; "
                   "replaces [mavlink] outputs")
    p.add_argument("--identity", choices=("onboard", "bench"), default=None,
                   help="MAVLink identity: onboard (compid 191, beside an autopilot) or bench (compid 1, a "
                   "vehicle QGroundControl shows; never beside an autopilot)")
    p.add_argument("--profile", choices=("gcs", "ardupilot", "px4"), default=None,
                   help="who consumes the height: gcs (default), or ODOMETRY at 30 Hz in the form ArduPilot's or "
                   "PX4's external-navigation input accepts (docs/service.md gives the autopilot's parameters)")
    p.add_argument("--hil-in", metavar="URL", default=None,
                   help="sensors from HIL_SENSOR / HIL_GPS received on URL (e.g. udpin:127.0.0.1:14560) instead of "
                   "I2C and serial; needs no config file")
    p.add_argument("--hil-out", metavar="URL", default=None,
                   help="with --sim: send the simulated sensors as HIL_SENSOR / HIL_GPS to URL "
                   "(e.g. udpout:127.0.0.1:14560), for a second hilnav (--hil-in) or an autopilot in HITL mode")
    p.add_argument("--record", metavar="DIR", default=None, help="record every sample and solution to DIR")
    p.add_argument("--mode", choices=("constant", "tanh", "sinh", "kalman"), default=None, help="estimator mode")
    p.add_argument("--seed", type=int, default=None, help="with --sim: the simulation's seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key with a TOML value, e.g. --set sim.faults.gps.garbage_rate=0.01 "
                   "or --set nav.dmax_m=1.5 (repeatable)")
    p.add_argument("--print-config", action="store_true", help="print the effective config as TOML and exit")
    p.add_argument("--print-unit-dropin", action="store_true",
                   help="print a systemd drop-in allowing only this config's peers and devices, and exit")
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
    sim_start = getattr(args, "sim_start", 0.0)  # the flags of `hilnav run` only
    if not 0.0 <= sim_start <= 1e6:
        raise ConfigError("--sim-start", "command line", "must be within 0..1e6 seconds")
    if sim_start and not args.sim:
        raise ConfigError("--sim-start", "command line", "only makes sense with --sim")
    if getattr(args, "sim_truth", None) is not None and not args.sim:
        raise ConfigError("--sim-truth", "command line", "drives the simulated chips: only with --sim")
    path = args.config or (None if args.sim or args.hil_in else hconfig.DEFAULT_PATH)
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
        _deep_set(data, "service.noise", "config")  # a preset's noise and gains are the point of it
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
        "sim.truth.url": getattr(args, "sim_truth", None),
        "mavlink.identity": args.identity, "mavlink.outputs": args.mavlink, "mavlink.profile": args.profile,
    }
    for key, value in flags.items():
        if value is not None:
            _deep_set(data, key, value)
    if args.speed is not None and not args.sim:
        raise ConfigError("--speed", "command line", "only makes sense with --sim")
    if args.hil_out is not None and not args.sim:
        raise ConfigError("--hil-out", "command line", "sends the simulated sensors: only with --sim")
    if args.hil_in is not None and args.sim:
        raise ConfigError("--hil-in", "command line", "replaces the sensors: not with --sim (which simulates them)")
    for flag, url in (("--hil-in", args.hil_in), ("--hil-out", args.hil_out)):
        if url is not None:
            try:
                parse_link_url(url)
            except ValueError as exc:
                raise ConfigError(flag, "command line", str(exc)) from None
    cfg = hconfig.from_dict(data, source)
    printing = getattr(args, "print_config", False) or getattr(args, "print_unit_dropin", False)
    if cfg.mavlink.signing_key_file and not printing:
        try:  # a key file that is missing, unreadable or readable by others stops the service here
            _ = cfg.mavlink.signing_key
        except ValueError as exc:
            raise ConfigError("mavlink.signing_key_file", source, str(exc)) from None
    return cfg, source


def run(args: argparse.Namespace) -> int:
    cfg, source = build_config(args)
    if args.print_config:
        sys.stdout.write(hconfig.dump(cfg))
        return 0
    if args.print_unit_dropin:
        sys.stdout.write(hconfig.unit_dropin(cfg, source))
        return 0
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", "command line", "must be a positive number of seconds")
    board = not args.sim and args.hil_in is None  # real sensors: the key rule applies (check_start)
    hconfig.check_start(cfg, source, board=board)

    def reload() -> hconfig.HilnavConfig:
        """SIGHUP: the same files and flags read again, checked as at start (ConfigError: refused)."""
        new, new_source = build_config(args)
        hconfig.check_start(new, new_source, board=board)
        return new

    from hilnav.daemon import run_service

    return run_service(cfg, sim=args.sim, duration_s=args.duration, config_source=source,
                       sim_start_s=args.sim_start, hil_in=args.hil_in, hil_out=args.hil_out, reload=reload)
