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
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.logdata import LogData, Reference, merge, tidy_streams
from hilnav.samples import BaroSample, GpsFix, ImuSample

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


def open_reader(path: str | Path) -> Any:
    """A pymavlink DataFlash reader for a binary or a text log (recognised by content)."""
    from pymavlink import DFReader

    p = str(path)
    with open(p, "rb") as fh:
        head = fh.read(3)
    if head[:2] == bytes((0xA3, 0x95)):
        return DFReader.DFReader_binary(p, zero_time_base=False)
    return DFReader.DFReader_text(p, zero_time_base=False)


def read_dataflash(
    path: str | Path, imu_instance: int = 0, baro_instance: int = 0, gps_instance: int = 0
) -> LogData:
    """Import an ArduPilot DataFlash log (see the module docstring for the messages and units)."""
    counters: dict[str, int] = {}
    notes: list[str] = []
    warnings = io.StringIO()
    imu_type = _instance_names("IMU", "IMU", imu_instance)
    baro_type = _instance_names("BARO", "BAR", baro_instance)
    gps_type = _instance_names("GPS", "GPS", gps_instance)
    imu: list[ImuSample] = []
    baro: list[BaroSample] = []
    gps: list[GpsFix] = []
    ekf: dict[str, list[tuple[float, float, float]]] = {t: [] for t in EKF_TYPES}
    origin_alt: float | None = None
    wanted = {"IMU", imu_type, "BARO", baro_type, "GPS", gps_type, "ORGN", *EKF_TYPES}
    with (
        _captured_fd2(warnings),
        contextlib.redirect_stderr(warnings),
        contextlib.redirect_stdout(warnings),
    ):
        reader = open_reader(path)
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
    _summarise_complaints(warnings.getvalue(), counters, notes)
    if not imu:
        raise ValueError(
            f"{path}: no {imu_type} messages (instance {imu_instance}): no raw IMU data to replay; "
            "check the log's LOG_BITMASK or choose another IMU instance"
        )
    imu_t, baro_t, gps_t, rates = tidy_streams(imu, baro, gps, counters)
    reference = _ekf_reference(ekf, origin_alt, gps_t, notes, counters)  # type: ignore[arg-type]
    return LogData(str(path), "dataflash", merge(imu_t, baro_t, gps_t), reference, counters, rates, notes)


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
