"""GPS receiver on a serial port: NMEA 0183 and u-blox UBX NAV-PVT, merged into one GpsFix per epoch.

The port is opened with pyserial in non-blocking mode (``timeout=0``), so the same object serves a
blocking caller (:meth:`GpsReceiver.read_fix`) and an asyncio reader (``loop.add_reader(rx.fileno(),
...)`` calling :meth:`GpsReceiver.read_available`).

Epochs: a receiver outputs one burst of sentences per fix. GGA and RMC carry the UTC time of the fix;
VTG and GSA do not and belong to the burst they arrive in. A burst is complete when it holds every
sentence type the previous burst held (learned, so a receiver configured for GGA+RMC is not kept
waiting for a GSA), or at the latest when the next burst begins. Its ``t_s`` is the instant the fix is
valid for on the injected clock: the epoch's UTC mapped through :class:`ValidityClock` (the receive
time of its first sentence, less the latency jitter, less the receiver's own ``latency_s``).

A UBX NAV-PVT message is a complete epoch by itself; with ``protocol="auto"`` it takes precedence over
NMEA for :data:`UBX_PRECEDENCE_S` after it was seen (the receiver would otherwise report each epoch
twice), because only NAV-PVT carries a vertical velocity and accuracies.

The serial line is an edge where faults are expected: garbage bytes, bad checksums and malformed
sentences are counted and skipped; a vanished device is closed, counted and reopened with back-off
on later calls. Only :meth:`GpsReceiver.start` raises (:class:`GpsError`), when the port cannot be opened.
"""

from __future__ import annotations

import calendar
import contextlib
import logging
import math
import os
import re
import select
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import serial

from drivers import mtk, ubx
from drivers.nmea import MAX_SENTENCE_LEN, Gga, Gsa, NmeaError, PmtkAck, Rmc, Sentence, Vtg, decode
from hilnav.samples import FIX_2D, FIX_3D, FIX_NONE, GpsFix

log = logging.getLogger(__name__)

Protocol = Literal["auto", "nmea", "ubx"]
UBX_PRECEDENCE_S = 2.0
REOPEN_BACKOFF_MIN_S = 0.5
REOPEN_BACKOFF_MAX_S = 8.0
#: bytes read per call before handing control back (64 kB is > 5 s of 115200 Bd)
READ_CHUNK_B = 4096
READ_MAX_B = 65536
_LINE_MAX_B = MAX_SENTENCE_LEN + 2  # with CR LF
# searched with the regex engine, not byte by byte in Python: what ends an NMEA line (its LF, or the
# start of the next frame), and what starts a frame
_NMEA_STOP = re.compile(rb"[\n$\xb5]")
_FRAME_START = re.compile(rb"[$\xb5]")


class GpsError(RuntimeError):
    """The GPS port cannot be used; the message says what to check."""


class ValidityClock:
    """Maps a receiver's time of fix onto the host clock, so that a GpsFix carries the instant it is valid
    for, not the instant its bytes arrived.

    ``t_fix_s`` is what the receiver says: UTC seconds of the day (GGA, RMC) or GPS seconds of the week
    (NAV-PVT ``iTOW``), unwrapped across midnight or the week's end (``wrap_s``). Receive time minus fix
    time is the offset between the two clocks plus that epoch's output latency; its minimum over the
    last :data:`WINDOW` epochs is the offset plus the smallest latency seen. So
    ``t_valid = t_fix + min(t_rx - t_fix) - latency_s``: what varies from epoch to epoch (where the burst
    sits on a slow link, when the reader woke up) is removed, and ``latency_s`` is the receiver's own
    smallest output latency, which no host can observe (a datasheet or a bench figure; 0 by default).
    An offset :data:`JUMP_S` below the window's (the receiver's clock was set forward, another receiver on
    a reopened port) starts the window again; one above it is a late delivery and keeps its receive
    time, unless :data:`LATE_EPOCHS` come in a row (the clock was set back). Without a fix time the
    receive time is used.
    """

    WINDOW = 64  # epochs: 6.4 s at 10 Hz, so a host clock 100 ppm off drifts < 1 ms across it
    JUMP_S = 1.0
    LATE_EPOCHS = 10  # this many late epochs in a row are a new offset, not a late delivery

    def __init__(self, wrap_s: float, latency_s: float = 0.0) -> None:
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ValueError(f"GPS latency_s must be a finite number >= 0 s, got {latency_s!r}")
        self.wrap_s = wrap_s
        self.latency_s = latency_s
        self._offsets: deque[float] = deque(maxlen=self.WINDOW)
        self._base_s = 0.0  # whole wraps added to the receiver's time
        self._last_fix_s = -math.inf
        self._last_t_s = -math.inf
        self._late = 0
        self.resets = 0

    def reset(self) -> None:
        self._offsets.clear()
        self._base_s = 0.0
        self._last_fix_s = -math.inf

    def map(self, t_fix_s: float, t_rx: float) -> float:
        if not math.isfinite(t_fix_s):
            return t_rx
        fix = t_fix_s + self._base_s
        if fix < self._last_fix_s - 0.5 * self.wrap_s:  # midnight / the end of the GPS week
            self._base_s += self.wrap_s
            fix += self.wrap_s
        offset = t_rx - fix
        if self._offsets:
            best = min(self._offsets)
            if offset < best - self.JUMP_S:  # sooner than the link allows: the receiver's clock moved on
                self._offsets.clear()
                self.resets += 1
            elif offset > best + self.JUMP_S:
                # late: the host held the reader up, or the receiver's clock was set back. The bytes'
                # arrival is the best bound for one epoch; a run of them is a new offset
                self._late += 1
                if self._late < self.LATE_EPOCHS:
                    self._last_fix_s = fix
                    self._last_t_s = max(self._last_t_s, t_rx)
                    return t_rx
                self._offsets.clear()
                self.resets += 1
        self._late = 0
        self._offsets.append(offset)
        self._last_fix_s = fix
        # never later than the bytes' arrival, never before the previous fix's instant
        t = min(fix + min(self._offsets) - self.latency_s, t_rx)
        t = max(t, min(self._last_t_s, t_rx))
        self._last_t_s = t
        return t


# --- byte stream -> frames -----------------------------------------------------------------------
class StreamFramer:
    """Splits a serial byte stream into NMEA lines and checksum-verified UBX frames.

    Bytes that start neither (other than CR/LF between sentences) are counted in ``bytes_garbage``.
    An NMEA line is cut where a new ``$`` or a UBX sync begins before its line end, so a truncated
    sentence costs only itself. ``ubx_checksum_errors`` counts UBX frames whose Fletcher sum fails.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bytes_garbage = 0
        self.ubx_checksum_errors = 0

    def feed(self, data: bytes) -> list[tuple[str, Any]]:
        """Returns ("nmea", line_bytes) and ("ubx", (cls, id, payload)) items in stream order."""
        buf = self._buf
        buf.extend(data)
        out: list[tuple[str, Any]] = []
        i = 0
        n = len(buf)
        while i < n:
            b = buf[i]
            if b == 0x24:  # '$'
                limit = min(n, i + _LINE_MAX_B)
                stop = _NMEA_STOP.search(buf, i + 1, limit)
                end = stop.start() if stop is not None else limit
                if end < n and buf[end] == 0x0A:
                    out.append(("nmea", bytes(buf[i : end + 1])))
                    i = end + 1
                elif end < n and buf[end] in (0x24, 0xB5):
                    out.append(("nmea", bytes(buf[i:end])))  # truncated: the decoder rejects it
                    i = end
                elif end - i >= _LINE_MAX_B:
                    out.append(("nmea", bytes(buf[i:end])))  # oversize: rejected as malformed
                    i = end
                else:
                    break  # incomplete line: wait for more bytes
            elif b == 0xB5:
                if n - i < 2:
                    break
                if buf[i + 1] != 0x62:
                    self.bytes_garbage += 1
                    i += 1
                    continue
                if n - i < 6:
                    break
                length = buf[i + 4] | (buf[i + 5] << 8)
                if length > ubx.MAX_PAYLOAD:
                    self.bytes_garbage += 1  # a false sync inside garbage
                    i += 1
                    continue
                total = 8 + length
                if n - i < total:
                    break
                body = bytes(buf[i + 2 : i + 6 + length])
                if ubx.fletcher8(body) != (buf[i + 6 + length], buf[i + 7 + length]):
                    self.ubx_checksum_errors += 1
                    i += 2  # resynchronise after the false or corrupt sync
                    continue
                out.append(("ubx", (body[0], body[1], body[4:])))
                i += total
            else:  # up to the next frame start: CR/LF between sentences, anything else is garbage
                start = _FRAME_START.search(buf, i)
                j = start.start() if start is not None else n
                self.bytes_garbage += j - i - buf.count(b"\r", i, j) - buf.count(b"\n", i, j)
                i = j
        del buf[:i]
        return out


# --- NMEA epoch assembly -------------------------------------------------------------------------
_TIMED = (Gga, Rmc)
_UNTIMED = (Vtg, Gsa)


@dataclass
class _Epoch:
    key: float
    t_rx: float
    parts: dict[str, Sentence] = field(default_factory=dict)
    emitted: bool = False


def _epoch_fix(ep: _Epoch, device_id: str, t_s: float) -> GpsFix | None:
    gga = ep.parts.get("GGA")
    if not isinstance(gga, Gga):
        return None
    gsa = ep.parts.get("GSA")
    vtg = ep.parts.get("VTG")
    rmc = ep.parts.get("RMC")
    if gga.quality == 0:
        fix_type = FIX_NONE
    elif isinstance(gsa, Gsa):
        fix_type = {1: FIX_NONE, 2: FIX_2D, 3: FIX_3D}[gsa.fix_dim]
    else:
        fix_type = FIX_3D if math.isfinite(gga.alt_msl_m) else FIX_2D
    speed, course = math.nan, math.nan
    if isinstance(vtg, Vtg):
        speed, course = vtg.speed_mps, vtg.course_deg
    if (not math.isfinite(speed)) and isinstance(rmc, Rmc):
        speed, course = rmc.speed_mps, rmc.course_deg
    if math.isfinite(speed) and not math.isfinite(course) and speed == 0.0:
        course = 0.0  # receivers leave the course empty at standstill
    vn = speed * math.cos(math.radians(course))
    ve = speed * math.sin(math.radians(course))
    hdop = gga.hdop
    if not math.isfinite(hdop) and isinstance(gsa, Gsa):
        hdop = gsa.hdop
    return GpsFix(
        t_s=t_s,
        fix_type=fix_type,
        lat_deg=gga.lat_deg,
        lon_deg=gga.lon_deg,
        alt_msl_m=gga.alt_msl_m,
        vn_mps=vn,
        ve_mps=ve,
        num_sv=gga.num_sv,
        hdop=hdop,
        vdop=gsa.vdop if isinstance(gsa, Gsa) else math.nan,
        device_id=device_id,
    )


class EpochAssembler:
    """Merges the GGA/RMC/VTG/GSA of one UTC epoch into one GpsFix (see the module docstring)."""

    def __init__(self, device_id: str = "gps0", clock: ValidityClock | None = None) -> None:
        self.device_id = device_id
        self.clock = clock  # None: a fix carries the receive time of its epoch's first sentence
        self._pending: _Epoch | None = None
        # the sentence types of the last complete epoch; None until one epoch has been seen whole
        self._expected: frozenset[str] | None = None

    def add(self, sentence: Sentence, t_rx: float) -> list[GpsFix]:
        out: list[GpsFix] = []
        if isinstance(sentence, _TIMED):
            kind = "GGA" if isinstance(sentence, Gga) else "RMC"
            key = sentence.utc_time_s if math.isfinite(sentence.utc_time_s) else -1.0
            p = self._pending
            if p is None or p.key != key or kind in p.parts:
                out.extend(self._finish())
                self._pending = _Epoch(key=key, t_rx=t_rx)
        elif isinstance(sentence, _UNTIMED):
            kind = "VTG" if isinstance(sentence, Vtg) else "GSA"
            if self._pending is None or kind in self._pending.parts:
                return out  # no epoch to attach it to: its time is unknown
        else:
            return out
        p = self._pending
        assert p is not None
        p.parts[kind] = sentence
        if not p.emitted and "GGA" in p.parts and self._expected is not None and self._expected <= p.parts.keys():
            fix = self._fix(p)
            p.emitted = True
            if fix is not None:
                out.append(fix)
        return out

    def _finish(self) -> list[GpsFix]:
        p = self._pending
        self._pending = None
        if p is None:
            return []
        if "GGA" in p.parts:
            self._expected = frozenset(p.parts)
        if p.emitted:
            return []
        fix = self._fix(p)
        return [fix] if fix is not None else []

    def _fix(self, p: _Epoch) -> GpsFix | None:
        t_s = p.t_rx if self.clock is None or p.key < 0.0 else self.clock.map(p.key, p.t_rx)
        return _epoch_fix(p, self.device_id, t_s)

    def flush(self) -> list[GpsFix]:
        """Emit a pending epoch now (end of a stream)."""
        return self._finish()


def nav_pvt_fix(pvt: ubx.NavPvt, t_s: float, device_id: str = "gps0") -> GpsFix:
    """A NAV-PVT as a GpsFix; velD is positive down, as vz_down_mps."""
    if not pvt.gnss_fix_ok or pvt.fix_type not in (2, 3, 4):
        fix_type = FIX_NONE
    else:
        fix_type = FIX_2D if pvt.fix_type == 2 else FIX_3D
    return GpsFix(
        t_s=t_s,
        fix_type=fix_type,
        lat_deg=pvt.lat_deg,
        lon_deg=pvt.lon_deg,
        alt_msl_m=pvt.alt_msl_m,
        vn_mps=pvt.vn_mps,
        ve_mps=pvt.ve_mps,
        vz_down_mps=pvt.vd_mps,
        num_sv=pvt.num_sv,
        alt_std_m=pvt.v_acc_m,
        vz_std_mps=pvt.s_acc_mps,
        device_id=device_id,
    )


# --- the receiver --------------------------------------------------------------------------------
#: no receiver date before this is right (2026-01-01T00:00:00Z, the floor of the signing timestamps,
#: hilnav.telemetry.signing.SIGNING_EARLIEST_UNIX_S): a receiver without an almanac reports its firmware's
#: epoch, and a week-number rollover puts it 19.6 years back
UTC_EARLIEST_UNIX_S = float(calendar.timegm((2026, 1, 1, 0, 0, 0)))
#: successive RMC times must agree with the receive clock to this much; a jump is taken only after it
#: held for UTC_CONFIRM_SENTENCES sentences in a row (a receiver that corrects its time; not a glitch)
UTC_MAX_JUMP_S = 2.0
UTC_CONFIRM_SENTENCES = 10


class UtcTracker:
    """UNIX time from the receiver: the last valid RMC's date and time and when it was received.

    Plausibility (the date lifts the MAVLink signing timestamp, whose ceiling checks it again against
    the board's other clocks): a date before :data:`UTC_EARLIEST_UNIX_S` is refused, and a time that
    jumps against the receive clock by more than :data:`UTC_MAX_JUMP_S` is taken only once it held for
    :data:`UTC_CONFIRM_SENTENCES` sentences. ``implausible_dates`` and ``time_jumps_refused`` count them.
    """

    def __init__(self) -> None:
        self._utc: tuple[float, float] | None = None  # (UNIX seconds, receive time)
        self._candidate: tuple[float, float] | None = None  # a jumped time waiting for confirmation
        self._confirmations = 0
        self.implausible_dates = 0
        self.time_jumps_refused = 0

    @staticmethod
    def _agrees(ref: tuple[float, float] | None, unix_s: float, t_rx: float) -> bool:
        return ref is not None and abs(unix_s - (ref[0] + (t_rx - ref[1]))) <= UTC_MAX_JUMP_S

    def note(self, sentence: Sentence, t_rx: float) -> None:
        if not (isinstance(sentence, Rmc) and sentence.valid and sentence.date is not None
                and math.isfinite(sentence.utc_time_s)):
            return
        y, mo, d = sentence.date
        unix_s = calendar.timegm((y, mo, d, 0, 0, 0)) + sentence.utc_time_s
        if unix_s < UTC_EARLIEST_UNIX_S:
            self.implausible_dates += 1
            return
        if self._utc is not None and not self._agrees(self._utc, unix_s, t_rx):
            if self._agrees(self._candidate, unix_s, t_rx):
                self._confirmations += 1
            else:
                self._confirmations = 1
            self._candidate = (unix_s, t_rx)
            if self._confirmations < UTC_CONFIRM_SENTENCES:
                self.time_jumps_refused += 1
                return
        self._candidate, self._confirmations = None, 0
        self._utc = (unix_s, t_rx)

    def unix_time_s(self, now_s: float) -> float | None:
        """UNIX time at ``now_s`` (the receiver's clock), or None before a valid RMC or when the last is over
        10 s old. A board without a real-time clock has no other."""
        if self._utc is None or not 0.0 <= now_s - self._utc[1] <= 10.0:
            return None
        return self._utc[0] + (now_s - self._utc[1])


class GpsReceiver:
    """A GPS receiver on ``port``. The constructor checks the settings and opens nothing; :meth:`start`
    (or ``with``) opens the port and sets the receiver up, raising :class:`GpsError` if the port cannot
    be opened.

    Counters: ``sentences_ok``, ``checksum_errors`` (NMEA missing/wrong checksum and UBX Fletcher
    failures), ``malformed``, ``bytes_garbage``, ``ubx_ok``, ``fixes``, ``port_errors`` (the device
    vanished or failed), ``reopens`` (successful reopens; the file descriptor has changed), ``time_jumps``
    (the receiver's time jumped against the host clock).
    ``setup_problems`` lists what the MTK set-up could not confirm.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        protocol: Protocol = "auto",
        *,
        mtk_setup: bool = False,
        target_baud: int | None = None,
        rate_hz: float | None = None,
        ack_timeout_s: float = 1.0,
        device_id: str = "gps0",
        latency_s: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if protocol not in ("auto", "nmea", "ubx"):
            raise ValueError(f"GpsReceiver: protocol={protocol!r}; choose 'auto', 'nmea' or 'ubx'")
        if not mtk_setup and (target_baud is not None or rate_hz is not None):
            raise ValueError("GpsReceiver: target_baud and rate_hz are sent as PMTK commands; set mtk_setup=True")
        if mtk_setup:  # validate before touching the port
            if target_baud is not None:
                mtk.set_baud(target_baud)
            if rate_hz is not None:
                mtk.set_rate(rate_hz)
        self.port = port
        self.baudrate = baudrate
        self.protocol: Protocol = protocol
        self.device_id = device_id
        self.ack_timeout_s = ack_timeout_s
        self._clock = clock
        self._sleep = sleep
        self._framer = StreamFramer()
        # time of validity from the receiver's own time: UTC of day in NMEA, GPS time of week in UBX
        # (they differ by the leap seconds, so each has its own mapping)
        self._nmea_clock = ValidityClock(86400.0, latency_s)
        self._ubx_clock = ValidityClock(604800.0, latency_s)
        self._epochs = EpochAssembler(device_id, self._nmea_clock)
        self._queue: deque[GpsFix] = deque()
        self._acks: dict[int, int] = {}
        self.utc = UtcTracker()  # GPS time (UNIX) for MAVLink signing
        self._last_ubx_s = -math.inf
        self.sentences_ok = 0
        self._nmea_checksum_errors = 0
        self.malformed = 0
        self.ubx_ok = 0
        self.fixes = 0
        self.port_errors = 0
        self.reopens = 0
        self.setup_problems: list[str] = []
        self._decoder_bug_logged = False
        self._backoff_s = REOPEN_BACKOFF_MIN_S
        self._reopen_at_s = 0.0
        self._ser: serial.Serial | None = None
        self._setup = (mtk_setup, target_baud, rate_hz)
        self.started = False

    def start(self) -> None:
        """Open the port and set the receiver up (UBX: NAV-PVT every epoch; MTK: the PMTK set-up)."""
        if self.started:
            return
        try:
            self._ser = self._open(self.baudrate)
        except (OSError, serial.SerialException) as exc:
            raise GpsError(
                f"cannot open GPS port {self.port}: {exc}; check the device path and that the user is in "
                "the dialout group"
            ) from None
        self.started = True
        if self.protocol == "ubx":
            self._write(ubx.cfg_msg_rate(ubx.CLS_NAV, ubx.ID_NAV_PVT, 1))
        mtk_setup, target_baud, rate_hz = self._setup
        if mtk_setup:
            self.setup_problems = mtk_configure(self, target_baud, rate_hz)

    # --- counters ---------------------------------------------------------------------------------
    @property
    def bytes_garbage(self) -> int:
        return self._framer.bytes_garbage

    @property
    def checksum_errors(self) -> int:
        return self._nmea_checksum_errors + self._framer.ubx_checksum_errors

    def counters(self) -> dict[str, int]:
        """All counters by name, for health reports."""
        return {
            "sentences_ok": self.sentences_ok,
            "checksum_errors": self.checksum_errors,
            "malformed": self.malformed,
            "bytes_garbage": self.bytes_garbage,
            "ubx_ok": self.ubx_ok,
            "fixes": self.fixes,
            "port_errors": self.port_errors,
            "reopens": self.reopens,
            # the receiver's time jumped against the host clock (ValidityClock.JUMP_S)
            "time_jumps": self._nmea_clock.resets + self._ubx_clock.resets,
        }

    # --- port -------------------------------------------------------------------------------------
    def _open(self, baudrate: int) -> serial.Serial:
        return serial.Serial(port=self.port, baudrate=baudrate, timeout=0, write_timeout=1.0)

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def fileno(self) -> int:
        """The port's file descriptor for a selector, or -1 while the port is closed (after a fault)."""
        return self._ser.fileno() if self._ser is not None else -1

    def close(self) -> None:
        if self._ser is not None:
            with contextlib.suppress(OSError, serial.SerialException):
                self._ser.close()
            self._ser = None

    def __enter__(self) -> GpsReceiver:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _lost(self, exc: BaseException) -> None:
        if self.port_errors == 0 or self._backoff_s == REOPEN_BACKOFF_MIN_S:
            log.warning("GPS port %s failed (%s); reopening with back-off", self.port, exc)
        self.port_errors += 1
        self.close()
        self._reopen_at_s = self._clock() + self._backoff_s

    def _maybe_reopen(self) -> None:
        if self._clock() < self._reopen_at_s:
            return
        try:
            self._ser = self._open(self.baudrate)
        except (OSError, serial.SerialException):
            self._backoff_s = min(REOPEN_BACKOFF_MAX_S, 2.0 * self._backoff_s)
            self._reopen_at_s = self._clock() + self._backoff_s
            return
        self.reopens += 1
        self._nmea_clock.reset()  # the receiver may have been replaced or restarted meanwhile
        self._ubx_clock.reset()
        self._backoff_s = REOPEN_BACKOFF_MIN_S
        log.info("GPS port %s reopened", self.port)

    def _write(self, data: bytes | str) -> bool:
        raw = data.encode("ascii") + b"\r\n" if isinstance(data, str) else data
        if self._ser is None:
            return False
        try:
            self._ser.write(raw)
            self._ser.flush()
        except (OSError, serial.SerialException) as exc:
            self._lost(exc)
            return False
        return True

    def _read_bytes(self) -> bytes:
        if self._ser is None:
            if not self.started:  # never opened: nothing to reopen
                return b""
            self._maybe_reopen()
            if self._ser is None:
                return b""
        ser = self._ser
        try:
            queued = ser.in_waiting  # TIOCINQ: what the kernel holds now
            if queued:
                # one read of all of it (pyserial's read(n) costs a select per call, and one more to
                # learn that nothing is left)
                return os.read(ser.fileno(), min(queued, READ_MAX_B))
            # nothing queued: pyserial's read tells a device that hung up (readable, yet no data: a
            # USB adapter pulled) from a quiet line, and raises for it
            return bytes(ser.read(READ_CHUNK_B))
        except (BlockingIOError, InterruptedError):
            return b""  # taken by nobody else, but a non-blocking fd may still say "later"
        except (OSError, serial.SerialException) as exc:
            self._lost(exc)
        return b""

    # --- decoding ---------------------------------------------------------------------------------
    def _handle(self, data: bytes, t_rx: float) -> list[GpsFix]:
        fixes: list[GpsFix] = []
        for kind, item in self._framer.feed(data):
            if kind == "ubx":
                fixes.extend(self._handle_ubx(item, t_rx))
                continue
            try:
                sentence = decode(item)
            except NmeaError as exc:
                if exc.kind == "checksum":
                    self._nmea_checksum_errors += 1
                else:
                    self.malformed += 1
                continue
            except Exception:  # a decoder bug must not end the reader: count the line, say so once
                self.malformed += 1
                if not self._decoder_bug_logged:
                    log.exception("GPS: unexpected error decoding %r (counted as malformed)", item)
                    self._decoder_bug_logged = True
                continue
            self.sentences_ok += 1
            self.utc.note(sentence, t_rx)
            if isinstance(sentence, PmtkAck):
                self._acks[sentence.command] = sentence.flag
                continue
            epoch_fixes = self._epochs.add(sentence, t_rx)
            if self.protocol == "ubx" or (
                self.protocol == "auto" and t_rx - self._last_ubx_s < UBX_PRECEDENCE_S
            ):
                continue
            fixes.extend(epoch_fixes)
        self.fixes += len(fixes)
        return fixes

    def _handle_ubx(self, item: tuple[int, int, bytes], t_rx: float) -> list[GpsFix]:
        cls, msg_id, payload = item
        self.ubx_ok += 1
        if (cls, msg_id) != (ubx.CLS_NAV, ubx.ID_NAV_PVT):
            return []
        try:
            pvt = ubx.decode_nav_pvt(payload)
        except ValueError:
            self.malformed += 1
            return []
        if not (-90.0 <= pvt.lat_deg <= 90.0 and -180.0 <= pvt.lon_deg <= 180.0):
            # the checksum holds but the position is off the Earth (a receiver or link fault the Fletcher
            # sum cannot see): refused like an NMEA position out of range (nmea._latlon)
            self.malformed += 1
            return []
        self._last_ubx_s = t_rx
        if self.protocol == "nmea":
            return []
        return [nav_pvt_fix(pvt, self._ubx_clock.map(pvt.itow_ms / 1000.0, t_rx), self.device_id)]

    def read_available(self) -> list[GpsFix]:
        """Every fix completed by the bytes now in the OS buffer (and any queued). Never blocks, never raises."""
        fixes = list(self._queue)
        self._queue.clear()
        data = self._read_bytes()
        if data:
            fixes.extend(self._handle(data, self._clock()))
        return fixes

    def _wait_readable(self, timeout_s: float) -> None:
        if self._ser is None:
            self._sleep(min(timeout_s, 0.05))
            return
        try:
            select.select([self._ser.fileno()], [], [], max(0.0, min(timeout_s, 0.05)))
        except (OSError, ValueError) as exc:
            self._lost(exc)

    def _pump_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Read and decode (queueing fixes) until ``done()`` or the timeout; on the injected clock and
        at most as long in real time, so a virtual clock that nobody advances cannot hang us."""
        deadline = self._clock() + timeout_s
        real_deadline = time.monotonic() + timeout_s
        while True:
            if done():
                return True
            self._queue.extend(self.read_available())
            if done():
                return True
            now, real_now = self._clock(), time.monotonic()
            if now >= deadline or real_now >= real_deadline:
                return False
            self._wait_readable(min(deadline - now, real_deadline - real_now))

    def read_fix(self, timeout_s: float) -> GpsFix | None:
        """The next fix, waiting at most ``timeout_s``; None if none came."""
        self._pump_until(lambda: bool(self._queue), timeout_s)
        return self._queue.popleft() if self._queue else None


def send_pmtk(rx: GpsReceiver, sentence: str, command: int, timeout_s: float | None = None) -> str | None:
    """Send a PMTK sentence and wait for ``$PMTK001,<command>,3``; None if acknowledged, else the problem."""
    rx._acks.pop(command, None)
    if not rx._write(sentence):
        return f"{sentence}: could not write to {rx.port}"
    ok = rx._pump_until(lambda: command in rx._acks, rx.ack_timeout_s if timeout_s is None else timeout_s)
    if not ok:
        return f"{sentence}: no PMTK001 acknowledgement within {rx.ack_timeout_s:g} s (not an MTK receiver?)"
    flag = rx._acks[command]
    if flag != 3:
        return f"{sentence}: receiver answered PMTK001,{command},{flag} ({mtk.ACK_FLAGS.get(flag, 'unknown')})"
    return None


def mtk_configure(rx: GpsReceiver, target_baud: int | None, rate_hz: float | None) -> list[str]:
    """The MTK set-up of a started receiver: the baud rate (PMTK251, confirmed by a valid sentence at the
    new rate), the sentence selection (PMTK314) and the fix rate (PMTK220). Returns what it could not
    confirm (each also logged)."""
    problems: list[str] = []
    if target_baud is not None and target_baud != rx.baudrate:
        # PMTK251 is not acknowledged: the receiver switches at once; confirm with a valid sentence
        rx._write(mtk.set_baud(target_baud))
        rx._sleep(0.05)  # let the command leave the UART before the line speed changes
        rx.close()
        rx.baudrate = target_baud
        try:
            rx._ser = rx._open(target_baud)
        except (OSError, serial.SerialException) as exc:
            rx._lost(exc)
        before = rx.sentences_ok
        if not rx._pump_until(lambda: rx.sentences_ok > before, max(rx.ack_timeout_s, 1.5)):
            problems.append(
                f"no valid sentence at {target_baud} Bd after {mtk.set_baud(target_baud)}: the receiver "
                "may still be at the old rate (power-cycle it, or set the old rate as gps baud)"
            )
    for sentence, cmd in (
        (mtk.set_output(), mtk.CMD_SET_OUTPUT),
        *(((mtk.set_rate(rate_hz), mtk.CMD_SET_RATE),) if rate_hz is not None else ()),
    ):
        problem = send_pmtk(rx, sentence, cmd)
        if problem:
            problems.append(problem)
    for p in problems:
        log.warning("GPS set-up on %s: %s", rx.port, p)
    return problems


__all__ = ["EpochAssembler", "GpsError", "GpsReceiver", "StreamFramer", "mtk_configure", "nav_pvt_fix", "send_pmtk"]
