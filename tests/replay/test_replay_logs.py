"""The importers on the shared flight logs: units and sign conventions checked against the logs' own
relations (velocity against the derivative of altitude, baro against GPS), and a replay of each."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from hilnav.logdata import LogData
from hilnav.nav import NavConfig
from hilnav.replay import dataflash, ulog
from hilnav.replay.detect import load_log
from hilnav.replay.run import ReplaySettings, replay
from hilnav.samples import BaroSample, GpsFix, ImuSample

# the shared flight logs sit beside the clone (../shared/data), or where HILNAV_DATA says
DATA = Path(os.environ.get("HILNAV_DATA", str(Path(__file__).resolve().parents[3] / "shared" / "data")))
DF = DATA / "log171.bin"
UL = DATA / "sample_px4_events.ulg"
DEFAULT_MODE = NavConfig().mode
DF_CUT_S = 215.0  # log171 crashes at ~220 s (data README)


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} not present")


@pytest.fixture(scope="module")
def df_log() -> LogData:
    _need(DF)
    return load_log(DF)


@pytest.fixture(scope="module")
def ul_log() -> LogData:
    _need(UL)
    return load_log(UL)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    return np.convolve(x, np.ones(n) / n, mode="same")


def _velocity_vs_altitude_rate(
    t: np.ndarray, alt: np.ndarray, vz_down: np.ndarray, rate_hz: float
) -> tuple[float, float]:
    """Correlation and slope of -d(alt)/dt against vz_down, both smoothed over ~1 s."""
    n = max(1, round(rate_hz))
    rate = _smooth(-np.gradient(alt, t), n)[n:-n]
    v = _smooth(vz_down, n)[n:-n]
    ok = np.isfinite(rate) & np.isfinite(v)
    return float(np.corrcoef(rate[ok], v[ok])[0, 1]), float(np.polyfit(v[ok], rate[ok], 1)[0])


def _streams(log: LogData) -> tuple[list[ImuSample], list[BaroSample], list[GpsFix]]:
    imu = [s for s in log.samples if type(s) is ImuSample]
    baro = [s for s in log.samples if type(s) is BaroSample]
    gps = [s for s in log.samples if type(s) is GpsFix]
    return imu, baro, gps  # type: ignore[return-value]


@pytest.mark.parametrize("which", ["df", "ul"])
def test_time_order_rates_and_imu_frame(which: str, request: pytest.FixtureRequest) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    t = np.array([s.t_s for s in log.samples])
    assert np.all(np.diff(t) >= 0)
    imu, _, _ = _streams(log)
    assert np.all(np.diff([s.t_s for s in imu]) > 0)  # duplicates dropped
    expected = {"df": (50.0, 10.0, 5.0), "ul": (250.0, 20.0, 19.2)}[which]
    for key, want in zip(("imu", "baro", "gps"), expected):
        assert log.rates_hz[key] == pytest.approx(want, rel=0.05), key
    # FRD with z down: a vehicle at rest on the ground reads f_z = -g, small x and y
    first = [s for s in imu if s.t_s < imu[0].t_s + 5.0]
    az = np.mean([s.az_mps2 for s in first])
    assert -10.3 < az < -9.2
    assert abs(np.mean([s.ax_mps2 for s in first])) < 1.5 and abs(np.mean([s.ay_mps2 for s in first])) < 1.5
    assert np.median([abs(s.gz_radps) for s in first]) < 0.05  # rad/s, not deg/s


@pytest.mark.parametrize("which", ["df", "ul"])
def test_gps_vertical_velocity_is_down_positive_and_in_mps(which: str, request: pytest.FixtureRequest) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    _, _, gps = _streams(log)
    valid = [g for g in gps if g.valid]
    assert len(valid) > 100
    t = np.array([g.t_s for g in valid])
    corr, slope = _velocity_vs_altitude_rate(
        t, np.array([g.alt_msl_m for g in valid]), np.array([g.vz_down_mps for g in valid]), log.rates_hz["gps"]
    )
    assert corr > 0.9 and 0.85 < slope < 1.15


@pytest.mark.parametrize("which", ["df", "ul"])
def test_autopilot_estimate_is_amsl_and_down_positive(which: str, request: pytest.FixtureRequest) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    ref = log.reference
    assert ref is not None
    assert ref.name == {"df": "EKF1", "ul": "vehicle_local_position"}[which]
    rate = 1.0 / float(np.median(np.diff(ref.t_s)))
    corr, slope = _velocity_vs_altitude_rate(ref.t_s, ref.alt_m, ref.vz_down_mps, rate)
    assert corr > 0.5 and slope > 0.3  # a flipped sign would give a negative correlation
    _, _, gps = _streams(log)
    valid = [g for g in gps if g.valid]
    # in flight (after the first 10 s of fixes) the estimate follows the GPS altitude AMSL
    valid = [g for g in valid if g.t_s > valid[0].t_s + 10.0 and g.t_s < log.t0_s + DF_CUT_S]
    ra, _ = ref.at(np.array([g.t_s for g in valid]))
    err = ra - np.array([g.alt_msl_m for g in valid])
    err = err[np.isfinite(err)]
    limit = {"df": 2.0, "ul": 0.5}[which]
    assert abs(np.median(err)) < limit / 2 and np.sqrt(np.mean(err**2)) < limit


def test_dataflash_baro_is_relative_to_start_up_and_tracks_gps(df_log: LogData) -> None:
    _, baro, gps = _streams(df_log)
    assert abs(baro[0].alt_m) < 2.0  # BARO.Alt: relative to the start-up altitude, as logged
    assert 90000 < baro[0].pressure_pa < 100000  # Pa (Canberra, ~590 m AMSL)
    valid = [g for g in gps if g.valid]
    t = np.array([g.t_s for g in valid])
    b = np.interp(t, [s.t_s for s in baro], [s.alt_m for s in baro])
    a = np.array([g.alt_msl_m for g in valid])
    assert np.corrcoef(a, b)[0, 1] > 0.95
    assert 580 < float(np.median(a - b)) < 600  # the datum the estimator has to learn
    assert any("EKF origin" in n for n in df_log.notes)


def test_ulog_baro_is_standard_atmosphere_and_tracks_gps(ul_log: LogData) -> None:
    _, baro, gps = _streams(ul_log)
    valid = [g for g in gps if g.valid]
    t = np.array([g.t_s for g in valid])
    b = np.interp(t, [s.t_s for s in baro], [s.alt_m for s in baro])
    a = np.array([g.alt_msl_m for g in valid])
    assert np.corrcoef(a, b)[0, 1] > 0.95
    # baro_alt_meter is the ISA altitude of baro_pressure_pa (drivers.md §2)
    s = baro[len(baro) // 2]
    isa = 44330.77 * (1.0 - (s.pressure_pa / 101325.0) ** 0.190263)
    assert s.alt_m == pytest.approx(isa, abs=1.0)


def test_ulog_old_gps_schema_units() -> None:
    """Old PX4 vehicle_gps_position: alt in mm, lat/lon in 1e-7 deg, no timestamp_sample."""
    n = 3
    g = {
        "timestamp": np.array([1_000_000, 1_200_000, 1_400_000], dtype=np.uint64),
        "lat": np.array([473977418] * n, dtype=np.int32),
        "lon": np.array([85455938] * n, dtype=np.int32),
        "alt": np.array([488123, 488223, 488323], dtype=np.int32),
        "vel_d_m_s": np.array([-0.5, -0.5, -0.5], dtype=np.float32),
        "fix_type": np.array([3, 3, 1], dtype=np.uint8),
        "eph": np.ones(n, dtype=np.float32),
        "epv": np.full(n, 1.5, dtype=np.float32),
        "satellites_used": np.full(n, 10, dtype=np.uint8),
    }
    fixes = ulog._gps(g, {}, 0)
    assert fixes[0].alt_msl_m == pytest.approx(488.123)
    assert fixes[0].lat_deg == pytest.approx(47.3977418) and fixes[0].lon_deg == pytest.approx(8.5455938)
    assert fixes[1].t_s == pytest.approx(1.2) and fixes[1].vz_down_mps == pytest.approx(-0.5)
    assert fixes[0].alt_std_m == pytest.approx(1.5)
    assert not fixes[2].valid and math.isnan(fixes[2].vz_down_mps)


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


@pytest.mark.parametrize(
    ("which", "windows", "cut", "limit_m"),
    # loose bounds: this checks the plumbing (a sign or datum error gives tens to hundreds of
    # metres), not the estimator's quality, which the nav tests and the report judge
    [("df", ((120.0, 150.0), (170.0, 185.0)), DF_CUT_S, 20.0), ("ul", ((15.0, 25.0),), None, 2.0)],
)
def test_replay_with_outages_all_modes(
    which: str, windows: tuple[tuple[float, float], ...], cut: float | None, limit_m: float,
    request: pytest.FixtureRequest,
) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    res = replay(log, ReplaySettings(modes=("constant", "tanh", "sinh", "kalman"), outages=windows, t_to_s=cut))
    assert res.gps_removed
    for mode, entry in res.stats["modes"].items():
        out = entry["outage"]
        assert out["n"] > 0, mode
        assert math.isfinite(out["alt_m"]["rms"]) and out["alt_m"]["rms"] < limit_m, mode
        assert out["vz_mps"]["rms"] < 1.5, mode
        assert "vs_autopilot" in entry
    ap = res.stats["autopilot"]["outage"]
    assert ap["n"] == res.stats["modes"]["sinh"]["outage"]["n"]
    assert ap["alt_m"]["rms"] < {"df": 1.0, "ul": 0.2}[which]  # the autopilot's own EKF, fixed


def test_damaged_dataflash_is_read_around_and_counted(tmp_path: Path) -> None:
    _need(DF)
    data = bytearray(DF.read_bytes()[:1_200_000])
    rng = np.random.default_rng(7)
    for off in (300_000, 600_000, 900_000):
        data[off : off + 300] = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()
    bad = tmp_path / "damaged.bin"
    bad.write_bytes(bytes(data))
    log = load_log(bad)
    assert log.counters["dataflash_damaged_regions"] == 3
    assert 600 < log.counters["dataflash_damaged_bytes"] <= 900
    imu, _, _ = _streams(log)
    assert len(imu) > 4000  # everything else of the 1.2 MB is there
    res = replay(log, ReplaySettings(outages=((60.0, 70.0),)))
    assert res.stats["modes"][DEFAULT_MODE]["outage"]["n"] > 0


def test_truncated_ulog_reads_what_is_there(tmp_path: Path) -> None:
    _need(UL)
    data = UL.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(len(data) * 0.6)] + b"\x00\x13\xff")
    log = load_log(cut)
    full = load_log(UL)
    assert 0.3 < len(log.samples) / len(full.samples) < 0.8
    assert [repr(s) for s in log.samples[:100]] == [repr(s) for s in full.samples[:100]]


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
    imu, _, gps = _streams(log)
    assert len(imu) == 300 and all(s.az_mps2 == pytest.approx(-9.80) for s in imu)  # instance 0 only
    assert log.counters["imu_duplicates"] == 1 and log.counters["imu_out_of_order"] == 1
    assert gps[0].t_s == pytest.approx(1.0002) and gps[0].vz_down_mps == pytest.approx(-1.0)
    second = load_log(path, imu_instance=1)
    assert all(s.az_mps2 == pytest.approx(-9.70) for s in _streams(second)[0])
    ref = log.reference
    assert ref is not None and ref.name == "XKF1"
    assert ref.t_s.size == 60  # core 0 only
    # AMSL = origin - PD: ORGN says 580.5; without it the origin is GPS Alt + PD at the first fixes (581.0)
    origin = 580.5 if with_origin else 581.0
    assert ref.alt_m[0] == pytest.approx(origin, abs=1e-3)
    assert ref.alt_m[-1] - ref.alt_m[0] == pytest.approx(0.02 * 295, abs=1e-3)  # climbing, up-positive
    assert any(("ORGN message" in n) for n in log.notes)


class _Topic:
    def __init__(self, name: str, data: dict[str, np.ndarray]) -> None:
        self.name, self.multi_id, self.data = name, 0, data


class _FakeULog:
    def __init__(self, *topics: _Topic) -> None:
        self.data_list = list(topics)


def test_ulog_reference_local_position_and_global_fallback() -> None:
    ts = np.array([1_000_000, 1_100_000, 1_200_000], dtype=np.uint64)
    lp = {
        "timestamp": ts, "z": np.array([0.0, -1.0, -2.0], dtype=np.float32),
        "vz": np.array([-10.0, -10.0, -10.0], dtype=np.float32), "ref_alt": np.array([488.0] * 3, dtype=np.float32),
        "z_global": np.array([0, 1, 1], dtype=np.uint8), "z_valid": np.ones(3, dtype=np.uint8),
        "v_z_valid": np.ones(3, dtype=np.uint8),
    }
    notes: list[str] = []
    ref = ulog._reference(_FakeULog(_Topic("vehicle_local_position", lp)), {}, notes)
    assert ref is not None and ref.name == "vehicle_local_position"
    assert list(ref.alt_m) == [489.0, 490.0]  # ref_alt - z, only where z_global
    assert list(ref.vz_down_mps) == [-10.0, -10.0]
    gp = {"timestamp": ts, "alt": np.array([500.0, 501.0, 502.0])}
    ref = ulog._reference(_FakeULog(_Topic("vehicle_global_position", gp)), {}, notes)
    assert ref is not None and ref.name == "vehicle_global_position" and list(ref.alt_m) == [500.0, 501.0, 502.0]
    assert ulog._reference(_FakeULog(), {}, notes) is None and "no vehicle_local_position" in notes[-1]
