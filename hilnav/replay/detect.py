"""Recognise a log by its content (not only its extension) and import it as :class:`LogData`.

- a directory of ``.hrec`` files, or a file starting with the recording magic: hilnav's own recording
- ``ULog`` + 0x01 0x12 0x35: a PX4 ULog (ULog file format, header magic)
- 0xA3 0x95: an ArduPilot DataFlash binary log (HEAD_BYTE1/2 of every message)
- ``FMT,``: an ArduPilot DataFlash text log (as MAVExplorer writes them)

A log may also be named by an ``http://``, ``https://`` or ``file://`` URL (hilnav.replay.fetch): the
file is fetched into the cache and read from there, but the log keeps the URL as its name, so that the
results do not depend on where the cache is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hilnav.logdata import SAMPLE_RANK, LogData, Reference, count_irregularities, median_rate_hz, sample_times
from hilnav.replay.dataflash import read_dataflash
from hilnav.replay.fetch import is_url, local_path, url_suffix
from hilnav.replay.record import FILE_SUFFIX, MAGIC, read_recording, recording_files
from hilnav.replay.ulog import read_ulog
from hilnav.samples import PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution

ULOG_MAGIC = b"ULog\x01\x12\x35"
_KIND = {**SAMPLE_RANK, NavSolution: len(SAMPLE_RANK)}  # a recording's item types
DATAFLASH_MAGIC = bytes((0xA3, 0x95))
_EXPECTED_SUFFIX = {"dataflash": (".bin", ".log"), "ulog": (".ulg",), "hilnav": (FILE_SUFFIX, "")}


class LogFormatError(ValueError):
    """A path that is not a log hilnav can replay; the message names it and the expected kinds."""


def detect_format(path: str | Path) -> str:
    """``"hilnav"``, ``"ulog"`` or ``"dataflash"``; LogFormatError naming the file otherwise."""
    p = Path(path)
    if p.is_dir():
        if recording_files(p):
            return "hilnav"
        raise LogFormatError(f"{p}: a directory without {FILE_SUFFIX} files is not a hilnav recording")
    try:
        with p.open("rb") as fh:
            head = fh.read(16)
    except FileNotFoundError:
        raise LogFormatError(f"{p}: no such file; pass a .bin, .ulg or a recording directory") from None
    except OSError as exc:
        raise LogFormatError(f"{p}: cannot read: {exc.strerror}") from None
    if head.startswith(MAGIC):
        return "hilnav"
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_MAGIC):
        return "dataflash"
    if head.lstrip().startswith(b"FMT,"):
        return "dataflash"
    raise LogFormatError(
        f"{p}: not a log hilnav can replay (first bytes {head[:8].hex(' ')}); expected a hilnav "
        "recording (directory or .hrec), an ArduPilot DataFlash .bin/.log or a PX4 .ulg"
    )


def read_hilnav(path: str | Path) -> LogData:
    """A hilnav recording as LogData: samples in recorded (= fused) order, recorded solutions as reference.

    The samples are not re-sorted or filtered: the service fused them in this order, and a replay
    with the same settings must reproduce its output exactly. Irregularities are counted only.
    """
    reader = read_recording(path)
    items = list(reader)
    # each item's kind and each sample's time by C-level maps, the streams picked out by numpy masks: a
    # recording holds hundreds of thousands of items, and a Python test per item and per stream was over a
    # quarter of reading them
    kind = np.fromiter(map(_KIND.__getitem__, map(type, items)), dtype=np.int8, count=len(items))
    solution = kind == _KIND[NavSolution]
    samples: list[ImuSample | BaroSample | GpsFix]
    if solution.any():
        every = np.fromiter(items, dtype=object, count=len(items))
        recorded: list[NavSolution] = every[solution].tolist()
        samples = every[~solution].tolist()
        kind = kind[~solution]
    else:
        recorded, samples = [], items  # type: ignore[assignment]
    nav = [s for s in recorded if s.phase == PHASE_NAV]
    nav_t = np.array([s.t_s for s in nav], dtype=float)
    nav_h = np.array([s.alt_m for s in nav], dtype=float)
    nav_v = np.array([s.vz_down_mps for s in nav], dtype=float)
    counters = {f"recording_{k}": v for k, v in reader.counters.items()}
    notes: list[str] = []
    if reader.counters["sessions"] > 1:
        notes.append(f"{reader.counters['sessions']} service runs in one directory: replayed one after the other")
    rates: dict[str, float] = {}
    t = sample_times(samples)
    for name, cls in (("imu", ImuSample), ("baro", BaroSample), ("gps", GpsFix)):
        times = t[kind == _KIND[cls]]
        count_irregularities(name, times, counters)
        counters[f"{name}_samples"] = times.size
        rates[name] = median_rate_hz(times)
    reference = None
    if nav_t.size:
        order = np.argsort(nav_t, kind="stable")
        reference = Reference("hilnav (recorded)", nav_t[order], nav_h[order], nav_v[order])
    if reader.meta:
        notes.append(f"recording meta: {reader.meta[0]}")
    return LogData(str(path), "hilnav", samples, reference, counters, rates, notes, recorded)


def load_log(path: str | Path, imu_instance: int = 0, baro_instance: int = 0, gps_instance: int = 0) -> LogData:
    """Import any supported log, from a path or a URL; a note says so when the extension disagrees with
    the content. The LogData's ``path`` is ``path`` as given (a URL stays the URL)."""
    name = str(path)
    url = is_url(name)
    local = local_path(name) if url else path  # a path as given: the log's name is its text
    try:
        data = _load_local(local, imu_instance, baro_instance, gps_instance)
    except (ValueError, OSError) as exc:
        if not url:
            raise
        # the message names the cached copy: name the URL instead (the copy is an implementation detail)
        msg = str(exc).replace(str(local), name)
        raise (LogFormatError(msg) if isinstance(exc, ValueError) else OSError(msg)) from None
    if url:
        data.path = name
        data.notes = [n.replace(str(local), name) for n in data.notes]
    suffix = url_suffix(name) if url else Path(path).suffix.lower()
    if not Path(local).is_dir() and suffix not in _EXPECTED_SUFFIX[data.format]:
        data.notes.append(f"the content is {data.format}, whatever the extension {suffix or '(none)'} says")
    if not data.samples:
        raise LogFormatError(f"{name}: the log holds no IMU, baro or GPS samples")
    return data


def _load_local(path: str | Path, imu_instance: int, baro_instance: int, gps_instance: int) -> LogData:
    fmt = detect_format(path)
    if fmt == "hilnav":
        return read_hilnav(path)
    if fmt == "ulog":
        return read_ulog(path, imu_instance, baro_instance, gps_instance)
    return read_dataflash(path, imu_instance, baro_instance, gps_instance)


__all__ = ["LogFormatError", "detect_format", "load_log", "read_hilnav"]
