"""PX4 ULog files (``.ulg``) -> hilnav samples, with pyulog (the ``replay`` extra, imported lazily).

Topics used (uORB field names; times are µs since boot):

- ``sensor_combined``: ``gyro_rad[0..2]`` rad/s and ``accelerometer_m_s2[0..2]`` m/s², body FRD as
  ImuSample. ``timestamp`` is the gyro sample time and the accelerometer's is
  ``timestamp + accelerometer_timestamp_relative`` (INT32_MAX marks it invalid). The vertical channel
  integrates the accelerometer, so a sample is stamped with the accelerometer time.
- ``vehicle_air_data``: ``baro_alt_meter`` (altitude of ``baro_pressure_pa`` with the standard
  sea-level pressure, delivered as logged), ``baro_temp_celcius``; time ``timestamp_sample``.
- GPS: ``vehicle_gps_position`` (the selected receiver), else ``sensor_gps``. New schema
  ``altitude_msl_m`` m, ``latitude_deg``/``longitude_deg``; old schema ``alt`` mm, ``lat``/``lon``
  1e-7 deg. ``vel_d_m_s`` m/s down (NaN when ``vel_ned_valid`` is false), ``fix_type`` (MAVLink
  values), ``epv`` m and ``s_variance_m_s`` m/s as the receiver's 1 σ, ``satellites_used``, ``hdop``.
  ``timestamp_sample`` when it is set and consistent, else ``timestamp``.
- The autopilot's estimate: ``vehicle_local_position`` ``z`` (down, m from the local origin) and
  ``vz`` (down, m/s): altitude AMSL = ``ref_alt - z`` where ``z_global`` says ref_alt is valid.
  Without it, ``vehicle_global_position`` ``alt`` (AMSL) with ``vz`` NaN.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.logdata import LogData, Reference, merge, tidy_streams
from hilnav.samples import BUILDERS, BaroSample, GpsFix, ImuSample

TOPICS = [
    "sensor_combined",
    "vehicle_air_data",
    "vehicle_gps_position",
    "sensor_gps",
    "vehicle_local_position",
    "vehicle_global_position",
]
RELATIVE_TIMESTAMP_INVALID = 2147483647  # uORB sensor_combined.msg
# the samples from columns, one object per record: a builder stores each field directly (hilnav.samples)
_IMU, _BARO, _GPS = BUILDERS[ImuSample], BUILDERS[BaroSample], BUILDERS[GpsFix]


def _load_pyulog() -> Any:
    try:
        import pyulog
    except ImportError:  # pragma: no cover - the replay extra is part of the test install
        raise ImportError(
            "reading PX4 .ulg logs needs pyulog: pip install 'hilnav[replay]'"
        ) from None
    return pyulog


def _topic(ulog: Any, name: str, multi_id: int = 0) -> dict[str, np.ndarray] | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == multi_id:
            return d.data
    return None


def _sample_time_us(data: dict[str, np.ndarray], counters: dict[str, int], name: str) -> np.ndarray:
    """``timestamp_sample`` where set and within 1 s before ``timestamp``, else ``timestamp``."""
    ts = data["timestamp"].astype(np.int64)
    if "timestamp_sample" not in data:
        return ts
    tss = data["timestamp_sample"].astype(np.uint64)
    ok = (tss > 0) & (tss <= ts.astype(np.uint64)) & (ts.astype(np.uint64) - tss < 1_000_000)
    bad = int(np.sum(~ok))
    if bad:
        counters[f"{name}_timestamp_sample_invalid"] = bad
    return np.where(ok, tss.astype(np.int64), ts)


def parse_ulog(path: str | Path) -> Any:
    """pyulog's parse of the :data:`TOPICS` (its ``ULog``): most of an import's time, and the part no code
    of hilnav's can shorten (``hilnav bench`` times it alone, the floor of the ULog replay figure).
    ValueError naming the file when pyulog cannot read it."""
    pyulog = _load_pyulog()
    try:
        return pyulog.ULog(str(path), message_name_filter_list=TOPICS, disable_str_exceptions=True)
    except Exception as exc:  # pyulog raises bare Exceptions for damaged files
        raise ValueError(f"{path}: pyulog cannot read this ULog: {exc}") from None


def read_ulog(path: str | Path, imu_instance: int = 0, baro_instance: int = 0, gps_instance: int = 0) -> LogData:
    """Import a PX4 ULog (see the module docstring for topics, units and frames)."""
    counters: dict[str, int] = {}
    notes: list[str] = []
    ulog = parse_ulog(path)
    dropouts = getattr(ulog, "dropouts", [])
    if dropouts:
        counters["ulog_dropouts"] = len(dropouts)
        notes.append(f"ULog: {len(dropouts)} logging dropouts, {sum(d.duration for d in dropouts)} ms lost")
    if getattr(ulog, "file_corruption", False):
        counters["ulog_corruption"] = 1
        notes.append("ULog: pyulog reports corrupt data (skipped by the parser)")

    sc = _topic(ulog, "sensor_combined", imu_instance)
    if sc is None or len(sc["timestamp"]) == 0:
        raise ValueError(f"{path}: no sensor_combined topic: no raw IMU data to replay (check SDLOG_PROFILE)")
    imu = _imu(sc, imu_instance)
    air = _topic(ulog, "vehicle_air_data", baro_instance)
    baro = _baro(air, counters, baro_instance) if air is not None else []
    if air is None:
        notes.append("no vehicle_air_data topic: replay without baro")
    gname = "vehicle_gps_position"
    g = _topic(ulog, gname, gps_instance)
    if g is None or len(g["timestamp"]) == 0:
        gname = "sensor_gps"
        g = _topic(ulog, gname, gps_instance)
    gps = _gps(g, counters, gps_instance) if g is not None else []
    notes.append(f"GPS from {gname}" if g is not None else "no GPS topic: replay without GPS")

    imu_t, baro_t, gps_t, rates = tidy_streams(imu, baro, gps, counters)
    reference = _reference(ulog, counters, notes)
    return LogData(str(path), "ulog", merge(imu_t, baro_t, gps_t), reference, counters, rates, notes)


def _imu(sc: dict[str, np.ndarray], instance: int) -> list[ImuSample]:
    t_us = sc["timestamp"].astype(np.int64)
    rel = sc.get("accelerometer_timestamp_relative")
    if rel is not None:
        rel = rel.astype(np.int64)
        t_us = np.where(rel != RELATIVE_TIMESTAMP_INVALID, t_us + rel, t_us)
    cols = [sc[f"accelerometer_m_s2[{i}]"] for i in range(3)] + [sc[f"gyro_rad[{i}]"] for i in range(3)]
    n = t_us.size
    return list(map(_IMU, (t_us * 1e-6).tolist(), *[c.astype(float).tolist() for c in cols],
                    itertools.repeat(math.nan, n), itertools.repeat(f"imu{instance}", n)))


def _baro(air: dict[str, np.ndarray], counters: dict[str, int], instance: int) -> list[BaroSample]:
    t = _sample_time_us(air, counters, "baro") * 1e-6
    n = t.size
    press = air.get("baro_pressure_pa", np.full(n, np.nan)).astype(float)
    temp = air.get("baro_temp_celcius", np.full(n, np.nan)).astype(float)
    alt = air["baro_alt_meter"].astype(float)
    return list(map(_BARO, t.tolist(), press.tolist(), temp.tolist(), alt.tolist(),
                    itertools.repeat(f"baro{instance}", n)))


def _gps(g: dict[str, np.ndarray], counters: dict[str, int], instance: int) -> list[GpsFix]:
    t = _sample_time_us(g, counters, "gps") * 1e-6
    n = t.size

    def col(name: str, scale: float = 1.0) -> np.ndarray:
        return g[name].astype(float) * scale if name in g else np.full(n, np.nan)

    if "altitude_msl_m" in g:  # new schema (PX4 >= 1.14)
        alt = col("altitude_msl_m")
        lat, lon = col("latitude_deg"), col("longitude_deg")
    else:  # old schema: integers in mm and 1e-7 deg
        alt = col("alt", 1e-3)
        lat, lon = col("lat", 1e-7), col("lon", 1e-7)
    vz = col("vel_d_m_s")
    if "vel_ned_valid" in g:
        vz = np.where(g["vel_ned_valid"].astype(bool), vz, np.nan)
    vn, ve = col("vel_n_m_s"), col("vel_e_m_s")
    fix = g["fix_type"].astype(int) if "fix_type" in g else np.zeros(n, dtype=int)
    sats = g["satellites_used"].astype(int) if "satellites_used" in g else np.zeros(n, dtype=int)
    hdop, vdop, epv, sacc = col("hdop"), col("vdop"), col("epv"), col("s_variance_m_s")
    vz = np.where(fix >= 3, vz, np.nan)
    cols = [t, fix, lat, lon, alt, vn, ve, vz, sats, hdop, vdop, epv, sacc]
    return list(map(_GPS, *[c.tolist() for c in cols], itertools.repeat(f"gps{instance}", n)))


def _reference(ulog: Any, counters: dict[str, int], notes: list[str]) -> Reference | None:
    lp = _topic(ulog, "vehicle_local_position")
    if lp is not None and len(lp["timestamp"]) and "ref_alt" in lp:
        t = _sample_time_us(lp, counters, "local_position") * 1e-6
        ok = np.isfinite(lp["ref_alt"].astype(float))
        if "z_global" in lp:
            ok &= lp["z_global"].astype(bool)
        if "z_valid" in lp:
            ok &= lp["z_valid"].astype(bool)
        if np.any(ok):
            # z is down from the local origin at ref_alt (AMSL): altitude = ref_alt - z
            alt = lp["ref_alt"].astype(float) - lp["z"].astype(float)
            vz = lp["vz"].astype(float)
            if "v_z_valid" in lp:
                vz = np.where(lp["v_z_valid"].astype(bool), vz, np.nan)
            notes.append("autopilot estimate: vehicle_local_position ref_alt - z, vz")
            return Reference("vehicle_local_position", t[ok], alt[ok], vz[ok])
    gp = _topic(ulog, "vehicle_global_position")
    if gp is not None and len(gp["timestamp"]):
        t = _sample_time_us(gp, counters, "global_position") * 1e-6
        notes.append("autopilot estimate: vehicle_global_position alt (no vz)")
        return Reference("vehicle_global_position", t, gp["alt"].astype(float), np.full(t.size, np.nan))
    notes.append("no vehicle_local_position/vehicle_global_position: no autopilot estimate to compare with")
    return None


__all__ = ["TOPICS", "parse_ulog", "read_ulog"]
