"""hilnav.replay.ulog: PX4 ULogs read into samples (old and new GPS schemas), a truncated log read as far
as it goes, the local-position reference and its fallback."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from hilnav.logdata import LogData
from hilnav.replay import ulog
from hilnav.replay.detect import load_log
from tests.replay.conftest import UL, as_text, need, streams


def test_ulog_baro_is_standard_atmosphere_and_tracks_gps(ul_log: LogData) -> None:
    _, baro, gps = streams(ul_log)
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


def test_truncated_ulog_reads_what_is_there(tmp_path: Path) -> None:
    need(UL)
    data = UL.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(len(data) * 0.6)] + b"\x00\x13\xff")
    log = load_log(cut)
    full = load_log(UL)
    assert 0.3 < len(log.samples) / len(full.samples) < 0.8
    assert [repr(s) for s in log.samples[:100]] == [repr(s) for s in full.samples[:100]]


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


# sha256 of as_text(the LogData of sample_px4_events.ulg) from the importer before it built its samples
# with hilnav.samples.builder (commit fdc8a1a): the same samples, datums, counters and notes
SHARED_ULOG_SHA256 = "e32cd346dcca4edc53a8f8db72f6075c6bea821aec80ac929c6179dbf1bd22d8"


def test_the_shared_ulog_reads_as_it_did(ul_log: LogData) -> None:
    assert hashlib.sha256(as_text(ul_log).encode()).hexdigest() == SHARED_ULOG_SHA256
