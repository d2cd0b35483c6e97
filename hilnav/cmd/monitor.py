"""``hilnav monitor URL``: a ground-station view of a hilnav MAVLink stream in the terminal.

It listens like a ground station (system 255, component 190, heartbeat at 1 Hz so a component on a
``udpin`` link learns where to send) and prints one line per update of the vertical solution:
altitude and its 1σ, climb rate and its 1σ, GPS state and the health of each sensor. Everything comes
from the stream as hilnav.telemetry sends it (ALTITUDE, LOCAL_POSITION_NED or ODOMETRY,
ESTIMATOR_STATUS, NAMED_VALUE_FLOAT, SYS_STATUS, HEARTBEAT; GLOBAL_POSITION_INT and VFR_HUD of the bench
identity as a fallback), so it also shows what a ground station would see.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from hilnav.telemetry.health import SENSOR_BITS_BARO, SENSOR_BITS_GPS, SENSOR_BITS_IMU
from hilnav.telemetry.mav import DIALECT, mavlink, mavutil

HELP = "watch a hilnav MAVLink stream: altitude, vertical velocity, their 1-sigma, GPS and sensor health"

_STATE_NAMES = {
    mavlink.MAV_STATE_UNINIT: "UNINIT",
    mavlink.MAV_STATE_BOOT: "BOOT",
    mavlink.MAV_STATE_CALIBRATING: "CALIBRATING",
    mavlink.MAV_STATE_STANDBY: "STANDBY",
    mavlink.MAV_STATE_ACTIVE: "ACTIVE",
    mavlink.MAV_STATE_CRITICAL: "CRITICAL",
    mavlink.MAV_STATE_EMERGENCY: "EMERGENCY",
    mavlink.MAV_STATE_POWEROFF: "POWEROFF",
}
# messages that mark a source as a navigation source worth locking onto
_NAV_TYPES = frozenset({"ALTITUDE", "LOCAL_POSITION_NED", "ODOMETRY", "ESTIMATOR_STATUS", "GLOBAL_POSITION_INT"})
NAN = math.nan


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "url",
        nargs="?",
        default="udpin:0.0.0.0:14550",
        help="pymavlink connection URL (default udpin:0.0.0.0:14550, where hilnav sends by default; "
        "also udpout:HOST:PORT, /dev/ttyUSB0,921600 ...)",
    )
    parser.add_argument("--sysid", type=int, default=None, help="only this system id (default: the first heard)")
    parser.add_argument("--compid", type=int, default=None, help="only this component id (default: the first heard)")
    parser.add_argument("--count", type=int, default=None, help="stop after this many lines")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--interval", type=float, default=0.5, help="at most one line per this many seconds")
    from hilnav.cli import add_json_argument

    add_json_argument(parser, "one object per line (JSON Lines) instead of the text lines")


@dataclass
class SourceState:
    """What one source (system, component) has told us, in SI units, NaN where not yet known."""

    alt_m: float = NAN
    alt_rel_m: float = NAN
    alt_std_m: float = NAN
    climb_mps: float = NAN  # up positive
    vz_std_mps: float = NAN
    innov_ratio: float = NAN
    estimator_flags: int | None = None
    gps_valid: bool | None = None
    gps_fix_type: int | None = None
    gps_sats: int | None = None
    system_status: int | None = None
    sensors: dict[str, str] = field(default_factory=dict)
    gains: dict[str, float] = field(default_factory=dict)
    time_usec: int = 0
    updates: int = 0  # solution updates since the start (ALTITUDE, or GLOBAL_POSITION_INT without it)
    _has_altitude: bool = False

    def update(self, msg: Any) -> bool:
        """Take one message; True if it is a new vertical solution (a line is worth printing)."""
        kind = msg.get_type()
        if kind == "ALTITUDE":
            self._has_altitude = True
            self.alt_m, self.alt_rel_m, self.time_usec = msg.altitude_amsl, msg.altitude_relative, msg.time_usec
            self.updates += 1
            return True
        if kind == "GLOBAL_POSITION_INT" and not self._has_altitude:
            self.alt_m, self.alt_rel_m = msg.alt / 1000.0, msg.relative_alt / 1000.0
            self.climb_mps = -msg.vz / 100.0
            self.updates += 1
            return True
        if kind == "LOCAL_POSITION_NED":
            self.climb_mps = -msg.vz
        elif kind == "ODOMETRY":
            self.climb_mps = -msg.vz
            self.vz_std_mps = _std(msg.velocity_covariance[11])
            self.alt_std_m = _std(msg.pose_covariance[11])
        elif kind == "VFR_HUD" and math.isnan(self.climb_mps):
            self.climb_mps = msg.climb
        elif kind == "ESTIMATOR_STATUS":
            self.alt_std_m = msg.pos_vert_accuracy
            self.innov_ratio = msg.pos_vert_ratio
            self.estimator_flags = msg.flags
        elif kind == "NAMED_VALUE_FLOAT":
            if msg.name == "VZ_STD":
                self.vz_std_mps = msg.value
            elif msg.name == "GPS_VALID":
                self.gps_valid = msg.value > 0.5
            elif msg.name in ("C1", "C2", "C3"):
                self.gains[msg.name] = msg.value
        elif kind == "GPS_RAW_INT":
            self.gps_fix_type, self.gps_sats = msg.fix_type, msg.satellites_visible
        elif kind == "SYS_STATUS":
            for name, bits in (("imu", SENSOR_BITS_IMU), ("baro", SENSOR_BITS_BARO), ("gps", SENSOR_BITS_GPS)):
                self.sensors[name] = _sensor_word(
                    msg.onboard_control_sensors_present,
                    msg.onboard_control_sensors_enabled,
                    msg.onboard_control_sensors_health,
                    bits,
                )
        elif kind == "HEARTBEAT":
            self.system_status = msg.system_status
        return False

    def as_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if v is None or not math.isfinite(v) else round(v, 4)

        return {
            "alt_m": num(self.alt_m),
            "alt_rel_m": num(self.alt_rel_m),
            "alt_std_m": num(self.alt_std_m),
            "climb_mps": num(self.climb_mps),
            "vz_std_mps": num(self.vz_std_mps),
            "innov_ratio": num(self.innov_ratio),
            "gps": self.gps_word(),
            "sensors": dict(self.sensors),
            "state": _STATE_NAMES.get(self.system_status, "?") if self.system_status is not None else None,
            "time_usec": self.time_usec,
        }

    def gps_word(self) -> str:
        if self.gps_valid is not None:
            word = "valid" if self.gps_valid else "INVALID"
        elif self.gps_fix_type is not None:
            word = "valid" if self.gps_fix_type >= 3 else "INVALID"
        else:
            return "?"
        if self.gps_fix_type is not None:
            word += f" (fix {self.gps_fix_type}, {self.gps_sats} sv)"
        return word

    def line(self, source: tuple[int, int]) -> str:
        state = _STATE_NAMES.get(self.system_status, "?") if self.system_status is not None else "?"
        sensors = "  ".join(f"{k} {v}" for k, v in self.sensors.items()) or "sensors ?"
        return (
            f"[{source[0]}:{source[1]} {state}] alt {_f(self.alt_m, '8.2f')} m ±{_f(self.alt_std_m, '.2f')}"
            f"  rel {_f(self.alt_rel_m, '+.2f')} m"
            f"  climb {_f(self.climb_mps, '+6.2f')} m/s ±{_f(self.vz_std_mps, '.3f')}"
            f"  innov {_f(self.innov_ratio, '.2f')}  gps {self.gps_word()}  {sensors}"
        )


def _std(variance: float) -> float:
    return math.sqrt(variance) if math.isfinite(variance) and variance >= 0.0 else NAN


def _f(value: float, spec: str) -> str:
    return format(value, spec) if math.isfinite(value) else "?"


def _sensor_word(present: int, enabled: int, health: int, bits: int) -> str:
    if present & bits != bits:
        return "absent"
    if enabled & bits != bits:
        return "off"
    return "ok" if health & bits == bits else "LOST"


class Monitor:
    """Per-source states and the choice of the source shown."""

    def __init__(self, sysid: int | None = None, compid: int | None = None) -> None:
        self.sysid, self.compid = sysid, compid
        self.states: dict[tuple[int, int], SourceState] = {}
        self.source: tuple[int, int] | None = None

    def update(self, msg: Any) -> bool:
        """True when the shown source has a new solution."""
        if msg.get_type() == "BAD_DATA":
            return False
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if (self.sysid is not None and src[0] != self.sysid) or (self.compid is not None and src[1] != self.compid):
            return False
        state = self.states.setdefault(src, SourceState()) if len(self.states) < 64 or src in self.states else None
        if state is None:
            return False
        fresh = state.update(msg)
        if self.source is None and msg.get_type() in _NAV_TYPES:
            self.source = src
        return fresh and src == self.source

    @property
    def shown(self) -> SourceState | None:
        return self.states.get(self.source) if self.source is not None else None


def monitor(
    url: str,
    *,
    sysid: int | None = None,
    compid: int | None = None,
    count: int | None = None,
    duration_s: float | None = None,
    interval_s: float = 0.5,
    as_json: bool = False,
    out: TextIO | None = None,
    json_out: TextIO | None = None,
    err: TextIO | None = None,
) -> int:
    """Run the monitor; 0 after at least one line, 1 if nothing was heard, 2 if the URL cannot be opened.

    Lines start once the source's heartbeat has been heard, so the first one already shows its state.
    """
    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    if count is not None and count <= 0:
        print("hilnav monitor: --count must be positive", file=err)
        return 2
    mu = mavutil()
    try:
        conn = mu.mavlink_connection(url, source_system=255, source_component=190, dialect=DIALECT)
    except Exception as exc:  # pymavlink raises anything from OSError to ValueError for a bad URL
        print(f"hilnav monitor: cannot open {url!r}: {exc}", file=err)
        return 2
    mon = Monitor(sysid, compid)
    start = time.monotonic()
    deadline = start + duration_s if duration_s is not None else math.inf
    lines = 0
    last_line = -math.inf
    last_beat = -math.inf
    pending = False
    try:
        while True:
            now = time.monotonic()
            if now >= deadline or (count is not None and lines >= count):
                break
            if now - last_beat >= 1.0:
                conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_beat = now
            msg = conn.recv_match(blocking=True, timeout=max(0.0, min(0.1, deadline - now)))
            if msg is not None and mon.update(msg):
                pending = True
            state = mon.shown
            ready = state is not None and state.system_status is not None
            if pending and ready and time.monotonic() - last_line >= interval_s:
                assert mon.source is not None and state is not None
                if as_json or json_out is not None:
                    doc = json.dumps({"source": list(mon.source), **state.as_dict()})
                    print(doc, file=json_out if json_out is not None else out, flush=True)
                if not as_json:
                    print(state.line(mon.source), file=out, flush=True)
                lines += 1
                last_line = time.monotonic()
                pending = False
    finally:
        conn.close()
    if lines == 0:
        print(f"hilnav monitor: no hilnav navigation stream heard on {url}", file=err)
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    """``--json PATH``: the JSON lines to PATH beside the text lines on stdout; ``-``: JSON on stdout only."""
    kwargs: dict[str, Any] = {"sysid": args.sysid, "compid": args.compid, "count": args.count,
                              "duration_s": args.duration, "interval_s": args.interval}
    if args.json is None:
        return monitor(args.url, **kwargs)
    if args.json == "-":
        from hilnav.cli import json_stdout

        return monitor(args.url, as_json=True, out=json_stdout(), **kwargs)
    try:
        sink = open(args.json, "w")  # noqa: SIM115 - closed below, after the loop
    except OSError as exc:
        print(f"hilnav monitor: cannot write {args.json}: {exc.strerror}", file=sys.stderr)
        return 2
    with sink:
        return monitor(args.url, json_out=sink, **kwargs)
