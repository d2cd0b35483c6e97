"""``hilnav probe``: find the MPU-6050, the MS5611 and the GPS receiver and say what is wrong, if anything.

On a board it opens /dev/i2c-N and the GPS port and runs each driver's own probe (WHO_AM_I and
start-up; reset, PROM and CRC-4; a few seconds of sentences), then prints one line per device with
what it found or what to check. ``--sim`` probes the register-level simulators instead (this
module is a wiring module, like the daemon: it is the only place here that constructs ``sim``
devices), so the command and its messages are testable without hardware; ``--sim-missing`` and
``--sim-receiver-baud`` stage the usual faults.

Exit status 0 when every device was found and answered sensibly, 1 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilnav.atmosphere import G0_MPS2

HELP = "check the IMU, barometer and GPS receiver on this board (or the simulated ones) and report"

#: plausible static pressure at the surface of the earth (Dead Sea .. 9 km)
PRESSURE_PLAUSIBLE_PA = (30_000.0, 110_000.0)


def _address(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an I2C address (e.g. 0x68 or 104)") from None
    if not 0x03 <= value <= 0x77:
        raise argparse.ArgumentTypeError(f"I2C address {text} is outside 0x03..0x77")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="PATH", default=None,
                   help="the service config whose [devices] are probed (default /etc/hilnav/hilnav.toml if it "
                   "exists); the options below override it")
    p.add_argument("--i2c-bus", type=int, default=None, metavar="N", help="I2C bus number, /dev/i2c-N (default 1)")
    p.add_argument("--mpu-address", type=_address, default=None, metavar="ADDR",
                   help="MPU-6050 address: 0x68 (AD0 low, default) or 0x69 (AD0 high)")
    p.add_argument("--baro-address", type=_address, default=None, metavar="ADDR",
                   help="MS5611 address: 0x77 (CSB low, default) or 0x76 (CSB high)")
    p.add_argument("--gps-port", default=None, metavar="DEV", help="GPS serial port (default /dev/ttyAMA0)")
    p.add_argument("--gps-baud", type=int, default=None, metavar="BAUD", help="GPS baud rate (default 9600)")
    p.add_argument("--seconds", type=float, default=3.0, metavar="S",
                   help="how long to listen to the GPS receiver (default 3 s)")
    p.add_argument("--no-baro-crc", action="store_true",
                   help="accept an MS5611 PROM whose CRC-4 does not match (some Navio2 parts)")
    p.add_argument("--skip", action="append", default=[], choices=("mpu", "baro", "gps"),
                   help="do not probe this device (repeatable), e.g. a board without GPS")
    p.add_argument("--sim", action="store_true", help="probe the simulated devices instead of the hardware")
    p.add_argument("--sim-missing", action="append", default=[], choices=("mpu", "baro", "gps"),
                   help="with --sim: leave this device out (repeatable), to see the messages")
    p.add_argument("--sim-receiver-baud", type=int, default=None, metavar="BAUD",
                   help="with --sim: the simulated receiver's baud rate (default: --gps-baud)")


@dataclass(frozen=True)
class Target:
    """What to probe: the config's [devices] with the command-line overrides applied."""

    i2c_bus: int
    mpu_address: int
    baro_address: int
    gps_port: str
    gps_baud: int
    baro_check_crc: bool
    baro_osr: int
    baro_d1_per_d2: int
    mpu_rate_hz: float
    mpu_dlpf_cfg: int
    mpu_accel_range_g: int
    mpu_gyro_range_dps: int
    mpu_orientation: str


def resolve_target(args: argparse.Namespace) -> Target:
    """Explicit options over the config file over the built-in defaults (hilnav.config.DevicesConfig)."""
    from hilnav import config as hconfig

    path = args.config
    if path is None and not args.sim and Path(hconfig.DEFAULT_PATH).exists():
        path = hconfig.DEFAULT_PATH
    d = hconfig.load(path).devices  # a bad file is a ConfigError: the cli exits with EX_CONFIG

    def pick(name: str, value: Any) -> Any:
        return getattr(d, name) if value is None else value

    return Target(
        i2c_bus=pick("i2c_bus", args.i2c_bus),
        mpu_address=pick("mpu_address", args.mpu_address),
        baro_address=pick("baro_address", args.baro_address),
        gps_port=pick("gps_port", args.gps_port),
        gps_baud=pick("gps_baud", args.gps_baud),
        baro_check_crc=d.baro_check_crc and not args.no_baro_crc,
        baro_osr=4096,  # the finest resolution: the probe reads one blocking sample
        baro_d1_per_d2=d.baro_d1_per_d2,
        mpu_rate_hz=d.mpu_rate_hz,
        mpu_dlpf_cfg=d.mpu_dlpf_cfg,
        mpu_accel_range_g=d.mpu_accel_range_g,
        mpu_gyro_range_dps=d.mpu_gyro_range_dps,
        mpu_orientation=d.mpu_orientation,
    )


@dataclass
class Finding:
    device: str
    ok: bool
    line: str


# --- the three probes ------------------------------------------------------------------------------
def probe_mpu(bus: Any, t: Target, bus_name: str, clock: Callable[[], float],
              sleep: Callable[[float], None]) -> Finding:
    from drivers.i2c import DeviceError, DeviceNotFound
    from hilnav.service.devices import make_imu

    where = f"MPU-6050 at 0x{t.mpu_address:02x} on {bus_name}"
    imu = make_imu(bus, t, bus_name=bus_name, clock=clock, sleep=sleep)
    try:
        imu.start()
        sleep(0.1)  # a tenth of a second of samples into the FIFO (it holds 73 packets)
        samples = imu.read()
    except DeviceNotFound:
        return Finding("mpu", False, f"{where}: not found (I2C NACK). Check wiring, the AD0 pin "
                       f"(0x68 low / 0x69 high) and `i2cdetect -y {t.i2c_bus}`.")
    except DeviceError as exc:
        return Finding("mpu", False, f"{exc}.")
    if not samples:
        return Finding("mpu", False, f"{where}: WHO_AM_I 0x{imu.who_am_i:02x} but no samples came through "
                       "the FIFO in 0.1 s; the chip may be resetting (check the supply) or be a clone")
    n = len(samples)
    ax = sum(s.ax_mps2 for s in samples) / n
    ay = sum(s.ay_mps2 for s in samples) / n
    az = sum(s.az_mps2 for s in samples) / n
    g = [sum(getattr(s, k) for s in samples) / n for k in ("gx_radps", "gy_radps", "gz_radps")]
    temp = sum(s.temp_c for s in samples) / n
    norm_g = math.sqrt(ax * ax + ay * ay + az * az) / G0_MPS2
    text = (f"{where}: found, WHO_AM_I 0x{imu.who_am_i:02x}, {n} samples at {imu.sample_rate_hz:g} Hz; "
            f"accel FRD ({ax:.2f}, {ay:.2f}, {az:.2f}) m/s² = {norm_g:.3f} g, "
            f"gyro ({math.degrees(g[0]):.2f}, {math.degrees(g[1]):.2f}, {math.degrees(g[2]):.2f}) °/s, "
            f"die {temp:.1f} °C")
    if not 0.9 <= norm_g <= 1.1:
        return Finding("mpu", False, text + ". The accelerometer does not read 1 g: keep the board still while "
                       "probing; if it is still, the part is damaged or a counterfeit")
    if max(abs(v) for v in g) > math.radians(10.0):
        return Finding("mpu", False, text + ". The gyro reads more than 10 °/s: keep the board still while "
                       "probing; if it is still, the part is damaged")
    return Finding("mpu", True, text)


def probe_baro(bus: Any, t: Target, bus_name: str, clock: Callable[[], float],
               sleep: Callable[[float], None]) -> Finding:
    from drivers.i2c import DeviceError, DeviceNotFound
    from hilnav.service.devices import make_baro

    where = f"MS5611 at 0x{t.baro_address:02x} on {bus_name}"
    baro = make_baro(bus, t, bus_name=bus_name, clock=clock, sleep=sleep)
    try:
        baro.start()
        sample = baro.read()
    except DeviceNotFound:
        return Finding("baro", False, f"{where}: not found (I2C NACK). Check wiring, the CSB pin "
                       f"(0x77 low / 0x76 high), that PS is high (I2C mode) and `i2cdetect -y {t.i2c_bus}`.")
    except DeviceError as exc:
        return Finding("baro", False, f"{exc}.")
    prom = baro.prom
    crc = "CRC-4 ok" if prom.crc_computed == prom.crc_stored else (
        f"CRC-4 MISMATCH (stored {prom.crc_stored:#x}, computed {prom.crc_computed:#x}) accepted by --no-baro-crc")
    text = (f"{where}: found, PROM C1..C6 = {', '.join(str(c) for c in prom.coeffs)}, {crc}; "
            f"{sample.pressure_pa:.0f} Pa, {sample.temp_c:.2f} °C, pressure altitude {sample.alt_m:.1f} m")
    lo, hi = PRESSURE_PLAUSIBLE_PA
    if not lo <= sample.pressure_pa <= hi or not -40.0 <= sample.temp_c <= 85.0:
        return Finding("baro", False, text + ". That is not a plausible pressure/temperature: the PROM or the "
                       "part is bad (or it is not an MS5611)")
    return Finding("baro", True, text)


def probe_gps(port: str, baud: int, seconds: float, clock: Callable[[], float],
              sleep: Callable[[float], None]) -> Finding:
    from drivers.gps import GpsError, GpsReceiver
    from hilnav.samples import FIX_2D, FIX_3D

    where = f"GPS on {port} at {baud} Bd"
    rx = GpsReceiver(port, baudrate=baud, clock=clock, sleep=sleep)
    try:
        rx.start()
    except GpsError as exc:
        return Finding("gps", False, f"{exc}.")
    fixes = []
    real_end = time.monotonic() + seconds
    with rx:
        while (left := real_end - time.monotonic()) > 0:
            fix = rx.read_fix(left)
            if fix is not None:
                fixes.append(fix)
    c = rx.counters()
    rate = c["sentences_ok"] / seconds
    counts = (f"{c['sentences_ok']} good sentences in {seconds:g} s ({rate:.1f}/s), {c['checksum_errors']} bad "
              f"checksums, {c['malformed']} malformed, {c['bytes_garbage']} garbage bytes")
    if c["sentences_ok"] == 0 and c["ubx_ok"] == 0:
        if c["bytes_garbage"] + c["checksum_errors"] + c["malformed"] > 0:
            others = ", ".join(str(b) for b in (9600, 38400, 57600, 115200) if b != baud)
            return Finding("gps", False, f"{where}: bytes arrive but no valid sentence ({counts}): probably the "
                           f"wrong baud rate; try --gps-baud {others}")
        return Finding("gps", False, f"{where}: nothing received in {seconds:g} s. Check receiver TX → board RX, "
                       "the receiver's power, and that the serial console is off on this port (raspi-config)")
    if not fixes:
        return Finding("gps", True, f"{where}: receiving ({counts}) but no GGA / NAV-PVT epoch yet; "
                       "enable GGA output (PMTK314) or wait for the receiver")
    last = fixes[-1]
    state = {FIX_3D: "3D fix", FIX_2D: "2D fix"}.get(last.fix_type, "no fix yet")
    fix_text = (f"{len(fixes)} epochs ({len(fixes) / seconds:.1f} Hz), {state}, {last.num_sv} satellites")
    if math.isfinite(last.hdop):
        fix_text += f", HDOP {last.hdop:.1f}"
    if last.valid:
        fix_text += f", altitude {last.alt_msl_m:.1f} m MSL"
    if math.isfinite(last.vz_down_mps):
        fix_text += f", vertical velocity {last.vz_down_mps:+.2f} m/s down (UBX NAV-PVT)"
    if last.fix_type < FIX_3D:
        fix_text += " — give the antenna a clear view of the sky (a cold start takes about a minute)"
    return Finding("gps", True, f"{where}: {counts}; {fix_text}")


# --- wiring -----------------------------------------------------------------------------------------
@contextlib.contextmanager
def _sim_devices(args: argparse.Namespace, t: Target) -> Iterator[tuple[Any, str, str, Callable[[], float],
                                                               Callable[[float], None]]]:
    """The simulated bus and GPS port: (bus, bus_name, gps_port, clock, sleep)."""
    import numpy as np

    from sim.clock import ScaledClock
    from sim.gps import SimGps
    from sim.i2c import SimBus
    from sim.mpu6050 import SimMPU6050
    from sim.ms5611 import SimMS5611
    from sim.world import TruthWorld

    clock = ScaledClock(speed=1.0)  # the GPS simulator runs in its own thread, in real time
    world = TruthWorld(profile="static", seed=0)
    bus = SimBus(clock, t.i2c_bus, rng=np.random.default_rng(1))
    if "mpu" not in args.sim_missing and t.mpu_address in (0x68, 0x69):
        bus.attach(t.mpu_address, SimMPU6050(world, clock, address=t.mpu_address, rng=np.random.default_rng(2)))
    if "baro" not in args.sim_missing and t.baro_address in (0x76, 0x77):
        bus.attach(t.baro_address, SimMS5611(world, clock, address=t.baro_address, rng=np.random.default_rng(3)))
    gps = None
    with tempfile.TemporaryDirectory(prefix="hilnav-probe-") as tmp:
        port = str(Path(tmp) / "ttyGPS-absent")
        try:
            if "gps" not in args.sim_missing:
                receiver_baud = args.sim_receiver_baud or t.gps_baud
                gps = SimGps(world, clock, rng=np.random.default_rng(4), rate_hz=10.0, baud=receiver_baud)
                gps.start_thread()
                port = gps.port_path
            yield bus, f"/dev/i2c-{t.i2c_bus} (simulated)", port, clock.now, clock.sleep
        finally:
            if gps is not None:
                gps.close()


@contextlib.contextmanager
def _real_devices(t: Target) -> Iterator[tuple[Any, str, str, Callable[[], float],
                                                                Callable[[float], None]]]:
    from drivers.bus import bus_path, open_bus

    bus: Any
    try:
        bus = open_bus(t.i2c_bus)
    except OSError as exc:
        bus = exc  # reported per device below
    try:
        yield bus, bus_path(t.i2c_bus), t.gps_port, time.monotonic, time.sleep
    finally:
        if not isinstance(bus, OSError):
            with contextlib.suppress(OSError):
                bus.close()


def probe_all(args: argparse.Namespace) -> list[Finding]:
    if args.seconds <= 0:
        raise SystemExit("hilnav probe: --seconds must be positive")
    t = resolve_target(args)
    devices = _sim_devices(args, t) if args.sim else _real_devices(t)
    findings: list[Finding] = []
    with devices as (bus, bus_name, gps_port, clock, sleep):
        for dev, name, addr in (("mpu", "MPU-6050", t.mpu_address), ("baro", "MS5611", t.baro_address)):
            if dev in args.skip:
                continue
            if isinstance(bus, OSError):
                findings.append(Finding(dev, False, f"{name} at 0x{addr:02x} on {bus_name}: not checked: {bus}"))
            elif dev == "mpu":
                findings.append(probe_mpu(bus, t, bus_name, clock, sleep))
            else:
                findings.append(probe_baro(bus, t, bus_name, clock, sleep))
        if "gps" not in args.skip:
            findings.append(probe_gps(gps_port, t.gps_baud, args.seconds, clock, sleep))
    return findings


def run(args: argparse.Namespace) -> int:
    findings = probe_all(args)
    for f in findings:
        print(("ok   " if f.ok else "FAIL ") + f.line)
    return 0 if all(f.ok for f in findings) else 1
