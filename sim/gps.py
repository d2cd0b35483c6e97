"""A GPS receiver on a pseudo-terminal: NMEA 0183 and/or UBX NAV-PVT, obeying PMTK commands.

Constructor (the contract other packages build against)::

    SimGps(world, clock, *, rng, rate_hz=10.0, protocol="nmea", errors=GpsErrors(),
           faults=GpsFaults(), link_path=None, baud=9600, check_host_baud=True, talker="GP",
           utc0=datetime(2026, 6, 1, 12, 0, 0, tzinfo=UTC), geoid_sep_m=47.0)
    gps.port_path      # the path a driver opens, exactly as it would open /dev/ttyAMA0
    gps.pump() -> int  # call often: emits every epoch due at clock.now(), answers commands
    gps.close()
    gps.start_thread() / gps.stop_thread()   # pump from a thread, woken at epochs and commands

``world`` is anything with ``state(t_s) -> TruthState`` (a :class:`sim.world.TruthWorld`).
``protocol``: "nmea" (GGA, GSA, RMC, VTG by default; GLL on request), "ubx" (NAV-PVT, 92-byte
payload, drivers.md section 3 offsets, with velD and vAcc) or "both".

The pty is made with ``os.openpty()`` and put in raw mode at once (``tty.setraw``): no CRLF
translation, no echo. With ``link_path`` the pty is published as a symlink there, so the device
path survives a disconnect fault: the pty is closed and the link removed, then a new pty appears
behind the same link.

The link's speed is modelled in the simulator's logic, since a pty has none (drivers.md 4):
- The receiver talks at ``baud`` (MTK power-on default 9600). 8N1 carries baud/10 characters per
  second, so an epoch may carry baud / 10 / rate_hz characters; messages that do not fit are not
  sent and are counted (``stats["baud_dropped"]``): at 9600 Bd and 10 Hz only the GGA fits.
- With ``check_host_baud`` the speed the host set on its end (termios ospeed of the pty, which
  pyserial sets from ``baudrate``) must equal the receiver's: otherwise the host receives noise
  instead of sentences and its commands are lost, as on a real UART.

PMTK commands understood (checksum verified, answered ``$PMTK001,<cmd>,<flag>`` with flag 3 =
done, 2 = failed, 1 = unsupported, 0 = invalid): PMTK220 (fix interval, 100..10000 ms), PMTK251
(baud; the receiver switches at once and, like MTK firmware, sends no ACK), PMTK314 (sentence
rates for GLL, RMC, VTG, GGA, GSA, GSV...; -1 restores the default; types other than those five
are accepted but not emitted), PMTK605 (answered with PMTK705), PMTK000. A UBX NAV-PVT poll
(``B5 62 01 07 00 00 08 19``) is answered with the latest epoch when UBX is enabled.

``injected`` counts faults (keys in :class:`sim.faults.GpsFaults`); ``stats`` counts ``epochs``,
``messages``, ``bytes_written``, ``bytes_dropped`` (host not reading, pty full),
``baud_dropped``, ``baud_mismatch_bytes``, ``commands``, ``cmd_bad_checksum``, ``cmd_lost``.
``last_epoch`` holds the truth and the reported values of the newest epoch put on the line (silent
and disconnected epochs are not), for tests. ``injected`` counts only faults that reached the line.
"""

from __future__ import annotations

import contextlib
import functools
import math
import operator
import os
import select
import struct
import termios
import threading
import tty
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Literal

import numpy as np

from sim.clock import Clock
from sim.errmodels import GpsErrorModel, GpsErrors
from sim.faults import GpsFaults, in_windows, new_counter
from sim.world import TruthSource, earth_radii_m

KNOTS_PER_MPS = 3600.0 / 1852.0
GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
GPS_LEAP_S = 18  # GPS - UTC since 2017
BAUDS = (4800, 9600, 14400, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
PMTK314_NAMES = ("GLL", "RMC", "VTG", "GGA", "GSA", "GSV")
DEFAULT_RATES = {"GGA": 1, "GSA": 1, "RMC": 1, "VTG": 1, "GLL": 0}
EMIT_ORDER = ("GGA", "GLL", "GSA", "RMC", "VTG")
NAV_PVT_POLL = b"\xb5\x62\x01\x07\x00\x00\x08\x19"
MAX_COMMAND_B = 256  # longer than any PMTK command (NMEA allows 82 characters)
FIRMWARE_REPLY = "PMTK705,AXN_2.31_3339_SIM,0000,HILNAV-SIM,1.0"


def nmea_checksum(body: str) -> int:
    """XOR of the characters between '$' and '*'."""
    return functools.reduce(operator.xor, body.encode("ascii"), 0)


def nmea_sentence(body: str) -> bytes:
    """``$body*HH\\r\\n`` with the checksum in upper-case hex."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


def ubx_frame(cls: int, msg_id: int, payload: bytes) -> bytes:
    """B5 62 class id length payload CK_A CK_B (8-bit Fletcher over class..payload)."""
    body = struct.pack("<BBH", cls, msg_id, len(payload)) + payload
    ck_a = ck_b = 0
    for b in body:
        ck_a = (ck_a + b) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    return b"\xb5\x62" + body + bytes([ck_a, ck_b])


def _latlon(value_deg: float, deg_digits: int, hemis: str) -> tuple[str, str]:
    minutes = round(abs(value_deg) * 60.0, 5)
    deg = int(minutes // 60)
    return f"{deg:0{deg_digits}d}{minutes - deg * 60:08.5f}", hemis[0] if value_deg >= 0 else hemis[1]


#: termios speed constant -> Bd (the speeds this platform's termios knows)
_BAUD_OF_SPEED = {getattr(termios, f"B{b}"): b for b in BAUDS if hasattr(termios, f"B{b}")}


def _termios_baud(fd: int) -> int | None:
    return _BAUD_OF_SPEED.get(termios.tcgetattr(fd)[5])


@dataclass(frozen=True)
class Epoch:
    """One receiver solution: truth and what was reported (NaN where nothing was)."""

    t_s: float
    fix: bool
    true_alt_msl_m: float
    true_vz_down_mps: float
    alt_msl_m: float
    vz_down_mps: float
    lat_deg: float
    lon_deg: float
    vn_mps: float
    ve_mps: float


class PtyLine:
    """The receiver's end of the serial line: a raw pty, published behind ``link_path`` when there is one
    (the path a driver keeps across a disconnect). Only the bytes: speeds and commands are the receiver's."""

    def __init__(self, link_path: str | None) -> None:
        self.link_path = link_path
        self.fd: int | None = None  # the master, the receiver's side; None while closed
        self._slave: int | None = None
        self._tty_name = ""

    def open(self, baud: int) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # drivers.md 4: a cooked pty rewrites CRLF and echoes
        attrs = termios.tcgetattr(slave)
        speed = getattr(termios, f"B{baud}")
        attrs[4] = attrs[5] = speed  # a host that opens the path without setting a speed matches
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.set_blocking(master, False)
        self.fd, self._slave = master, slave
        self._tty_name = os.ttyname(slave)
        if self.link_path is not None:
            tmp = f"{self.link_path}.tmp{os.getpid()}"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self._tty_name, tmp)
            os.replace(tmp, self.link_path)

    def close(self) -> None:
        for fd in (self.fd, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.fd = self._slave = None
        if self.link_path is not None and os.path.islink(self.link_path):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)

    @property
    def port_path(self) -> str:
        """The device path to open: the published link if there is one, else /dev/pts/N."""
        return self.link_path if self.link_path is not None else self._tty_name

    @property
    def tty_name(self) -> str:
        return self._tty_name

    def host_baud(self) -> int | None:
        """The speed the host has set on its end (termios ospeed; None while closed or unknown)."""
        return _termios_baud(self._slave) if self._slave is not None else None

    def read_chunks(self) -> list[bytes]:
        """What the host has written since the last call, as the reads returned it."""
        assert self.fd is not None
        out = []
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # EIO: nobody has the slave open; nothing to read
                break
            if not chunk:
                break
            out.append(chunk)
        return out

    def write(self, data: bytes) -> int:
        """Bytes the pty took (fewer when the host does not read and its buffer is full)."""
        assert self.fd is not None
        try:
            return os.write(self.fd, data)
        except OSError:  # BlockingIOError, InterruptedError included: nothing went out
            return 0


def take_host_frames(buf: bytearray) -> list[bytes]:
    """Cut what the host sent into frames: each NAV-PVT poll (exactly :data:`NAV_PVT_POLL`) and each NMEA
    line from '$' up to its line end, in order; other bytes are skipped, and an unfinished frame stays in
    ``buf`` for the next call (a '$' with no line end after :data:`MAX_COMMAND_B` is noise)."""
    out: list[bytes] = []
    while buf:
        if buf.startswith(NAV_PVT_POLL):
            del buf[: len(NAV_PVT_POLL)]
            out.append(NAV_PVT_POLL)
            continue
        start = buf.find(b"$")
        ubx = buf.find(b"\xb5\x62")
        if ubx != -1 and (start == -1 or ubx < start):
            if len(buf) - ubx < len(NAV_PVT_POLL):
                del buf[:ubx]
                return out
            del buf[: ubx + 2]  # not a frame we understand: skip its sync
            continue
        if start == -1:
            buf.clear()
            return out
        end = buf.find(b"\n", start)
        if end == -1:
            if len(buf) - start > MAX_COMMAND_B:  # no command is this long: noise, skip its '$'
                del buf[: start + 1]
                continue
            del buf[:start]
            return out
        out.append(bytes(buf[start:end]))
        del buf[: end + 1]
    return out


@dataclass(frozen=True)
class ReceiverId:
    """What a receiver reports about itself and its constellation in every epoch's messages."""

    talker: str
    num_sv: int
    hdop: float
    vdop: float
    geoid_sep_m: float


def nmea_sentences(
    names: list[str], utc: datetime, fix: bool, lat: float, lon: float, alt_s: str, vn: float, ve: float,
    rx: ReceiverId,
) -> list[bytes]:
    """One epoch's NMEA 0183 sentences (``names`` of :data:`EMIT_ORDER`, in that order). ``alt_s`` is the
    GGA altitude field as written (a fault may make it 'nan')."""
    # fields from the datetime's integers: strftime costs more than the rest of the epoch
    hms = f"{utc.hour:02d}{utc.minute:02d}{utc.second:02d}.{utc.microsecond // 10000:02d}"
    tk = rx.talker
    sog = math.hypot(vn, ve)
    cog = math.degrees(math.atan2(ve, vn)) % 360.0
    lat_s, ns = _latlon(lat, 2, "NS") if fix else ("", "")
    lon_s, ew = _latlon(lon, 3, "EW") if fix else ("", "")
    out = []
    for name in names:
        if name == "GGA":
            body = (f"{tk}GGA,{hms},{lat_s},{ns},{lon_s},{ew},1,{rx.num_sv:02d},{rx.hdop:.1f},"
                    f"{alt_s},M,{rx.geoid_sep_m:.1f},M,," if fix else f"{tk}GGA,{hms},,,,,0,00,99.99,,,,,,")
        elif name == "GLL":
            body = f"{tk}GLL,{lat_s},{ns},{lon_s},{ew},{hms},A,A" if fix else f"{tk}GLL,,,,,{hms},V,N"
        elif name == "GSA":
            if fix:
                prns = [f"{p:02d}" for p in range(1, min(rx.num_sv, 12) + 1)]
                prns += [""] * (12 - len(prns))
                pdop = math.hypot(rx.hdop, rx.vdop)
                body = f"{tk}GSA,A,3,{','.join(prns)},{pdop:.1f},{rx.hdop:.1f},{rx.vdop:.1f}"
            else:
                body = f"{tk}GSA,A,1,,,,,,,,,,,,,99.99,99.99,99.99"
        elif name == "RMC":
            date = f"{utc.day:02d}{utc.month:02d}{utc.year % 100:02d}"
            body = (f"{tk}RMC,{hms},A,{lat_s},{ns},{lon_s},{ew},{sog * KNOTS_PER_MPS:.2f},{cog:.2f},{date},,,A"
                    if fix else f"{tk}RMC,{hms},V,,,,,,,{date},,,N")
        else:  # VTG
            body = (f"{tk}VTG,{cog:.2f},T,,M,{sog * KNOTS_PER_MPS:.2f},N,{sog * 3.6:.2f},K,A"
                    if fix else f"{tk}VTG,,T,,M,,N,,K,N")
        out.append(nmea_sentence(body))
    return out



def nav_pvt_frame(
    utc: datetime, fix: bool, lat: float, lon: float, alt: float, vn: float, ve: float, vz: float,
    rx: ReceiverId, errors: GpsErrors,
) -> bytes:
    """One epoch's UBX NAV-PVT (92-byte payload, drivers.md section 3 offsets); the accuracies are the
    error model's (noise and bias together)."""
    gps_s = (utc - GPS_EPOCH).total_seconds() + GPS_LEAP_S
    itow_ms = round(gps_s * 1000.0) % (604800 * 1000)
    e = errors
    v_acc_mm = round(1000.0 * math.hypot(e.alt_noise_m, e.alt_bias_m)) if fix else 0xFFFFFFFF
    h_acc_mm = round(1000.0 * math.hypot(e.horiz_noise_m, e.horiz_bias_m)) if fix else 0xFFFFFFFF
    s_acc = max(1, round(1000.0 * math.hypot(e.vel_noise_mps, e.vel_bias_mps))) if fix else 0xFFFFFFFF
    if not fix:
        lat = lon = alt = vn = ve = vz = 0.0
    g_speed = math.hypot(vn, ve)
    head = math.degrees(math.atan2(ve, vn)) % 360.0
    payload = struct.pack(
        "<IHBBBBBBIiBBBBiiiiIIiiiiiIIHH4xihH",
        itow_ms, utc.year, utc.month, utc.day, utc.hour, utc.minute, utc.second,
        0x07,  # valid: date, time, fully resolved
        50,  # tAcc ns
        utc.microsecond * 1000,  # nano: the fraction of the second above
        3 if fix else 0,
        0x01 if fix else 0x00,  # flags: gnssFixOK
        0,
        rx.num_sv if fix else 0,
        round(lon * 1e7), round(lat * 1e7),
        round((alt + rx.geoid_sep_m) * 1000.0) if fix else 0, round(alt * 1000.0),
        h_acc_mm, v_acc_mm,
        round(vn * 1000.0), round(ve * 1000.0), round(vz * 1000.0), round(g_speed * 1000.0),
        round(head * 1e5), s_acc, 1800000 if fix else 18000000,
        round(100.0 * math.hypot(rx.hdop, rx.vdop)) if fix else 9999, 0,
        0, 0, 0,
    )
    return ubx_frame(0x01, 0x07, payload)


def corrupt(
    messages: list[bytes], faults: GpsFaults, rng: np.random.Generator, injected: Counter[str]
) -> list[bytes]:
    """The message faults on the way out (merged sentences, bad checksums, truncation), drawn from
    ``rng`` and counted in ``injected``."""
    f = faults
    out: list[bytes] = []
    i = 0
    while i < len(messages):
        m = messages[i]
        nmea = m.startswith(b"$")
        if nmea and i + 1 < len(messages) and messages[i + 1].startswith(b"$") and f.merge_rate > 0.0 \
                and rng.random() < f.merge_rate:
            # the first sentence loses its tail and the next one follows under one checksum
            a = m[1 : m.index(b"*")]
            b = messages[i + 1][1 : messages[i + 1].index(b"*")]
            cut = int(rng.integers(1, len(a)))
            m = nmea_sentence((a[:cut] + b"$" + b).decode("ascii"))
            injected["merge"] += 1
            i += 1
        if f.bad_checksum_rate > 0.0 and rng.random() < f.bad_checksum_rate:
            m = _bad_checksum(m)
            injected["bad_checksum"] += 1
        if f.truncate_rate > 0.0 and rng.random() < f.truncate_rate:
            m = m[: int(rng.integers(1, len(m) - 2))]
            injected["truncate"] += 1
        out.append(m)
        i += 1
    return out


def fit_baud(messages: list[bytes], allowance_b: float) -> tuple[list[bytes], int]:
    """The messages of one epoch that fit in ``allowance_b`` characters (8N1 at the receiver's baud over one
    fix interval: baud / 10 * period), in order, and how many did not."""
    out: list[bytes] = []
    used = 0
    for m in messages:
        if used + len(m) <= allowance_b:
            out.append(m)
            used += len(m)
    return out, len(messages) - len(out)


class SimGps:
    """A GPS receiver behind a pty. Not thread-safe by itself: use start_thread or pump from one place."""

    def __init__(
        self,
        world: TruthSource,
        clock: Clock,
        *,
        rng: np.random.Generator,
        rate_hz: float = 10.0,
        protocol: Literal["nmea", "ubx", "both"] = "nmea",
        errors: GpsErrors | None = None,
        faults: GpsFaults | None = None,
        link_path: str | os.PathLike[str] | None = None,
        baud: int = 9600,
        check_host_baud: bool = True,
        talker: str = "GP",
        utc0: datetime = datetime(2026, 6, 1, 12, 0, 0, tzinfo=UTC),
        geoid_sep_m: float = 47.0,
        num_sv: int = 10,
        hdop: float = 0.9,
        vdop: float = 1.2,
    ) -> None:
        if protocol not in ("nmea", "ubx", "both"):
            raise ValueError(f"protocol must be 'nmea', 'ubx' or 'both', got {protocol!r}")
        if not 0.1 <= rate_hz <= 10.0:
            raise ValueError(f"rate_hz must be within 0.1..10 (an MTK receiver's range), got {rate_hz!r}")
        if baud not in BAUDS:
            raise ValueError(f"baud must be one of {BAUDS}, got {baud!r}")
        if len(talker) != 2:
            raise ValueError(f"talker must be two letters (GP, GN, ...), got {talker!r}")
        self.faults = faults or GpsFaults()
        if self.faults.disconnect_windows and link_path is None:
            raise ValueError("GpsFaults.disconnect_windows needs link_path: the path that survives a reconnect")
        self.world = world
        self.clock = clock
        self.rng = rng
        # faults draw from their own stream so that switching a fault on leaves the sensor errors alone
        self.fault_rng = np.random.default_rng(int(rng.integers(0, 2**63)))
        self.errors = errors or GpsErrors()
        self.error_model = GpsErrorModel(self.errors, rng)
        self.protocol = protocol
        self.period_s = 1.0 / rate_hz
        self.baud = baud
        self.check_host_baud = check_host_baud
        self.utc0 = utc0
        self.receiver = ReceiverId(talker, num_sv, hdop, vdop, geoid_sep_m)
        self.rates = dict(DEFAULT_RATES)
        self.injected: Counter[str] = new_counter()
        self.stats: Counter[str] = new_counter()
        self.commands: list[str] = []  # every PMTK command understood, as received (without $ and *hh)
        self.last_epoch: Epoch | None = None
        self._last_pvt: bytes | None = None
        self._epoch_index = 0
        self._t_prev_epoch: float | None = None
        self._jump_sign = 1.0
        self._jump_event = -1
        self._inbuf = bytearray()  # what the host sent that is not a whole frame yet
        self._line = PtyLine(os.fspath(link_path) if link_path is not None else None)
        self._disconnected = False
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        # epochs fall on whole multiples of the fix interval, counted in integers so that long runs do
        # not drift off them (a receiver aligns its fixes to GPS time the same way)
        self._next_k = math.ceil(clock.now() / self.period_s - 1e-9)
        self._line.open(self.baud)

    # --- the line -------------------------------------------------------------------------------
    @property
    def port_path(self) -> str:
        """The device path to open: the published link if there is one, else /dev/pts/N."""
        return self._line.port_path

    @property
    def tty_name(self) -> str:
        """The pty behind the port right now (changes after a disconnect)."""
        return self._line.tty_name

    def host_baud(self) -> int | None:
        """The speed the host has set on its end of the pty (None while disconnected or unknown)."""
        return self._line.host_baud()

    def _baud_matches(self) -> bool:
        return not self.check_host_baud or self.host_baud() == self.baud

    def _write(self, messages: list[bytes]) -> None:
        if self._line.fd is None:
            return
        data = bytearray()
        for m in messages:
            data += m
            self.stats["messages"] += 1
        if not data:
            return
        if not self._baud_matches():
            # the host samples the line at another speed: it sees noise, not our bytes
            data = bytearray(self.fault_rng.integers(0, 256, len(data), dtype=np.uint8).tobytes())
            self.stats["baud_mismatch_bytes"] += len(data)
        n = self._line.write(bytes(data))
        self.stats["bytes_written"] += n
        self.stats["bytes_dropped"] += len(data) - n

    # --- commands from the host -----------------------------------------------------------------
    def _read_commands(self) -> None:
        for chunk in self._line.read_chunks():
            if not self._baud_matches():
                self.stats["cmd_lost"] += 1  # at the wrong speed the receiver sees noise
                continue
            self._inbuf += chunk
        for frame in take_host_frames(self._inbuf):
            if frame == NAV_PVT_POLL:
                if self.protocol != "nmea" and self._last_pvt is not None:
                    self._write([self._last_pvt])
            else:
                self._command(frame.strip().decode("ascii", "replace"))

    def _command(self, line: str) -> None:
        if "*" not in line:
            self.stats["cmd_bad_checksum"] += 1
            return
        body, _, hh = line[1:].partition("*")
        try:
            ok = int(hh[:2], 16) == nmea_checksum(body)
        except ValueError:
            ok = False
        if not ok:
            self.stats["cmd_bad_checksum"] += 1
            return
        self.stats["commands"] += 1
        fields = body.split(",")
        head = fields[0]
        if not head.startswith("PMTK") or len(head) != 7:
            return  # not addressed to an MTK receiver
        self.commands.append(body)
        cmd, args = head[4:], fields[1:]
        if cmd == "251":
            self._set_baud(args)
            return
        if cmd == "605":
            self._write([nmea_sentence(FIRMWARE_REPLY)])
            return
        if cmd == "000":
            flag = 3
        elif cmd == "220":
            flag = self._set_interval(args)
        elif cmd == "314":
            flag = self._set_rates(args)
        else:
            flag = 1
        self._write([nmea_sentence(f"PMTK001,{cmd},{flag}")])

    def _set_interval(self, args: list[str]) -> int:
        try:
            ms = int(args[0])
        except (IndexError, ValueError):
            return 0
        if not 100 <= ms <= 10000:
            return 2
        self.period_s = ms / 1000.0
        now = self.clock.now()
        self._next_k = math.floor(now / self.period_s + 1e-9) + 1
        return 3

    def _set_rates(self, args: list[str]) -> int:
        try:
            values = [int(a) for a in args]
        except ValueError:
            return 0
        if values == [-1]:
            self.rates = dict(DEFAULT_RATES)
            return 3
        if len(values) < len(PMTK314_NAMES) or any(not 0 <= v <= 5 for v in values):
            return 0
        self.rates = {name: values[i] for i, name in enumerate(PMTK314_NAMES) if name in DEFAULT_RATES}
        return 3

    def _set_baud(self, args: list[str]) -> None:
        try:
            baud = int(args[0])
        except (IndexError, ValueError):
            return
        if baud == 0:
            baud = 9600  # PMTK251,0: back to the default speed
        if baud in BAUDS:
            self.baud = baud

    # --- the main step --------------------------------------------------------------------------
    def pump(self) -> int:
        """Bring the receiver up to ``clock.now()``: link faults, commands, due epochs. Returns epochs."""
        with self._lock:
            now = self.clock.now()
            gone = in_windows(now, self.faults.disconnect_windows)
            if gone and not self._disconnected:
                self._line.close()
                self._disconnected = True
                self.injected["disconnect"] += 1
            elif not gone and self._disconnected:
                self._line.open(self.baud)
                self._disconnected = False
                self._inbuf.clear()
            if not self._disconnected:
                self._read_commands()
            n = 0
            while (t_e := round(self._next_k * self.period_s, 9)) <= now + 1e-9:
                self._epoch(t_e)
                self._next_k += 1
                n += 1
            return n

    def skip_until(self, t_s: float) -> int:
        """The receiver had no signal up to ``t_s`` (a live truth that stopped): the epochs due before it
        are never put on the line (counted in ``stats["skipped"]``); returns how many."""
        with self._lock:
            k = math.ceil(t_s / self.period_s - 1e-9)
            n = max(0, k - self._next_k)
            self._next_k = max(self._next_k, k)
            self.stats["skipped"] += n
            return n

    # --- epochs ---------------------------------------------------------------------------------
    def _epoch(self, t_e: float) -> None:
        f = self.faults
        rng = self.fault_rng
        self.stats["epochs"] += 1
        self._epoch_index += 1
        truth = self.world.state(t_e)
        dt = 0.0 if self._t_prev_epoch is None else t_e - self._t_prev_epoch
        self._t_prev_epoch = t_e
        # the error models advance every epoch, fix or not, so faults do not shift the noise
        alt = float(self.error_model.alt.apply(float(truth.alt_msl_m), dt))
        vz = float(self.error_model.vz.apply(float(truth.vel_ned_mps[2]), dt))
        dn, de = self.error_model.horiz.apply(np.zeros(2), dt)
        vn, ve = self.error_model.vel_ne.apply(truth.vel_ned_mps[:2], dt)
        # only what reaches the line counts as injected: a silent epoch carries no other fault
        if in_windows(t_e, f.silent_windows) or self._disconnected:
            if not self._disconnected:
                self.injected["silent"] += 1
            return
        fix = not in_windows(t_e, f.no_fix_windows)
        if f.jump_every_s > 0.0 and t_e >= f.jump_every_s and (t_e % f.jump_every_s) < f.jump_len_s:
            event = int(t_e // f.jump_every_s)
            if event != self._jump_event:
                self._jump_event = event
                self._jump_sign = 1.0 if rng.random() < 0.5 else -1.0
            alt += self._jump_sign * f.jump_m
            dn += f.jump_m
            if fix:
                self.injected["jump"] += 1
        rm, rn = earth_radii_m(math.radians(truth.lat_deg))
        lat = truth.lat_deg + math.degrees(dn / (float(rm) + truth.alt_msl_m))
        lon = truth.lon_deg + math.degrees(de / ((float(rn) + truth.alt_msl_m) * math.cos(math.radians(lat))))
        if not fix:
            self.injected["no_fix"] += 1
        nan = math.nan
        self.last_epoch = Epoch(
            t_e, fix, truth.alt_msl_m, truth.vz_down_mps,
            alt if fix else nan, vz if fix else nan, lat if fix else nan, lon if fix else nan,
            float(vn) if fix else nan, float(ve) if fix else nan,
        )
        messages: list[bytes] = []
        utc = self.utc0 + timedelta(seconds=t_e)
        if self.protocol in ("nmea", "both"):
            due = [name for name in EMIT_ORDER
                   if (every := self.rates.get(name, 0)) and (self._epoch_index - 1) % every == 0]
            if due:
                alt_s = f"{alt:.1f}"
                if fix and f.nan_rate > 0.0 and rng.random() < f.nan_rate:
                    alt_s = "nan"
                    self.injected["nan"] += 1
                messages += nmea_sentences(due, utc, fix, lat, lon, alt_s, float(vn), float(ve), self.receiver)
        if self.protocol in ("ubx", "both"):
            pvt = nav_pvt_frame(utc, fix, lat, lon, alt, float(vn), float(ve), vz, self.receiver, self.errors)
            self._last_pvt = pvt
            messages.append(pvt)
        # the link's capacity first, so that a fault is only counted on a message that is sent
        messages, too_many = fit_baud(messages, self.baud / 10.0 * self.period_s)
        if too_many:  # a counter key appears only once something was dropped
            self.stats["baud_dropped"] += too_many
        messages = corrupt(messages, f, rng, self.injected)
        if f.garbage_rate > 0.0 and rng.random() < f.garbage_rate:
            messages.insert(0, rng.integers(0, 256, f.garbage_len, dtype=np.uint8).tobytes())
            self.injected["garbage"] += 1
        self._write(messages)

    # --- lifetime -------------------------------------------------------------------------------
    def next_event_s(self) -> float:
        """Clock time of the next thing :meth:`pump` has to do by itself: the next epoch, or the next edge
        of a disconnect window (commands from the host are answered whenever they arrive)."""
        with self._lock:
            now = self.clock.now()
            t = round(self._next_k * self.period_s, 9)
            for start, length in self.faults.disconnect_windows:
                for edge in (start, start + length):
                    if now < edge < t:
                        t = edge
            return t

    def pump_once(self, max_wait_real_s: float) -> float:
        """One turn of the pumping thread: :meth:`pump`, then the real seconds it may sleep (until the
        next epoch or disconnect edge on the clock, at most ``max_wait_real_s``) unless the host writes."""
        self.pump()
        speed = float(getattr(self.clock, "speed", 1.0))
        wait_s = (self.next_event_s() - self.clock.now()) / speed
        return min(max(wait_s, 0.0), max_wait_real_s)

    def start_thread(self, max_wait_real_s: float = 0.1) -> None:
        """Pump from a daemon thread (for a real-time or scaled clock). The thread sleeps until the next
        epoch (:meth:`next_event_s`) or until the host writes to the port, whichever comes first, and at
        most ``max_wait_real_s`` (so that :meth:`stop_thread` returns promptly): a receiver is quiet
        between epochs, and every wake-up of a thread costs CPU (50-100 µs each on a virtual machine)."""
        if self._thread is not None:
            return
        self._stop.clear()

        def loop() -> None:
            while not self._stop.is_set():
                wait_s = self.pump_once(max_wait_real_s)
                fd = self._line.fd  # the pty is opened and closed by pump(), on this thread only
                if fd is None:
                    self._stop.wait(wait_s)
                    continue
                # readable = the host wrote a command (the model holds the slave end open itself, so
                # the master never reports a hang-up); answered at once, as a receiver would
                with contextlib.suppress(OSError, ValueError):
                    select.select([fd], [], [], wait_s)

        self._thread = threading.Thread(target=loop, name="sim-gps", daemon=True)
        self._thread.start()

    def stop_thread(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None

    def close(self) -> None:
        self.stop_thread()
        with self._lock:
            self._line.close()

    def __enter__(self) -> SimGps:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self._line.close()


def _bad_checksum(m: bytes) -> bytes:
    if m.startswith(b"$") and b"*" in m:
        k = m.index(b"*")
        good = int(m[k + 1 : k + 3], 16)
        return m[: k + 1] + f"{good ^ 0x5A:02X}".encode() + m[k + 3 :]
    if m.startswith(b"\xb5\x62") and len(m) >= 2:
        return m[:-2] + bytes([m[-2] ^ 0xFF, m[-1]])
    return m
