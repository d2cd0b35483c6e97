"""ArduPilot DataFlash logs (``.bin``, and the text ``.log`` form) -> hilnav samples, with pymavlink.

Messages used (field names as ArduPilot logs them; both the old ``TimeMS`` and the new ``TimeUS``
schemas):

- ``IMU`` (``IMU2``/``IMU3`` in old logs, an ``I`` instance field in new ones): GyrX..Z rad/s and
  AccX..Z m/s², body FRD — the same axes and signs as :class:`~hilnav.samples.ImuSample`.
- ``BARO`` (``BAR2``...): ``Alt`` m relative to the altitude at start-up, ``Press`` Pa, ``Temp`` °C.
  ``alt_m`` is delivered as logged; the estimator learns the datum from GPS.
- ``GPS`` (``GPS2``...): ``Status`` (0 no GPS, 1 no fix, 2 2-D, 3 3-D, 4+ DGPS/RTK — the MAVLink
  GPS_FIX_TYPE values), ``Alt`` m AMSL, ``VZ`` m/s positive down, ``Lat``/``Lng`` deg, ``NSats``,
  ``HDop``. Old logs put the GPS time of week in ``TimeMS`` and the boot time in ``T``: the sample
  time is ``T`` there, ``TimeUS`` otherwise.
- The autopilot's estimate: ``XKF1`` (EKF3), else ``NKF1`` (EKF2), else ``EKF1`` (EKF1); core 0 where
  a ``C`` field exists. ``PD`` is down from the EKF origin and ``VD`` down-positive: altitude AMSL =
  origin altitude − PD. The origin altitude is the ``ORGN`` message (Type 0, the EKF origin) when the
  log has one; otherwise the median of GPS Alt + PD over the first ten 3-D fixes after the EKF has
  started (ArduPilot sets the origin from GPS in the same way); which one was used is in ``notes``.

pymavlink's reader skips damaged bytes itself and complains on stderr; those complaints are
counted (``dataflash_reader_warnings``) rather than printed.

Reading a binary log: pymavlink's indexer finds every message and the formats (``FMT``); the messages
used are then read from those offsets as numpy columns, one structured view per message type, with
pymavlink's own conversions (:func:`_value_column`), instead of one ``DFMessage`` object and one
attribute lookup per field and message. The reader's clock (``init_clock``, the GPS time base of
``DFMessage._timestamp``) is not set up: the sample times are the logged ``TimeUS``/``TimeMS``. Text
logs, and binary ones whose formats the columns cannot take (a message type defined twice
differently, a field missing), are read one message at a time with ``recv_match``: the same samples
(``tests/replay/test_dataflash.py`` compares both on every shared log).
"""

from __future__ import annotations

import contextlib
import functools
import io
import itertools
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.logdata import LogData, Reference, merge, tidy_streams
from hilnav.samples import BUILDERS, BaroSample, GpsFix, ImuSample

EKF_TYPES = ("XKF1", "NKF1", "EKF1")
_ORIGIN_FIXES = 10


def _instance_names(base: str, alt: str, instance: int) -> str:
    """Old logs name the second instance IMU2/BAR2/GPS2; new ones use an ``I`` field."""
    if instance == 0:
        return base
    return f"{alt}{instance + 1}"


def _selected(m: Any, mtype: str, f: set[str], base: str, old_name: str, instance: int) -> bool:
    """Whether a message belongs to the chosen sensor instance, in either schema."""
    if "I" in f:
        return mtype == base and int(m.I) == instance
    return mtype == old_name


def _time_s(m: Any, fields: set[str], gps_old: bool = False) -> float:
    if "TimeUS" in fields:
        return float(m.TimeUS) * 1e-6
    if gps_old and "T" in fields:
        return float(m.T) * 1e-3
    return float(m.TimeMS) * 1e-3


def _fields(m: Any) -> set[str]:
    return set(m.get_fieldnames())


@contextlib.contextmanager
def _captured_fd2(sink: io.StringIO) -> Iterator[None]:
    """Collect what is written to file descriptor 2 (pymavlink's C indexer complains there)."""
    fd2 = 2  # C's stderr, whatever Python's sys.stderr is at the moment
    try:
        os.fstat(fd2)
    except OSError:  # no stderr at all (a daemon started without one)
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        sys.stderr.flush()
        saved = os.dup(fd2)
        os.dup2(tmp.fileno(), fd2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, fd2)
            os.close(saved)
            tmp.seek(0)
            sink.write(tmp.read().decode("utf-8", "replace"))


def open_reader(path: str | Path, clock: bool = True) -> Any:
    """A pymavlink DataFlash reader for a binary or a text log (recognised by content); ``clock=False``
    skips the binary reader's clock set-up (a pass over the log's first messages up to a GPS time,
    ~70 ms of the ~75 ms it takes to open log171.bin here), which the samples do not use."""
    from pymavlink import DFReader

    p = str(path)
    if _is_binary(p):
        if clock:
            return DFReader.DFReader_binary(p, zero_time_base=False)
        return _binary_reader_class()(p, zero_time_base=False)
    return DFReader.DFReader_text(p, zero_time_base=False)


def _is_binary(path: str | Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(2) == bytes((0xA3, 0x95))


@functools.cache
def _binary_reader_class() -> type:
    from pymavlink import DFReader

    class IndexReader(DFReader.DFReader_binary):
        """The binary reader without its clock: every ``DFMessage._timestamp`` stays 0."""

        def init_clock(self) -> None:
            self.clock = None  # DFReader._set_time skips a reader without a clock

    return IndexReader


_IMU, _BARO, _GPS = BUILDERS[ImuSample], BUILDERS[BaroSample], BUILDERS[GpsFix]


def read_dataflash(
    path: str | Path, imu_instance: int = 0, baro_instance: int = 0, gps_instance: int = 0, columns: bool = True
) -> LogData:
    """Import an ArduPilot DataFlash log (see the module docstring for the messages and units).

    ``columns=False`` reads a binary log one message at a time, as a text log is (the reference the
    column reading is tested against)."""
    counters: dict[str, int] = {}
    notes: list[str] = []
    warnings = io.StringIO()
    imu_type = _instance_names("IMU", "IMU", imu_instance)
    baro_type = _instance_names("BARO", "BAR", baro_instance)
    gps_type = _instance_names("GPS", "GPS", gps_instance)
    types = _Types(imu_type, baro_type, gps_type, imu_instance, baro_instance, gps_instance)
    with (
        _captured_fd2(warnings),
        contextlib.redirect_stderr(warnings),
        contextlib.redirect_stdout(warnings),
    ):
        binary = _is_binary(path)
        reader = open_reader(path, clock=not (columns and binary))
        found = _read_columns(reader, types) if columns and binary else None
        if found is None:
            found = _read_messages(reader, types, counters)
        reader.close()
    imu, baro, gps, ekf, origin_alt = found
    _summarise_complaints(warnings.getvalue(), counters, notes)
    if not imu:
        raise ValueError(
            f"{path}: no {imu_type} messages (instance {imu_instance}): no raw IMU data to replay; "
            "check the log's LOG_BITMASK or choose another IMU instance"
        )
    imu_t, baro_t, gps_t, rates = tidy_streams(imu, baro, gps, counters)
    reference = _ekf_reference(ekf, origin_alt, gps_t, notes, counters)  # type: ignore[arg-type]
    return LogData(str(path), "dataflash", merge(imu_t, baro_t, gps_t), reference, counters, rates, notes)


@dataclass(frozen=True)
class _Types:
    """The message types of the chosen sensor instances (old logs: IMU2, BAR2, GPS2; new: an I field)."""

    imu: str
    baro: str
    gps: str
    imu_instance: int
    baro_instance: int
    gps_instance: int

    @property
    def wanted(self) -> set[str]:
        return {"IMU", self.imu, "BARO", self.baro, "GPS", self.gps, "ORGN", *EKF_TYPES}


# what read_dataflash gathers before tidying: IMU, baro and GPS samples in log order, the EKF's
# (t, PD, VD) per EKF type, the ORGN altitude
_Found = tuple[list[ImuSample], list[BaroSample], list[GpsFix], dict[str, list[tuple[float, float, float]]],
               float | None]


def _read_messages(reader: Any, types: _Types, counters: dict[str, int]) -> _Found:
    """The messages one at a time, through pymavlink's ``DFMessage`` objects."""
    imu: list[ImuSample] = []
    baro: list[BaroSample] = []
    gps: list[GpsFix] = []
    ekf: dict[str, list[tuple[float, float, float]]] = {t: [] for t in EKF_TYPES}
    origin_alt: float | None = None
    imu_type, baro_type, gps_type = types.imu, types.baro, types.gps
    imu_instance, baro_instance, gps_instance = types.imu_instance, types.baro_instance, types.gps_instance
    wanted = types.wanted
    fieldcache: dict[str, set[str]] = {}
    while True:
        m = reader.recv_match(type=wanted)
        if m is None:
            break
        mtype = m.get_type()
        f = fieldcache.get(mtype)
        if f is None:
            f = fieldcache[mtype] = _fields(m)
        try:
            if mtype in (imu_type, "IMU"):
                if not _selected(m, mtype, f, "IMU", imu_type, imu_instance):
                    continue
                imu.append(
                    ImuSample(
                        _time_s(m, f),
                        float(m.AccX), float(m.AccY), float(m.AccZ),
                        float(m.GyrX), float(m.GyrY), float(m.GyrZ),
                        float(m.Temp) if "Temp" in f else math.nan,
                        device_id=f"imu{imu_instance}",
                    )
                )
            elif mtype in (baro_type, "BARO"):
                if not _selected(m, mtype, f, "BARO", baro_type, baro_instance):
                    continue
                baro.append(
                    BaroSample(
                        _time_s(m, f), float(m.Press), float(m.Temp), float(m.Alt),
                        device_id=f"baro{baro_instance}",
                    )
                )
            elif mtype in (gps_type, "GPS"):
                if not _selected(m, mtype, f, "GPS", gps_type, gps_instance):
                    continue
                status = int(m.Status)
                gps.append(
                    GpsFix(
                        _time_s(m, f, gps_old=True),
                        status,
                        lat_deg=float(m.Lat),
                        lon_deg=float(m.Lng),
                        alt_msl_m=float(m.Alt),
                        vz_down_mps=float(m.VZ) if status >= 3 else math.nan,
                        num_sv=int(m.NSats),
                        hdop=float(m.HDop),
                        device_id=f"gps{gps_instance}",
                    )
                )
            elif mtype in EKF_TYPES:
                if "C" in f and int(m.C) != 0:
                    continue
                ekf[mtype].append((_time_s(m, f), float(m.PD), float(m.VD)))
            elif mtype == "ORGN" and origin_alt is None and ("Type" not in f or int(m.Type) == 0):
                origin_alt = float(m.Alt)
        except (AttributeError, TypeError, ValueError, OverflowError):
            counters["dataflash_bad_records"] = counters.get("dataflash_bad_records", 0) + 1
    return imu, baro, gps, ekf, origin_alt


# struct codes of pymavlink's formats (DFReader.FORMAT_TO_STRUCT) as numpy's, little-endian
_NUMPY_CODES = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8",
                "e": "<f2", "f": "<f4", "d": "<f8"}
_STRUCT_ITEM = re.compile(r"(\d*)([A-Za-z?])")
_FMT_TYPE = 0x80  # the FMT message's own type, its first byte the type it defines
_HEADER_LEN = 3  # A3 95 type


def _dtype(fmt: Any) -> np.dtype | None:
    """A message type's payload as a numpy structured dtype named by its columns (None when the
    format does not map field for field, or its length is not the FMT's)."""
    items = _STRUCT_ITEM.findall(fmt.msg_struct.lstrip("<"))
    if len(items) != len(fmt.columns):
        return None
    parts = []
    for (count, code), name in zip(items, fmt.columns, strict=True):
        if code == "s" and count:
            parts.append((name, f"S{count}"))
        elif not count and code in _NUMPY_CODES:
            parts.append((name, _NUMPY_CODES[code]))
        else:
            return None
    try:
        dt = np.dtype(parts)
    except (ValueError, TypeError):  # a column name twice, or empty
        return None
    return dt if dt.itemsize == fmt.len - _HEADER_LEN else None


def _value_column(rec: np.ndarray, fmt: Any, name: str) -> np.ndarray:
    """One field of every message as pymavlink's ``DFMessage.__getattr__`` gives it: the value as
    the format's type (int, float), then the format's multiplier, a fraction applied as a division
    by its inverse as pymavlink does (``v /= 1/mult``: 1e-7 degrees of ``L`` are not quite a
    multiplication by 1e-7)."""
    i = fmt.colhash[name]
    raw = rec[name]
    v = raw.astype(np.float64) if fmt.msg_types[i] is float else raw.astype(raw.dtype.newbyteorder("="))
    mult = fmt.msg_mults[i]
    if mult is not None:
        v = v / (1 / mult) if 0.0 < mult < 1.0 else v * mult
    return v


class _Columns:
    """The messages of one type as numpy columns, from pymavlink's index of the log. ``usable``: the
    type is in the log with messages and its format maps onto columns (else ``present`` says whether
    there is anything the columns cannot take)."""

    def __init__(self, reader: Any, data: bytes, name: str) -> None:
        self.name = name
        mid = reader.name_to_id.get(name)
        fmt = None if mid is None else reader.formats.get(mid)
        self.present = fmt is not None and len(reader.offsets[mid]) > 0
        self.fmt = fmt
        self.fields: set[str] = set() if fmt is None else set(fmt.columns)
        dtype = None if fmt is None else _dtype(fmt)
        self.usable = self.present and dtype is not None
        if fmt is None or dtype is None:
            self.offsets = np.zeros(0, dtype=np.int64)
            self.rec = np.zeros(0)
            return
        offs = np.asarray(reader.offsets[mid], dtype=np.int64)
        # the last message may be cut short by the end of the file: pymavlink stops before it
        offs = offs[offs + fmt.len <= len(data)]
        self.offsets = offs
        every_byte = np.ndarray((len(data) - dtype.itemsize + 1,), dtype=dtype, buffer=data, strides=(1,))
        self.rec = every_byte[offs + _HEADER_LEN]  # a copy: nothing keeps the file's buffer

    def takes(self, *needed: str) -> bool:
        """Usable, with a time and the ``needed`` fields (a message without them is a bad record to
        the message reader: it counts those)."""
        return self.usable and self.has(*needed) and (self.has("TimeUS") or self.has("TimeMS"))

    def __len__(self) -> int:
        return int(self.offsets.size)

    def col(self, name: str) -> np.ndarray:
        return _value_column(self.rec, self.fmt, name)

    def time_s(self, gps_old: bool = False) -> np.ndarray:
        """As :func:`_time_s`."""
        if "TimeUS" in self.fields:
            return self.col("TimeUS").astype(np.float64) * 1e-6
        if gps_old and "T" in self.fields:
            return self.col("T").astype(np.float64) * 1e-3
        return self.col("TimeMS").astype(np.float64) * 1e-3

    def has(self, *names: str) -> bool:
        return all(n in self.fields for n in names)


def _defined_once(reader: Any, data: bytes, names: set[str]) -> bool:
    """Whether every type of ``names`` in the log has one definition (a type whose FMT message comes
    again with other content changes its layout there: only the message reader follows that)."""
    ids = {reader.name_to_id[n] for n in names if n in reader.name_to_id}
    seen: dict[int, bytes] = {}
    length = reader.formats[_FMT_TYPE].len
    for ofs in reader.offsets[_FMT_TYPE]:
        body = data[ofs + _HEADER_LEN : ofs + length]
        t = body[0] if body else -1
        if t in ids and seen.setdefault(t, body) != body:
            return False
    return True


def _sensor_rows(reader: Any, data: bytes, base: str, chosen: str, instance: int,
                 needed: tuple[str, ...]) -> list[tuple[_Columns, np.ndarray]] | None:
    """The messages of the chosen sensor instance as ``_selected`` picks them: per type with rows,
    its columns and the rows' mask; None when a type lacks a needed field (the message reader counts
    such records as bad)."""
    out = []
    for name in dict.fromkeys((chosen, base)):
        c = _Columns(reader, data, name)
        if not c.present:
            continue
        if not c.takes(*needed):
            return None
        if "I" in c.fields:
            keep = (c.col("I") == instance) if name == base else np.zeros(len(c), dtype=bool)
        else:
            keep = np.full(len(c), name == chosen)
        out.append((c, keep))
    return out


def _in_log_order(parts: list[tuple[np.ndarray, list[Any]]]) -> list[Any]:
    """Rows of several message types merged by their offsets in the log (the order recv_match gives)."""
    if len(parts) == 1:
        return parts[0][1]
    offs = np.concatenate([o for o, _ in parts])
    rows = [r for _, rs in parts for r in rs]
    return [rows[i] for i in np.argsort(offs, kind="stable").tolist()]


def _read_columns(reader: Any, types: _Types) -> _Found | None:
    """The samples from pymavlink's index as numpy columns; None when the log needs the message reader."""
    data = bytes(reader.data_map)
    if not _defined_once(reader, data, types.wanted):
        return None
    nan = math.nan
    imu_parts = []
    sel = _sensor_rows(reader, data, "IMU", types.imu, types.imu_instance,
                       ("AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ"))
    if sel is None:
        return None
    dev = f"imu{types.imu_instance}"
    for c, keep in sel:
        n = int(np.sum(keep))
        temp = c.col("Temp")[keep].astype(np.float64).tolist() if c.has("Temp") else [nan] * n
        cols = [c.time_s()[keep].tolist(), *(c.col(k)[keep].astype(np.float64).tolist()
                                             for k in ("AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ"))]
        imu_parts.append((c.offsets[keep], list(map(_IMU, *cols, temp, itertools.repeat(dev, n)))))
    baro_parts = []
    sel = _sensor_rows(reader, data, "BARO", types.baro, types.baro_instance, ("Press", "Temp", "Alt"))
    if sel is None:
        return None
    dev = f"baro{types.baro_instance}"
    for c, keep in sel:
        cols = [c.time_s()[keep].tolist(), *(c.col(k)[keep].astype(np.float64).tolist()
                                             for k in ("Press", "Temp", "Alt"))]
        baro_parts.append((c.offsets[keep], list(map(_BARO, *cols, itertools.repeat(dev, int(np.sum(keep)))))))
    gps_parts = []
    sel = _sensor_rows(reader, data, "GPS", types.gps, types.gps_instance,
                       ("Status", "Lat", "Lng", "Alt", "VZ", "NSats", "HDop"))
    if sel is None:
        return None
    dev = f"gps{types.gps_instance}"
    for c, keep in sel:
        n = int(np.sum(keep))
        status = c.col("Status")[keep].astype(np.int64)
        vz = np.where(status >= 3, c.col("VZ")[keep].astype(np.float64), nan)
        f = [c.col(k)[keep].astype(np.float64).tolist() for k in ("Lat", "Lng", "Alt")]
        rest = [nan] * n
        gps_parts.append((c.offsets[keep], list(map(
            _GPS, c.time_s(gps_old=True)[keep].tolist(), status.tolist(), *f, rest, rest, vz.tolist(),
            c.col("NSats")[keep].astype(np.int64).tolist(), c.col("HDop")[keep].astype(np.float64).tolist(),
            rest, rest, rest, itertools.repeat(dev, n)))))
    ekf: dict[str, list[tuple[float, float, float]]] = {}
    for name in EKF_TYPES:
        c = _Columns(reader, data, name)
        ekf[name] = []
        if not c.present:
            continue
        if not c.takes("PD", "VD"):
            return None
        keep = c.col("C") == 0 if c.has("C") else np.ones(len(c), dtype=bool)
        ekf[name] = list(zip(c.time_s()[keep].tolist(), c.col("PD")[keep].astype(np.float64).tolist(),
                             c.col("VD")[keep].astype(np.float64).tolist(), strict=True))
    origin_alt = None
    c = _Columns(reader, data, "ORGN")
    if c.present:
        if not (c.usable and c.has("Alt")):
            return None
        first = np.flatnonzero(c.col("Type") == 0) if c.has("Type") else np.arange(len(c))
        if first.size:
            origin_alt = float(c.col("Alt")[first[0]])
    return (_in_log_order(imu_parts) if imu_parts else [], _in_log_order(baro_parts) if baro_parts else [],
            _in_log_order(gps_parts) if gps_parts else [], ekf, origin_alt)


_BAD_AT = re.compile(r"bad header .* at (\d+)")
_SKIPPED = re.compile(r"Skipped (\d+) bad bytes")


def _summarise_complaints(text: str, counters: dict[str, int], notes: list[str]) -> None:
    """pymavlink's complaints as counts: damaged regions and bytes (its indexer names every bad byte)."""
    offsets: list[int] = []
    skipped = 0
    other: list[str] = []
    for line in text.splitlines():
        if not line.strip():
            continue
        if m := _BAD_AT.search(line):
            offsets.append(int(m.group(1)))
        elif m := _SKIPPED.search(line):
            skipped += int(m.group(1))
        else:
            other.append(line.strip())
    if offsets:
        offsets.sort()
        regions = 1 + sum(1 for a, b in itertools.pairwise(offsets) if b - a > 1)
        counters["dataflash_damaged_regions"] = regions
        counters["dataflash_damaged_bytes"] = len(offsets)
        notes.append(f"pymavlink: {regions} damaged regions ({len(offsets)} bytes) skipped, first at {offsets[0]}")
    elif skipped:
        counters["dataflash_damaged_regions"] = 1
        counters["dataflash_damaged_bytes"] = skipped
    if other:
        counters["dataflash_reader_warnings"] = len(other)
        more = f" (+{len(other) - 1} more)" if len(other) > 1 else ""
        notes.append(f"pymavlink: {other[0]}{more}")


def _ekf_reference(
    ekf: dict[str, list[tuple[float, float, float]]],
    origin_alt: float | None,
    gps: list[GpsFix],
    notes: list[str],
    counters: dict[str, int],
) -> Reference | None:
    name = next((t for t in EKF_TYPES if ekf[t]), None)
    if name is None:
        notes.append("no EKF1/NKF1/XKF1 messages: no autopilot estimate to compare with")
        return None
    rows = np.array(sorted(ekf[name]), dtype=float)
    keep = np.concatenate(([True], np.diff(rows[:, 0]) > 0))
    counters[f"{name.lower()}_duplicates"] = int(np.sum(~keep))
    rows = rows[keep & np.all(np.isfinite(rows), axis=1)]
    t, pd, vd = rows[:, 0], rows[:, 1], rows[:, 2]
    if origin_alt is not None:
        notes.append(f"{name}: EKF origin altitude {origin_alt:.2f} m AMSL from the ORGN message")
    else:
        # the EKF origin is set from GPS when the EKF starts using it: the first 3-D fixes after
        # the EKF has output a solution give origin = Alt_GPS + PD at the same instant
        fixes = [g for g in gps if g.valid and g.t_s >= t[0]][:_ORIGIN_FIXES]
        if not fixes:
            notes.append(f"{name}: no ORGN message and no 3-D GPS fix: no AMSL autopilot estimate")
            return None
        ft = np.array([g.t_s for g in fixes])
        fa = np.array([g.alt_msl_m for g in fixes])
        origin_alt = float(np.median(fa + np.interp(ft, t, pd)))
        notes.append(
            f"{name}: no ORGN message; EKF origin altitude {origin_alt:.2f} m AMSL = median of "
            f"GPS Alt + PD over the first {len(fixes)} 3-D fixes (from t = {ft[0]:.1f} s)"
        )
    return Reference(name, t, origin_alt - pd, vd)


__all__ = ["EKF_TYPES", "open_reader", "read_dataflash"]
