"""hilnav.replay.dataflash: ArduPilot DataFlash logs (binary and text, old and new schemas) read into
samples with their units and datums, damage read around and counted, the EKF reference."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from hilnav.logdata import LogData
from hilnav.replay import dataflash
from hilnav.replay.detect import load_log
from hilnav.replay.run import ReplaySettings, replay
from tests.replay.conftest import DEFAULT_MODE, DF, DF_CUT_S, as_text, need, streams


def test_dataflash_baro_is_relative_to_start_up_and_tracks_gps(df_log: LogData) -> None:
    _, baro, gps = streams(df_log)
    assert abs(baro[0].alt_m) < 2.0  # BARO.Alt: relative to the start-up altitude, as logged
    assert 90000 < baro[0].pressure_pa < 100000  # Pa (Canberra, ~590 m AMSL)
    valid = [g for g in gps if g.valid]
    t = np.array([g.t_s for g in valid])
    b = np.interp(t, [s.t_s for s in baro], [s.alt_m for s in baro])
    a = np.array([g.alt_msl_m for g in valid])
    assert np.corrcoef(a, b)[0, 1] > 0.95
    assert 580 < float(np.median(a - b)) < 600  # the datum the estimator has to learn
    assert any("EKF origin" in n for n in df_log.notes)


class _Msg:
    def __init__(self, mtype: str, **fields: float) -> None:
        self._type = mtype
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._type

    def get_fieldnames(self) -> list[str]:
        return [k for k in self.__dict__ if not k.startswith("_")]


def test_dataflash_both_schemas_time_and_instances() -> None:
    old_gps = _Msg("GPS", TimeMS=603931800, T=94490, Status=3)
    assert dataflash._time_s(old_gps, set(old_gps.get_fieldnames()), gps_old=True) == pytest.approx(94.49)
    new_gps = _Msg("GPS", TimeUS=94_490_123, GMS=603931800, Status=3, I=0)
    assert dataflash._time_s(new_gps, set(new_gps.get_fieldnames()), gps_old=True) == pytest.approx(94.490123)
    new_imu = _Msg("IMU", TimeUS=1, I=1)
    f = set(new_imu.get_fieldnames())
    assert dataflash._selected(new_imu, "IMU", f, "IMU", "IMU2", 1)
    assert not dataflash._selected(new_imu, "IMU", f, "IMU", "IMU", 0)
    old_imu2 = _Msg("IMU2", TimeMS=1)
    assert dataflash._selected(old_imu2, "IMU2", set(old_imu2.get_fieldnames()), "IMU", "IMU2", 1)


def test_dataflash_cut_before_the_crash(df_log: LogData) -> None:
    res = replay(df_log, ReplaySettings(t_to_s=DF_CUT_S))
    assert res.duration_s <= DF_CUT_S
    assert res.modes[DEFAULT_MODE].t_s[-1] < df_log.t0_s + DF_CUT_S


def test_damaged_dataflash_is_read_around_and_counted(tmp_path: Path) -> None:
    need(DF)
    data = bytearray(DF.read_bytes()[:1_200_000])
    rng = np.random.default_rng(7)
    for off in (300_000, 600_000, 900_000):
        data[off : off + 300] = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()
    bad = tmp_path / "damaged.bin"
    bad.write_bytes(bytes(data))
    log = load_log(bad)
    assert log.counters["dataflash_damaged_regions"] == 3
    assert 600 < log.counters["dataflash_damaged_bytes"] <= 900
    imu, _, _ = streams(log)
    assert len(imu) > 4000  # everything else of the 1.2 MB is there
    res = replay(log, ReplaySettings(outages=((60.0, 70.0),)))
    assert res.stats["modes"][DEFAULT_MODE]["outage"]["n"] > 0


def _text_dataflash(path: Path, with_origin: bool) -> None:
    """A small text DataFlash log in the new schema (TimeUS, instance fields, EKF3 with two cores)."""
    lines = [
        "FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns",
        "FMT, 129, 47, IMU, QBfffffff, TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,Temp",
        "FMT, 130, 40, BARO, QBffff, TimeUS,I,Alt,Press,Temp,CRt",
        "FMT, 131, 56, GPS, QBBIHBffffffff, TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw",
        "FMT, 132, 30, XKF1, QBffffff, TimeUS,C,VN,VE,VD,PN,PE,PD",
        "FMT, 133, 30, ORGN, QBfff, TimeUS,Type,Lat,Lng,Alt",
    ]
    if with_origin:
        lines.append("ORGN, 900000, 0, -35.36, 149.16, 580.5")
    for i in range(300):
        t = 1_000_000 + i * 20_000
        climb = 0.02 * i  # 1 m/s up
        for inst, az in ((0, -9.80), (1, -9.70)):
            lines.append(f"IMU, {t + inst}, {inst}, 0.001, -0.002, 0.0, 0.1, 0.2, {az}, 30.0")
        if i % 5 == 0:
            lines.append(f"BARO, {t + 100}, 0, {climb:.3f}, 95000.0, 25.0, 0.0")
            lines.append(f"XKF1, {t + 150}, 0, 0, 0, -1.0, 0, 0, {-climb:.3f}")
            lines.append(f"XKF1, {t + 150}, 1, 0, 0, -1.0, 0, 0, {-climb - 50:.3f}")  # core 1: ignored
        if i % 10 == 0:
            lines.append(
                f"GPS, {t + 200}, 0, 3, 1000, 2000, 10, 0.9, -35.36, 149.16, {581.0 + climb:.3f}, 0, 0, -1.0, 0"
            )
    lines.append("IMU, 1200000, 0, 0.001, -0.002, 0.0, 0.1, 0.2, -9.8, 30.0")  # out of order and duplicate
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("with_origin", [True, False])
def test_dataflash_text_new_schema_origin_and_cores(tmp_path: Path, with_origin: bool) -> None:
    path = tmp_path / "flight.log"
    _text_dataflash(path, with_origin)
    log = load_log(path)
    assert log.format == "dataflash"
    imu, _, gps = streams(log)
    assert len(imu) == 300 and all(s.az_mps2 == pytest.approx(-9.80) for s in imu)  # instance 0 only
    assert log.counters["imu_duplicates"] == 1 and log.counters["imu_out_of_order"] == 1
    assert gps[0].t_s == pytest.approx(1.0002) and gps[0].vz_down_mps == pytest.approx(-1.0)
    second = load_log(path, imu_instance=1)
    assert all(s.az_mps2 == pytest.approx(-9.70) for s in streams(second)[0])
    ref = log.reference
    assert ref is not None and ref.name == "XKF1"
    assert ref.t_s.size == 60  # core 0 only
    # AMSL = origin - PD: ORGN says 580.5; without it the origin is GPS Alt + PD at the first fixes (581.0)
    origin = 580.5 if with_origin else 581.0
    assert ref.alt_m[0] == pytest.approx(origin, abs=1e-3)
    assert ref.alt_m[-1] - ref.alt_m[0] == pytest.approx(0.02 * 295, abs=1e-3)  # climbing, up-positive
    assert any(("ORGN message" in n) for n in log.notes)


FLIGHTS = DF.parent / "flights"


def _shared_dataflash() -> list[Path]:
    return [DF, *sorted(FLIGHTS.glob("*.BIN"))] if FLIGHTS.exists() else [DF]


@pytest.mark.parametrize("path", _shared_dataflash(), ids=lambda p: p.name)
def test_column_reading_gives_what_the_message_reader_gives(path: Path) -> None:
    need(path)
    for instances in ((0, 0, 0), (1, 1, 0), (2, 0, 1)):
        try:
            ref = dataflash.read_dataflash(path, *instances, columns=False)
        except ValueError as exc:  # no such IMU instance in this log: the same error either way
            with pytest.raises(ValueError, match=re.escape(str(exc))):
                dataflash.read_dataflash(path, *instances)
            continue
        assert as_text(dataflash.read_dataflash(path, *instances)) == as_text(ref), instances


def test_column_reading_of_a_damaged_and_truncated_log(tmp_path: Path) -> None:
    need(DF)
    data = bytearray(DF.read_bytes()[:900_017])  # cut inside a message
    rng = np.random.default_rng(11)
    for off in (200_000, 500_000):
        data[off : off + 200] = rng.integers(0, 256, 200, dtype=np.uint8).tobytes()
    bad = tmp_path / "damaged.bin"
    bad.write_bytes(bytes(data))
    cols = dataflash.read_dataflash(bad)
    assert cols.counters["dataflash_damaged_regions"] == 2
    assert as_text(cols) == as_text(dataflash.read_dataflash(bad, columns=False))


def test_a_format_defined_twice_is_read_message_by_message(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    need(DF)
    data = DF.read_bytes()
    reader = dataflash.open_reader(DF, clock=False)
    fmt = reader.formats[reader.name_to_id["BARO"]]
    first = next(o for o in reader.offsets[0x80] if data[o + 3] == fmt.type)
    cut = min(o for offs in reader.offsets for o in offs if o >= 1_000_000)  # a message boundary
    reader.close()
    body = bytearray(data[first : first + 89])
    body[3 + 1] = fmt.len  # the same type again, its columns renamed: the layout changes there
    body[3 + 2 + 4 + 16 :] = b"TimeMS,Alt,Press,Temp,CRu".ljust(64, b"\0")
    redefined = tmp_path / "redefined.bin"
    redefined.write_bytes(data[:cut] + bytes(body) + data[cut:1_500_000])
    calls: list[str] = []
    real = dataflash._read_messages
    monkeypatch.setattr(dataflash, "_read_messages", lambda *a: calls.append("messages") or real(*a))
    log = dataflash.read_dataflash(redefined)
    assert calls == ["messages"]
    assert as_text(log) == as_text(dataflash.read_dataflash(redefined, columns=False))
