"""hilnav's recording format: every raw sample the service fuses and every solution it streams.

A recording is a directory of files ``NNNNNN.hrec`` (six decimal digits, in write order). A new
:class:`Recorder` never touches an existing file: it numbers its first file after the highest one
already present, so a directory may hold several runs ("sessions", told apart by the header).
:func:`read_recording` reads a directory (or one file) back, in file order.

File layout (all integers little-endian)
----------------------------------------
Header, 32 bytes::

    magic        8 bytes  89 48 4E 52 0D 0A 1A 0A   ("\\x89HNR\\r\\n\\x1a\\n": a 7-bit or newline-
                                                     converting copy shows at once, as in PNG)
    version      u16      2
    header_len   u16      32
    session_id   u64      wall-clock start of the run in microseconds (the same in all its files)
    file_index   u32      0, 1, 2 ... within the session (rotation)
    reserved     u32      0
    header_crc   u32      CRC-32 (zlib) of the 28 bytes above

then records, each::

    sync    u8    0xA5 (a reader that meets damage looks for the next sync byte)
    type    u8    see below
    length  u16   payload length in bytes
    payload       ``length`` bytes
    crc     u32   CRC-32 (zlib) of type, length and payload

Record types and payloads (``struct`` codes; ``d`` float64, ``h`` int16, ``H`` uint16, ``?`` bool;
a string field is a ``H`` index into the file's string table)::

    0x01 STRING  H index, then UTF-8 text    declares a string (device id, mode, phase) before use
    0x02 META    UTF-8 JSON object            free-form run information (config, versions)
    0x03 END     Q records in this file       written at rotation and close: the file is complete
    0x10 IMU     ImuSample   t_s ax ay az gx gy gz temp_c (8d), device_id (H)
    0x11 BARO    BaroSample  t_s pressure_pa temp_c alt_m (4d), device_id (H)
    0x12 GPS     GpsFix      t_s (d) fix_type (h) lat lon alt_msl vn ve vz_down (6d) num_sv (H)
                             hdop vdop alt_std vz_std (4d) device_id (H)
    0x20 NAV     NavSolution t_s alt vz_down alt_std vz_std (5d) mode phase (2H) gps_valid (?)
                             accel_bias baro_bias baro_alt lat lon roll pitch alt_innov_ratio
                             c1 c2 c3 (11d) inputs_rejected repairs (2I) degraded (?)

The field order is that of the dataclasses in :mod:`hilnav.samples`; a field added there without
a new format version fails ``tests/replay/test_replay_record.py``. Values are float64, so a
recording is lossless. The service writes the samples in the order it fuses them, and each
solution it records is the state right after the IMU sample of its ``t_s``, so a replay with the
same settings reproduces every recorded solution bit for bit (``hilnav replay`` checks and
reports it). The string table is per
file, so every file can be read alone. Size: 74 bytes per IMU record, 42 per baro, 102 per GPS, 150
per solution: about 18 kB/s (65 MB/h) for a 200 Hz IMU, 20 Hz baro, 10 Hz GPS and solutions.

Durability
----------
:meth:`Recorder.write` appends to a buffer in the process; the buffer goes to the operating system
(one ``os.write``) every ``flush_interval_s`` (1 s by default), when it exceeds ``buffer_bytes``, at
rotation and at close. Data handed to the OS survives the death of the process (SIGKILL, a crash):
the kernel writes it out anyway, so after a kill everything up to the last flush reads back. It does
not survive a power cut until the kernel has written it to the medium; that needs ``os.fsync``,
which on an SD card can block for tens of milliseconds and wears the card, so it runs only every
``fsync_interval_s`` (10 s by default; ``0`` or ``None`` = only at rotation and close). The
service's ``[record]`` table (hilnav.config) carries these settings. A write cut short
leaves a torn last record: its CRC (or its length) fails, the reader counts it in ``torn_tails`` and
stops reading that file. A damaged record in the middle is counted in ``crc_errors`` and the reader
resynchronises on the next valid record. A file without an END record (the writer was killed) is
counted in ``unclosed_files``; it is still read.

Rotation: when the next record would make the current file exceed ``max_file_bytes``, the file is
closed (END, flush, fsync) and the next one opened, with the META record and strings repeated.

Reading
-------
The reader takes a file whole. Its records up to the first one that needs a closer look (damaged,
torn, of an unknown type, a string declared twice or used before its declaration) are read at once:
a Python walk of the framing, one CRC-32 over the whole run compared with that of the same run of
zero records (CRC-32 is affine; only if they differ are the records' own CRCs computed, to find the
damaged one), each sample type's fields as numpy columns, the objects from
:func:`hilnav.samples.builder`. From that record on, the general path reads one record at a time,
resynchronising after damage. Both give the same items and counters (tested against each other on
damaged files). The format is unchanged by this: it is how version 2 is read.
"""

from __future__ import annotations

import contextlib
import json
import logging
import operator
import os
import re
import struct
import time
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.replay.gcpause import gc_paused
from hilnav.samples import BUILDERS, BaroSample, GpsFix, ImuSample, NavSolution

log = logging.getLogger(__name__)

MAGIC = b"\x89HNR\r\n\x1a\n"
VERSION = 2  # 2: NavSolution's inputs_rejected, repairs, degraded
SYNC = 0xA5
FILE_SUFFIX = ".hrec"
_FILE_RE = re.compile(r"^(\d{6})\.hrec$")

T_STRING = 0x01
T_META = 0x02
T_END = 0x03
T_IMU = 0x10
T_BARO = 0x11
T_GPS = 0x12
T_NAV = 0x20

_HEADER_BODY = struct.Struct("<8sHHQII")  # 28 bytes, then the CRC
_HEADER = struct.Struct("<8sHHQIII")  # 32 bytes
HEADER_LEN = _HEADER.size
_REC_HEAD = struct.Struct("<BBH")  # sync, type, length
_CRC = struct.Struct("<I")
_U16 = struct.Struct("<H")
_U64 = struct.Struct("<Q")
REC_OVERHEAD = _REC_HEAD.size + _CRC.size  # 8 bytes per record
_END_LEN = REC_OVERHEAD + _U64.size

Item = ImuSample | BaroSample | GpsFix | NavSolution

# (type code, class, struct codes in dataclass field order; "s" = string via the table)
_LAYOUTS: tuple[tuple[int, type, str], ...] = (
    (T_IMU, ImuSample, "dddddddds"),
    (T_BARO, BaroSample, "dddds"),
    (T_GPS, GpsFix, "dhddddddHdddds"),
    (T_NAV, NavSolution, "dddddss?dddddddddddII?"),
)


class RecordingError(ValueError):
    """A recording that cannot be read at all (not a recording, an unknown format version)."""


@dataclass(frozen=True)
class _Layout:
    code: int
    cls: type
    names: tuple[str, ...]
    st: struct.Struct
    string_pos: tuple[int, ...]
    getter: Callable[[Any], tuple[Any, ...]]


def _build_layouts() -> dict[int, _Layout]:
    out: dict[int, _Layout] = {}
    for code, cls, codes in _LAYOUTS:
        names = tuple(f.name for f in fields(cls))
        if len(names) != len(codes):  # pragma: no cover - caught by the test of the layouts
            raise RuntimeError(f"record layout of {cls.__name__} has {len(codes)} fields, class {len(names)}")
        st = struct.Struct("<" + codes.replace("s", "H"))
        pos = tuple(i for i, c in enumerate(codes) if c == "s")
        out[code] = _Layout(code, cls, names, st, pos, operator.attrgetter(*names))
    return out


LAYOUTS: dict[int, _Layout] = _build_layouts()
_BY_CLASS: dict[type, _Layout] = {lay.cls: lay for lay in LAYOUTS.values()}


_NP_CODES = {"d": "<f8", "h": "<i2", "H": "<u2", "I": "<u4", "?": "?"}


def _record_dtype(lay: _Layout) -> np.dtype:
    """The whole record (sync, type, length, payload, CRC) as a packed numpy structure."""
    codes = lay.st.format.lstrip("<")
    dtype = np.dtype(
        [("_sync", "u1"), ("_type", "u1"), ("_length", "<u2")]
        + [(name, _NP_CODES[c]) for name, c in zip(lay.names, codes)]
        + [("_crc", "<u4")]
    )
    if dtype.itemsize != REC_OVERHEAD + lay.st.size:  # pragma: no cover - a packed structure always fits
        raise RuntimeError(f"numpy layout of {lay.cls.__name__}: {dtype.itemsize} bytes, record {lay.st.size}")
    return dtype


def _crcs_hold(data: bytes, offsets: np.ndarray, lengths: np.ndarray, end: int) -> bool:
    """Whether every record at ``offsets`` (payload ``lengths``, the last one ending at ``end``) has
    its CRC right, in two ``crc32`` calls instead of one per record.

    CRC-32 is affine: after a message followed by its own CRC the register holds a constant, from
    any starting state the result depends on that state and the length only. So the CRC of the whole
    run, sync bytes and stored CRCs included, is the same for every run of valid records with those
    lengths, for instance for records of zeros with their CRCs, built here with numpy. A damaged run
    gives another value unless its errors, taken together, are a multiple of the CRC polynomial: the
    strength of one CRC-32 over the run (a corrupted record passes its own CRC with the same odds).
    """
    start = int(offsets[0])
    rel = offsets - start
    zeros = np.zeros(end - start, dtype=np.uint8)
    zeros[rel] = SYNC
    # the CRC of a zero body (type, length, payload: 3 + length bytes) of each size in the run
    by_size = np.zeros(65536, dtype="<u4")
    for size in np.flatnonzero(np.bincount(lengths, minlength=1)).tolist():
        by_size[size] = zlib.crc32(bytes(3 + size))
    body_crc = by_size[lengths]
    crc_bytes = body_crc.view(np.uint8).reshape(-1, 4)  # little-endian, as stored
    at = rel + 4 + lengths
    for j in range(4):
        zeros[at + j] = crc_bytes[:, j]
    return zlib.crc32(memoryview(data)[start:end]) == zlib.crc32(zeros.data)


def _walk(data: bytes, off: int) -> tuple[list[int], int]:
    """The records' framing from ``off``: each record's offset, by its length field, up to the first
    that does not fit in the file (torn, or a damaged length: the general path tells which); and
    where that walk stopped."""
    n = len(data)
    offs: list[int] = []
    add_off = offs.append
    last = n - REC_OVERHEAD
    while off <= last:
        end = off + 4 + (data[off + 2] | data[off + 3] << 8)
        if end + 4 > n:
            break
        add_off(off)
        off = end + 4
    return offs, off


#: rounds of :func:`_chain` before it leaves a file to :func:`_walk` (random payload bytes that chain
#: up as records for more than a few links are rare; a damaged file needs one round per record after
#: the damage)
_CHAIN_ROUNDS = 8


def _chain(data: bytes, off: int) -> tuple[list[int], int] | None:
    """What :func:`_walk` gives up to the first record without a sync byte, found by numpy instead of
    a Python loop over the records; None when it cannot tell in a few rounds (damage), or the file
    does not start with a record at ``off``.

    Every sync byte that is followed by a length fitting in the file is a candidate record; a
    candidate is kept while it is ``off`` or the end of a kept one. At the fixed point the kept
    candidates are exactly the walk from ``off`` (the first kept one that is not on the walk would
    be the end of an earlier kept one, which is on it), checked link by link before it is used.
    Where the walk meets a byte that is not a sync byte the chain ends; the records from there on
    are the general path's in either case (the first one is damaged)."""
    n = len(data)
    last = n - REC_OVERHEAD
    if off > last:
        return [], off
    buf = np.frombuffer(data, dtype=np.uint8)
    cand = np.flatnonzero(buf[off : last + 1] == SYNC) + off
    nxt = cand + REC_OVERHEAD + (buf[cand + 2].astype(np.int64) | buf[cand + 3].astype(np.int64) << 8)
    fits = nxt <= n
    cand, nxt = cand[fits], nxt[fits]
    ends = np.zeros(n + 1, dtype=bool)
    for _ in range(_CHAIN_ROUNDS):
        ends[nxt] = True
        ends[off] = True
        kept = ends[cand]
        ends[nxt] = False
        ends[off] = False
        if kept.all():
            break
        cand, nxt = cand[kept], nxt[kept]
    else:
        return None
    if not cand.size or cand[0] != off or not np.array_equal(cand[1:], nxt[:-1]):
        return None
    return cand.tolist(), int(nxt[-1])


_DTYPES: dict[int, np.dtype] = {code: _record_dtype(lay) for code, lay in LAYOUTS.items()}
# per record type code: the payload length of a sample type, _VARIABLE for the control records,
# _UNKNOWN for anything else
_VARIABLE = -1
_UNKNOWN = -2
_PAYLOAD_LEN = np.full(256, _UNKNOWN, dtype=np.int64)
_PAYLOAD_LEN[[T_STRING, T_META, T_END]] = _VARIABLE
for _code, _lay in LAYOUTS.items():
    _PAYLOAD_LEN[_code] = _lay.st.size

# one builder per record type (the general path keeps the class itself: the reference)
_BUILDERS: dict[int, Callable[..., Any]] = {code: BUILDERS[lay.cls] for code, lay in LAYOUTS.items()}


def _frame(rtype: int, payload: bytes) -> bytes:
    head = _REC_HEAD.pack(SYNC, rtype, len(payload))
    return head + payload + _CRC.pack(zlib.crc32(head[1:] + payload))


def recording_files(path: str | Path) -> list[Path]:
    """The ``.hrec`` files of a recording directory in write order (or ``[path]`` for one file)."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise RecordingError(f"{p}: no such recording (expected a directory of {FILE_SUFFIX} files)")
    return sorted(q for q in p.iterdir() if _FILE_RE.match(q.name))


# --------------------------------------------------------------------------------------------- writer


class Recorder:
    """Append-only writer of a recording directory (format in this module's docstring).

    ``write(item)`` takes ImuSample, BaroSample, GpsFix and NavSolution. It never raises for an I/O
    fault: a failed flush drops the buffered records, counts them in ``dropped`` and keeps
    ``last_error``; the next flush tries again. Owned by one thread or task (not thread-safe).
    ``clock`` decides when to flush (inject a virtual clock in tests).
    """

    def __init__(
        self,
        directory: str | Path,
        max_file_bytes: int = 64 * 1024 * 1024,
        flush_interval_s: float = 1.0,
        fsync_interval_s: float | None = 10.0,
        buffer_bytes: int = 256 * 1024,
        meta: Mapping[str, Any] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if max_file_bytes < 4096:
            raise ValueError(f"max_file_bytes must be >= 4096, got {max_file_bytes}")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        if fsync_interval_s is not None and not fsync_interval_s >= 0:
            raise ValueError(f"fsync_interval_s must be >= 0 (0 or None: never), got {fsync_interval_s}")
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(f"cannot create recording directory {self.directory}: {exc.strerror}") from None
        self.max_file_bytes = int(max_file_bytes)
        self.flush_interval_s = float(flush_interval_s)
        # 0 and None both mean: fsync only at rotation and close (a TOML config has no None)
        self.fsync_interval_s = fsync_interval_s or None
        self.buffer_bytes = int(buffer_bytes)
        self._meta_payload = json.dumps(dict(meta), sort_keys=True).encode() if meta else b""
        self._clock = clock
        self.session_id = int(time.time() * 1e6)
        self.records = 0
        self.bytes = 0
        self.files = 0
        self.dropped = 0
        self.flushes = 0
        self.fsyncs = 0
        self.write_errors = 0
        self.last_error = ""
        self.path: Path | None = None
        self._fd: int | None = None
        self._buf = bytearray()
        self._buf_records = 0
        self._file_bytes = 0
        self._file_records = 0
        self._file_index = 0
        self._strings: dict[str, int] = {}
        self._closed = False
        existing = [int(m.group(1)) for q in self.directory.iterdir() if (m := _FILE_RE.match(q.name))]
        self._next_number = max(existing, default=-1) + 1
        now = self._clock()
        self._last_flush = now
        self._last_fsync = now
        self._open_next()
        if self._fd is None:
            raise OSError(f"cannot record to {self.directory}: {self.last_error}")

    # -- public ---------------------------------------------------------------------------------

    @property
    def counters(self) -> dict[str, int]:
        return {
            "records": self.records,
            "bytes": self.bytes,
            "files": self.files,
            "dropped": self.dropped,
            "flushes": self.flushes,
            "fsyncs": self.fsyncs,
            "write_errors": self.write_errors,
        }

    def write(self, item: Item) -> None:
        """Append one sample or solution; flushes to the OS when ``flush_interval_s`` has passed."""
        if self._closed:
            self.dropped += 1
            return
        lay = _BY_CLASS.get(type(item))
        if lay is None:
            raise TypeError(f"Recorder.write takes a sample or a NavSolution, not {item!r}")
        values = lay.getter(item)
        need = lay.st.size + REC_OVERHEAD
        for i in lay.string_pos:
            if values[i] not in self._strings:
                need += REC_OVERHEAD + 2 + len(str(values[i]).encode())
        if self._file_records and self._file_bytes + need + _END_LEN > self.max_file_bytes:
            self._rotate()
        if lay.string_pos:
            row = list(values)
            for i in lay.string_pos:
                row[i] = self._string_index(row[i])
            values = tuple(row)
        try:
            payload = lay.st.pack(*values)
        except struct.error as exc:
            self.dropped += 1
            self._note_error(f"cannot encode {type(item).__name__}: {exc}")
            return
        self._append(lay.code, payload, count=True)
        now = self._clock()
        if now - self._last_flush >= self.flush_interval_s or len(self._buf) >= self.buffer_bytes:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        """Hand the buffer to the OS now (and fsync if ``fsync_interval_s`` has passed)."""
        now = self._clock() if now is None else now
        self._last_flush = now
        if self._fd is None and not self._closed:
            # the file could not be created (directory gone, disk full): drop, and try again
            self._drop_buffer()
            self._open_next()
        self._write_out()
        if self.fsync_interval_s is not None and now - self._last_fsync >= self.fsync_interval_s:
            self._fsync(now)

    def close(self) -> None:
        """Write the END record, flush, fsync and close. Further writes are counted as dropped."""
        if self._closed:
            return
        self._finish_file()
        self._closed = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals --------------------------------------------------------------------------------

    def _drop_buffer(self) -> None:
        self.dropped += self._buf_records
        self.records -= self._buf_records
        self._buf.clear()
        self._buf_records = 0
        # string declarations may have been lost with the records: declare them again
        self._strings.clear()

    def _write_out(self) -> None:
        if self._fd is None:
            self._drop_buffer()
            return
        if not self._buf:
            return
        data = bytes(self._buf)
        self._buf.clear()
        try:
            view = memoryview(data)
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
            self.bytes += len(data)
            self.flushes += 1
        except OSError as exc:
            self._buf += data  # for _drop_buffer's count; cleared there
            self._drop_buffer()
            self._note_error(f"write to {self.path} failed: {exc.strerror}")
        self._buf_records = 0

    def _note_error(self, message: str) -> None:
        if not self.last_error:
            log.error("recorder: %s (further errors are counted, not logged)", message)
        self.write_errors += 1
        self.last_error = message

    def _fsync(self, now: float) -> None:
        self._last_fsync = now
        if self._fd is None:
            return
        try:
            os.fsync(self._fd)
            self.fsyncs += 1
        except OSError as exc:
            self._note_error(f"fsync of {self.path} failed: {exc.strerror}")

    def _string_index(self, text: str) -> int:
        idx = self._strings.get(text)
        if idx is None:
            idx = len(self._strings)
            self._strings[text] = idx
            self._append(T_STRING, _U16.pack(idx) + text.encode(), count=False)
        return idx

    def _append(self, rtype: int, payload: bytes, count: bool) -> None:
        rec = _frame(rtype, payload)
        self._buf += rec
        self._file_bytes += len(rec)
        if count:
            self.records += 1
            self._buf_records += 1
            self._file_records += 1

    def _rotate(self) -> None:
        self._finish_file()
        self._file_index += 1
        self._open_next()

    def _finish_file(self) -> None:
        if self._fd is None:
            return
        self._buf += _frame(T_END, _U64.pack(self._file_records))
        now = self._clock()
        self.flush(now)
        self._fsync(now)
        try:
            os.close(self._fd)
        except OSError as exc:
            self._note_error(f"close of {self.path} failed: {exc.strerror}")
        self._fd = None

    def _open_next(self) -> None:
        while True:
            path = self.directory / f"{self._next_number:06d}{FILE_SUFFIX}"
            try:
                # O_EXCL: never append to (or truncate) a file of another run
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
                break
            except FileExistsError:
                self._next_number += 1
            except OSError as exc:
                self._fd = None
                self._note_error(f"cannot create {path}: {exc.strerror}")
                return
        body = _HEADER_BODY.pack(MAGIC, VERSION, HEADER_LEN, self.session_id, self._file_index, 0)
        head = body + _CRC.pack(zlib.crc32(body))
        if self._meta_payload:
            head += _frame(T_META, self._meta_payload)
        try:
            # the header goes out at once and alone: records must never land in a file without one
            view = memoryview(head)
            while view:
                view = view[os.write(fd, view) :]
        except OSError as exc:
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(path)  # a torn header: nothing of value, and the number is reused
            self._fd = None
            self._note_error(f"cannot write the header of {path}: {exc.strerror}")
            return
        self._next_number += 1
        self._fd = fd
        self.path = path
        self.files += 1
        self.bytes += len(head)
        self.flushes += 1
        self._strings = {}
        self._file_records = 0
        self._file_bytes = len(head)


# --------------------------------------------------------------------------------------------- reader


class RecordingReader:
    """Iterates the items of a recording in write order; counts what it had to skip.

    ``counters``: ``records`` (items yielded), ``files``, ``sessions``, ``torn_tails`` (an
    incomplete or damaged last record, skipped), ``crc_errors`` (damaged records followed by valid
    ones, skipped), ``skipped_bytes``, ``unclosed_files`` (no END record: the writer was killed),
    ``bad_headers`` (files that are not recordings, skipped), ``unknown_types``, ``unknown_strings``.
    ``meta`` holds the META records (one dict per file that has one).
    """

    def __init__(self, path: str | Path, types: tuple[type, ...] | None = None) -> None:
        self.path = Path(path)
        # record types to decode; the others are checked (CRC) and skipped without building objects
        wanted = tuple(LAYOUTS.values()) if types is None else tuple(_BY_CLASS[t] for t in types)
        self._layouts: dict[int, _Layout] = {lay.code: lay for lay in wanted}
        # a file's clean records are read all at once (_read_clean); False reads every record by
        # the general path, the reference the tests compare the quick one with
        self._batch = True
        self.files = recording_files(self.path)
        if not self.files:
            raise RecordingError(f"{self.path}: no {FILE_SUFFIX} files in this directory")
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "records", "files", "sessions", "torn_tails", "crc_errors", "skipped_bytes",
                "unclosed_files", "bad_headers", "unknown_types", "unknown_strings",
            ),
            0,
        )
        self.meta: list[dict[str, Any]] = []
        self._sessions: set[int] = set()

    def __iter__(self) -> Iterator[Item]:
        for path in self.files:
            # a whole file at a time: appending to a list is cheaper than a generator's turn per item
            with gc_paused():  # one object per record, none in a cycle (hilnav.replay.gcpause)
                items = self._read_file(path)
            yield from items

    def _read_file(self, path: Path) -> list[Item]:
        c = self.counters
        out: list[Item] = []  # (items from the bad-header returns; the reading below sets its own)
        data = path.read_bytes()
        if len(data) < HEADER_LEN or data[:8] != MAGIC:
            c["bad_headers"] += 1
            log.warning("%s: not a hilnav recording (bad magic), skipped", path)
            return out
        _magic, version, header_len, session, _index, _res, crc = _HEADER.unpack_from(data, 0)
        if zlib.crc32(data[:28]) != crc:
            c["bad_headers"] += 1
            log.warning("%s: recording header damaged (CRC), skipped", path)
            return out
        if version != VERSION:
            raise RecordingError(f"{path}: recording format version {version}; this hilnav reads {VERSION}")
        c["files"] += 1
        if session not in self._sessions:
            self._sessions.add(session)
            c["sessions"] = len(self._sessions)
        strings: dict[int, str] = {}
        off = header_len
        closed = False
        if self._batch:
            out, off, closed = self._read_clean(data, off, strings)
        else:
            out = []
        # the general path, one record at a time, from the first record the quick one did not take:
        # every record type, damage and resynchronisation
        layouts = self._layouts
        head_unpack = _REC_HEAD.unpack_from
        crc_unpack = _CRC.unpack_from
        crc32 = zlib.crc32
        append = out.append
        view = memoryview(data)
        n = len(data)
        while off < n:
            ok = False
            if data[off] == SYNC and off + 4 <= n:
                _s, rtype, length = head_unpack(data, off)
                end = off + 4 + length
                if end + 4 <= n and crc32(view[off + 1 : end]) == crc_unpack(data, end)[0]:
                    ok = True
            if not ok:
                nxt = self._resync(data, off + 1)
                if nxt < 0:
                    c["torn_tails"] += 1
                    c["skipped_bytes"] += n - off
                    break
                c["crc_errors"] += 1
                c["skipped_bytes"] += nxt - off
                off = nxt
                continue
            start = off + 4
            off = end + 4
            lay = layouts.get(rtype)
            if lay is not None:
                values = lay.st.unpack_from(data, start)
                if lay.string_pos:
                    row = list(values)
                    for i in lay.string_pos:
                        text = strings.get(row[i])
                        if text is None:
                            c["unknown_strings"] += 1
                            text = f"?{row[i]}"
                        row[i] = text
                    values = tuple(row)
                append(lay.cls(*values))
            elif rtype in LAYOUTS:
                pass  # a type the caller did not ask for
            elif rtype == T_STRING:
                strings[_U16.unpack_from(data, start)[0]] = bytes(view[start + 2 : end]).decode("utf-8", "replace")
            elif rtype == T_META:
                try:
                    self.meta.append(json.loads(bytes(view[start:end])))
                except ValueError:
                    c["crc_errors"] += 1
            elif rtype == T_END:
                closed = True
            else:
                c["unknown_types"] += 1
        c["records"] += len(out)
        if not closed:
            c["unclosed_files"] += 1
        return out

    def _read_clean(self, data: bytes, off: int, strings: dict[int, str]) -> tuple[list[Item], int, bool]:
        """The records from ``off`` on, all at once, up to the first one the general path must see:
        damaged or torn (sync, CRC, a length that is not its type's), of an unknown type, a string
        declared twice or used before its declaration, a META that is not JSON. Returns the items,
        the offset of that first record (``len(data)`` if none) and whether an END record was met;
        ``strings`` and ``self.meta`` get the declarations and META records read.

        Only the framing walk and the CRCs go record by record in Python; the fields come out of
        numpy as columns (a structured view of each record type at the records' offsets), the
        objects from the builders, and the items are put back in file order by their positions.
        """
        n = len(data)
        crc32 = zlib.crc32
        offs, walk_end = _chain(data, off) or _walk(data, off)
        if not offs:
            return [], walk_end, False
        buf = np.frombuffer(data, dtype=np.uint8)
        o = np.array(offs, dtype=np.int64)
        rtype = buf[o + 1]
        length = buf[o + 2].astype(np.int64) | (buf[o + 3].astype(np.int64) << 8)
        expect = _PAYLOAD_LEN[rtype]
        bad = (buf[o] != SYNC) | (expect == _UNKNOWN) | ((expect >= 0) & (expect != length))
        if not _crcs_hold(data, o, length, walk_end):
            # at least one record is damaged: which, from the records' own CRCs
            crcs = [crc32(data[a + 1 : a + 4 + b]) for a, b in zip(offs, length.tolist())]
            # every 4-byte little-endian word of the file, starting at each byte: the stored CRCs
            words = np.ndarray((n - 3,), dtype="<u4", buffer=data, strides=(1,))
            bad |= words[o + 4 + length] != np.array(crcs, dtype=np.uint32)
        k = int(np.argmax(bad)) if bad.any() else len(offs)

        def control(limit: int) -> tuple[int, dict[int, tuple[int, str]], list[Any], bool]:
            """STRING, META and END records before ``limit``, in order; the first one the general
            path must see instead cuts the run there."""
            declared: dict[int, tuple[int, str]] = {}  # index -> (record number, text)
            metas: list[Any] = []
            ended = False
            for j in np.flatnonzero(expect[:limit] == _VARIABLE).tolist():
                start = offs[j] + 4
                stop = start + int(length[j])
                kind = rtype[j]
                if kind == T_STRING:
                    if stop - start < 2:
                        return j, declared, metas, ended
                    idx = data[start] | data[start + 1] << 8
                    if idx in declared or idx in strings:
                        return j, declared, metas, ended
                    declared[idx] = (j, data[start + 2 : stop].decode("utf-8", "replace"))
                elif kind == T_META:
                    try:
                        metas.append(json.loads(data[start:stop]))
                    except ValueError:
                        return j, declared, metas, ended
                else:
                    ended = True
            return limit, declared, metas, ended

        k, declared, metas, ended = control(k)
        # a string used before its declaration (or never declared): the general path counts it
        known_at = np.full(65536, np.iinfo(np.int64).max, dtype=np.int64)
        for idx, (j, _text) in declared.items():
            known_at[idx] = j
        for idx in strings:
            known_at[idx] = -1
        # each decoded type's records as a structured array (a view of the file with a stride of one
        # byte, indexed by the records' offsets), with their positions in the file's record list
        per_type: list[tuple[_Layout, np.ndarray, np.ndarray]] = []
        for code, lay in self._layouts.items():
            pos = np.flatnonzero(rtype[:k] == code)
            if not pos.size:
                continue
            every_byte = np.ndarray((n - _DTYPES[code].itemsize + 1,), dtype=_DTYPES[code], buffer=data, strides=(1,))
            rec = every_byte[o[pos]]
            per_type.append((lay, pos, rec))
            for i in lay.string_pos:
                late = np.flatnonzero(known_at[rec[lay.names[i]]] >= pos)
                if late.size:
                    k = min(k, int(pos[late[0]]))
        if k < len(offs):
            k, declared, metas, ended = control(k)
        strings.update({idx: text for idx, (_j, text) in declared.items()})
        self.meta.extend(metas)
        # the items, each type's built from its columns, put back in file order
        slots = np.empty(k, dtype=object)
        wanted = np.zeros(k, dtype=bool)
        table = np.empty(65536, dtype=object)
        for idx, text in strings.items():
            table[idx] = text
        for lay, pos, rec in per_type:
            m = int(np.searchsorted(pos, k))  # the records before the cut
            pos, rec = pos[:m], rec[:m]
            cols = [rec[name].tolist() for name in lay.names]
            for i in lay.string_pos:
                cols[i] = table[rec[lay.names[i]]].tolist()
            slots[pos] = np.fromiter(map(_BUILDERS[lay.code], *cols), dtype=object, count=m)
            wanted[pos] = True
        items: list[Item] = slots[wanted].tolist()
        return items, (offs[k] if k < len(offs) else walk_end), ended

    @staticmethod
    def _resync(data: bytes, start: int) -> int:
        """Offset of the next valid record at or after ``start``, or -1."""
        n = len(data)
        pos = data.find(SYNC, start)
        while pos >= 0 and pos + REC_OVERHEAD <= n:
            _s, _t, length = _REC_HEAD.unpack_from(data, pos)
            end = pos + 4 + length
            if end + 4 <= n and zlib.crc32(data[pos + 1 : end]) == _CRC.unpack_from(data, end)[0]:
                return pos
            pos = data.find(SYNC, pos + 1)
        return -1


def read_recording(path: str | Path, types: tuple[type, ...] | None = None) -> RecordingReader:
    """A reader of the recording at ``path`` (a directory or one ``.hrec`` file); iterate it once.

    ``types`` limits the items yielded (e.g. ``(ImuSample, BaroSample, GpsFix)`` for a replay that
    does not need the recorded solutions); the others are still checked, so the counters are whole.
    """
    return RecordingReader(path, types)


def is_recording_file(head: bytes) -> bool:
    """Whether the first bytes of a file are a hilnav recording header."""
    return head[:8] == MAGIC


__all__ = [
    "HEADER_LEN",
    "LAYOUTS",
    "MAGIC",
    "VERSION",
    "Item",
    "Recorder",
    "RecordingError",
    "RecordingReader",
    "is_recording_file",
    "read_recording",
    "recording_files",
]
