"""The service's configuration: one TOML file (default /etc/hilnav/hilnav.toml), every key defaulted.

Tables: ``[nav]`` (hilnav.nav.config.NavConfig), ``[mavlink]`` (hilnav.telemetry.config.MavlinkConfig),
``[devices]``, ``[record]``, ``[service]``, ``[sim]`` (with ``[sim.faults.*]`` and ``[sim.errors.*]``).
An unknown key, a wrong type or a value out of range is a :class:`ConfigError` naming the key, the file
and the expected value; the command exits with status 78 (EX_CONFIG).

This module wires packages together (it imports nav, telemetry and sim settings), like daemon and cli.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import socket
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from hilnav.configload import ConfigError, dumps_toml, from_mapping, read_toml, to_mapping
from hilnav.nav.config import NavConfig
from hilnav.nav.design import resolve_gains
from hilnav.telemetry.config import MavlinkConfig, parse_host_port, parse_link_url, redact_secrets
from hilnav.telemetry.state import state_dir_from
from sim.errmodels import BoardBaroErrors, BoardGpsErrors, BoardImuErrors
from sim.faults import BaroFaults, GpsFaults, I2cFaults, MpuFaults

DEFAULT_PATH = "/etc/hilnav/hilnav.toml"
#: what systemd/hilnav.service lets the service write (ProtectSystem=strict): named in the errors
WRITABLE_UNDER_SYSTEMD = "StateDirectory=hilnav ($STATE_DIRECTORY, /var/lib/hilnav) and any ReadWritePaths="

log = logging.getLogger("hilnav")


@dataclass(frozen=True)
class DevicesConfig:
    i2c_bus: int = 1  # /dev/i2c-N
    mpu_address: int = 0x68
    mpu_rate_hz: float = 200.0
    mpu_dlpf_cfg: int = 3  # 44 Hz accel / 42 Hz gyro bandwidth (RM 4.3): below Nyquist of 200 Hz
    mpu_accel_range_g: int = 8
    mpu_gyro_range_dps: int = 1000
    mpu_orientation: str = "flat_up"
    baro_address: int = 0x77
    baro_osr: int = 4096
    baro_d1_per_d2: int = 4
    baro_check_crc: bool = True
    gps_port: str = "/dev/ttyAMA0"
    gps_baud: int = 9600
    gps_protocol: Literal["auto", "nmea", "ubx"] = "auto"
    gps_mtk_setup: bool = False
    gps_target_baud: int = 0  # 0: keep gps_baud
    gps_rate_hz: float = 0.0  # 0: leave the receiver's rate
    # the receiver's own smallest output latency (fix instant to first byte), which the host cannot
    # observe: fixes are stamped at their UTC on the host clock, less the jitter, less this
    # (drivers.gps.ValidityClock). From the receiver's datasheet or a bench measurement; 0 = unknown.
    gps_latency_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.i2c_bus <= 255:
            raise ValueError(f"i2c_bus must be 0..255, got {self.i2c_bus}")
        for name in ("mpu_address", "baro_address"):
            if not 0x03 <= getattr(self, name) <= 0x77:
                raise ValueError(f"{name} must be a 7-bit I2C address (0x03..0x77), got {getattr(self, name)}")
        if self.mpu_address not in (0x68, 0x69):
            raise ValueError(f"mpu_address must be 0x68 (AD0 low) or 0x69 (AD0 high), got {self.mpu_address:#x}")
        if self.baro_address not in (0x76, 0x77):
            raise ValueError(f"baro_address must be 0x76 or 0x77 (CSB pin), got {self.baro_address:#x}")
        if self.baro_osr not in (256, 512, 1024, 2048, 4096):
            raise ValueError(f"baro_osr must be one of 256, 512, 1024, 2048, 4096, got {self.baro_osr}")
        if not 4 <= self.mpu_rate_hz <= 1000:
            raise ValueError(f"mpu_rate_hz must be within 4..1000 Hz, got {self.mpu_rate_hz}")
        if self.gps_baud <= 0 or self.gps_target_baud < 0:
            raise ValueError("gps_baud must be > 0 and gps_target_baud >= 0")
        if (self.gps_target_baud or self.gps_rate_hz) and not self.gps_mtk_setup:
            raise ValueError("gps_target_baud and gps_rate_hz configure an MTK receiver: "
                             "they need gps_mtk_setup = true")
        if not (math.isfinite(self.gps_latency_s) and 0.0 <= self.gps_latency_s <= 1.0):
            raise ValueError(f"gps_latency_s must be within 0..1 s, got {self.gps_latency_s}")
        if self.gps_rate_hz and not 1.0 <= self.gps_rate_hz <= 10.0:
            raise ValueError(f"gps_rate_hz must be within 1..10 Hz (PMTK220), got {self.gps_rate_hz}")


@dataclass(frozen=True)
class RecordConfig:
    dir: str = ""  # empty: no recording (``--record DIR`` sets it)
    max_file_mb: float = 64.0
    flush_interval_s: float = 1.0
    fsync_interval_s: float = 10.0

    def __post_init__(self) -> None:
        if self.max_file_mb <= 0 or self.flush_interval_s <= 0 or self.fsync_interval_s < 0:
            raise ValueError("max_file_mb and flush_interval_s must be > 0, fsync_interval_s >= 0")


I2C_PERIOD_MIN_S = 0.002
I2C_PERIOD_MAX_S = 0.050


@dataclass(frozen=True)
class ServiceConfig:
    sensor_timeout_s: float = 0.5  # a sensor with no fresh sample for this long is lost
    stale_samples: int = 50  # this many identical consecutive samples: the sensor is stuck
    # the I2C worker's schedule: the FIFO is drained and the baro polled at this period. The solution is
    # computed from the newest sample of each burst, so its latency is set by the IMU rate, not by this.
    # 25 ms: one MS5611 conversion per pass (OSR 4096 takes 9.04 ms), i.e. 32 pressure samples a second
    # with one temperature per four, and 5 IMU samples of the 73 the FIFO holds; each pass is a wake-up
    # of the worker and five bus transfers, which is most of what the service costs (docs/benchmarks.md).
    # Two passes to the 20 Hz output grid: the streams go out every 50 ms of sample time, not 40/60
    i2c_period_s: float = 0.025
    bus_error_storm: int = 20  # consecutive bus errors that make the worker reopen the bus
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    # "auto": the baro and GPS noise learnt from the alignment period and gains designed from it
    # (hilnav.service.noiselearn); "config": the [nav] noise and gains as configured (--preset sets it)
    noise: Literal["auto", "config"] = "auto"

    def __post_init__(self) -> None:
        if self.noise not in ("auto", "config"):
            raise ValueError(f"noise must be 'auto' or 'config', got {self.noise!r}")
        if self.sensor_timeout_s <= 0 or self.stale_samples < 2:
            raise ValueError("sensor_timeout_s must be > 0, stale_samples >= 2")
        if not I2C_PERIOD_MIN_S <= self.i2c_period_s <= I2C_PERIOD_MAX_S:
            # above 50 ms the MPU-6050's 1024-byte FIFO (73 samples) overflows at its 1 kHz rate
            raise ValueError(f"i2c_period_s must be within {I2C_PERIOD_MIN_S}..{I2C_PERIOD_MAX_S} s, "
                             f"got {self.i2c_period_s}")


@dataclass(frozen=True)
class SimFaults:
    i2c: I2cFaults = field(default_factory=I2cFaults)
    mpu: MpuFaults = field(default_factory=MpuFaults)
    baro: BaroFaults = field(default_factory=BaroFaults)
    gps: GpsFaults = field(default_factory=GpsFaults)


@dataclass(frozen=True)
class SimErrors:
    # a real board of the hardware class by default (sim.errmodels.Board*), matching the [nav] defaults
    imu: BoardImuErrors = field(default_factory=BoardImuErrors)
    baro: BoardBaroErrors = field(default_factory=BoardBaroErrors)
    gps: BoardGpsErrors = field(default_factory=BoardGpsErrors)


@dataclass(frozen=True)
class SimTruthConfig:
    """``--sim-truth URL``: the vehicle's motion from an external simulator (sim.livetruth, docs/sitl.md)."""

    url: str = ""  # "" = the built-in profile; else a MAVLink link URL (may be one of [mavlink] outputs)
    rate_hz: float = 100.0  # asked of the simulator with SET_MESSAGE_INTERVAL
    latency_s: float = 0.03  # the chips see the vehicle this long ago (between two messages at 100 Hz)
    hold_s: float = 0.1  # past the newest message: held / run on its velocity this long at most
    timeout_s: float = 0.25  # no message for this long: the truth is lost, the chips leave the bus
    wait_s: float = 60.0  # at start: how long to wait for the first message

    def __post_init__(self) -> None:
        if self.url:
            parse_link_url(self.url)  # ValueError naming the accepted forms
        if not 1.0 <= self.rate_hz <= 400.0:
            raise ValueError(f"rate_hz must be within 1..400 Hz, got {self.rate_hz}")
        if not 0.0 <= self.latency_s <= 1.0:
            raise ValueError(f"latency_s must be within 0..1 s, got {self.latency_s}")
        if not 0.0 <= self.hold_s <= self.timeout_s <= 10.0:
            raise ValueError(f"need 0 <= hold_s <= timeout_s <= 10 s, got {self.hold_s}, {self.timeout_s}")
        if not 0.0 < self.wait_s <= 3600.0:
            raise ValueError(f"wait_s must be within (0, 3600] s, got {self.wait_s}")


@dataclass(frozen=True)
class SimConfig:
    seed: int = 1
    profile: str = "default3d"
    speed: float = 1.0
    gps_protocol: Literal["nmea", "ubx", "both"] = "nmea"
    gps_rate_hz: float = 10.0
    lat_deg: float = 44.8
    lon_deg: float = 20.45
    alt0_m: float = 500.0
    faults: SimFaults = field(default_factory=SimFaults)
    errors: SimErrors = field(default_factory=SimErrors)
    truth: SimTruthConfig = field(default_factory=SimTruthConfig)

    def __post_init__(self) -> None:
        if not 0 < self.speed <= 1000:
            raise ValueError(f"speed must be within (0, 1000], got {self.speed}")
        if self.truth.url and self.speed != 1.0:
            raise ValueError("truth.url (--sim-truth): the external simulator keeps real time, so speed must be 1")


@dataclass(frozen=True)
class HilnavConfig:
    nav: NavConfig = field(default_factory=NavConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    devices: DevicesConfig = field(default_factory=DevicesConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    sim: SimConfig = field(default_factory=SimConfig)


def load(path: str | Path | None, *, required: bool = True) -> HilnavConfig:
    """The config in ``path``; all defaults when ``path`` is None, or when it is absent and not
    ``required`` (``hilnav --sim`` needs no file)."""
    if path is None:
        return HilnavConfig()
    p = Path(path)
    if not p.exists() and not required:
        return HilnavConfig()
    return from_dict(read_toml(p), str(p))


def from_dict(data: dict[str, Any], source: str = "<config>") -> HilnavConfig:
    return _resolved(from_mapping(HilnavConfig, data, source), source)


def _resolved(cfg: HilnavConfig, source: str) -> HilnavConfig:
    """Design the gains of ``[nav] gain_source = "noise"`` (an unstable design is a ConfigError)."""
    if cfg.nav.gain_source != "noise":
        return cfg
    try:
        return replace(cfg, nav=resolve_gains(cfg.nav))
    except ValueError as exc:
        raise ConfigError("nav.gain_source", source, f"the gains designed from the noise model: {exc}") from None


def check_start(cfg: HilnavConfig, source: str, *, board: bool) -> None:
    """What a config needs of the machine, checked before the service starts (ConfigError naming the key):
    a signing key on a ``board`` (not --sim / --hil-in) unless ``[mavlink] insecure = true``; directories
    it writes that can be created and written; link hosts that resolve. Also run on a reload (SIGHUP)."""
    m = cfg.mavlink
    if board and m.signing_key is None and not m.insecure:
        raise ConfigError("mavlink.signing_key_file", source,
                          "no MAVLink signing key: anyone on a link could change every parameter and stream. "
                          "Make one with `sudo hilnav keygen` (it prints what to put here and the ground station's "
                          "passphrase), or set [mavlink] insecure = true to run unsigned on purpose")
    for key, directory in (("record.dir", cfg.record.dir), ("mavlink.state_dir", state_dir_from(m.state_dir))):
        if directory:
            _check_writable_dir(key, source, directory)
    for i, url in enumerate(m.outputs):
        kind, host, _ = parse_link_url(url)
        if kind in ("udpout", "udpbcast"):
            _check_resolves(f"mavlink.outputs[{i}]", source, url, host)


def _check_writable_dir(key: str, source: str, directory: str) -> None:
    try:
        os.makedirs(directory, mode=0o750, exist_ok=True)
        if not os.path.isdir(directory):
            raise NotADirectoryError(errno.ENOTDIR, "not a directory")
        if not os.access(directory, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, "not writable by this user")
    except OSError as exc:
        raise ConfigError(key, source, f"directory {directory!r} cannot be created or written "
                          f"({exc.strerror or exc}); under systemd (ProtectSystem=strict) only "
                          f"{WRITABLE_UNDER_SYSTEMD} are writable: put it under /var/lib/hilnav or add it to "
                          "the unit's ReadWritePaths=") from None


def _check_resolves(key: str, source: str, url: str, host: str) -> None:
    try:
        socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        if exc.errno == socket.EAI_AGAIN:  # the resolver is not reachable yet (boot): the link retries
            log.warning("%s: %s: %s does not resolve yet (%s); the link retries", source, key, host, exc.strerror)
            return
        raise ConfigError(key, source, f"link {url!r}: host {host!r} does not resolve to an IPv4 address "
                          f"({exc.strerror}); give an address such as 192.168.1.10 or a name in /etc/hosts") from None


def unit_dropin(cfg: HilnavConfig, source: str) -> str:
    """A systemd drop-in that narrows systemd/hilnav.service to this config: ``IPAddressAllow=`` the
    configured peers and ``DeviceAllow=`` the configured devices (``hilnav --print-unit-dropin``). The unit
    itself names no site's address or device; an empty assignment first resets the unit's lists."""
    m = cfg.mavlink
    hosts: list[str] = ["localhost"]
    notes: list[str] = []
    devices = [f"/dev/i2c-{cfg.devices.i2c_bus}", cfg.devices.gps_port]
    for url in m.outputs:
        kind, host, _ = parse_link_url(url)
        if kind == "serial":
            devices.append(host)
        elif kind == "udpin":
            if not (m.allow_from or m.ground_stations):
                hosts.append("any")  # any sender may become a peer: narrow it with allow_from
                notes.append(f"{url} takes peers from anywhere: set [mavlink] allow_from to narrow this")
        else:
            try:
                infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
            except socket.gaierror as exc:
                raise ConfigError("mavlink.outputs", source,
                                  f"{url}: {host!r} does not resolve ({exc.strerror})") from None
            found = sorted({str(a[4][0]) for a in infos})
            if found != [host]:
                notes.append(f"{host} resolves to {', '.join(found)} now: generate this again if it moves")
            hosts += found
    hosts += [h for h, _ in (parse_host_port(g, "ground_stations") for g in m.ground_stations)]
    hosts += list(m.allow_from)
    unique = list(dict.fromkeys(hosts))
    lines = [f"# generated by `hilnav --print-unit-dropin` from {source}: copy it to",
             "# /etc/systemd/system/hilnav.service.d/site.conf; then systemctl daemon-reload and restart hilnav",
             *(f"# {n}" for n in notes), "[Service]", "IPAddressAllow=",
             f"IPAddressAllow={' '.join(['any'] if 'any' in unique else unique)}",
             "# a device path must exist when the service starts (systemd skips a missing one): a USB receiver",
             "# plugged in later needs its class (DeviceAllow=char-ttyUSB rw) instead",
             "DeviceAllow=", *(f"DeviceAllow={d} rw" for d in dict.fromkeys(devices))]
    return "\n".join(lines) + "\n"


#: the keys a reload (SIGHUP) changes in the running service; every other change needs a restart
LIVE_KEYS = ("mavlink.rates.", "service.log_level")


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): data}


def reload_plan(old: HilnavConfig, new: HilnavConfig) -> tuple[list[str], list[str]]:
    """The keys that differ between two configs: (changed live, needing a restart)."""
    a, b = _flat(to_mapping(old)), _flat(to_mapping(new))
    changed = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    live = [k for k in changed if k.startswith(LIVE_KEYS)]
    return live, [k for k in changed if k not in live]


def apply_reload(old: HilnavConfig, new: HilnavConfig, component: Any) -> HilnavConfig:
    """A reload: the live keys of ``new`` take effect (stream rates on ``component``, the log level), every
    other change is named in the log as needing a restart; the config now in force is returned."""
    live, restart = reload_plan(old, new)
    in_force = old
    if any(k.startswith("mavlink.rates.") for k in live):
        if component is not None:
            component.apply_rates(new.mavlink)
        in_force = replace(in_force, mavlink=replace(in_force.mavlink, rates=new.mavlink.rates))
    if "service.log_level" in live:
        logging.getLogger().setLevel(new.service.log_level.upper())
        in_force = replace(in_force, service=replace(in_force.service, log_level=new.service.log_level))
    log.info("reload: %s", f"changed {', '.join(live)}" if live else "nothing to change live")
    if restart:
        log.warning("reload: not changed until a restart (systemctl restart hilnav): %s", ", ".join(restart))
    return in_force


def dump(cfg: HilnavConfig) -> str:
    """The whole config as TOML (every key with its value, secrets redacted): ``hilnav run --print-config``."""
    data = to_mapping(cfg)
    data["mavlink"] = redact_secrets(data["mavlink"])
    return dumps_toml(data)


__all__ = ["DEFAULT_PATH", "ConfigError", "HilnavConfig", "apply_reload", "check_start", "dump", "from_dict", "load",
           "unit_dropin"]
