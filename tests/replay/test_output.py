"""hilnav.replay.output: the CSV time series (one row per solution, GPS and baro on their own rows, outage
flags, empty cells for missing values) and the JSON report (no NaN, windows from the log start)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hilnav.errstats import clean_json
from hilnav.nav import NavConfig
from hilnav.replay.bench import record_run, synthetic_samples
from hilnav.replay.detect import load_log
from hilnav.replay.output import report, write_csv, write_json
from hilnav.replay.run import ReplayResult, ReplaySettings, replay


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> ReplayResult:
    d = tmp_path_factory.mktemp("rec")
    record_run(d, synthetic_samples(duration_s=30.0, imu_hz=100.0, seed=4), NavConfig())
    return replay(load_log(d), ReplaySettings(modes=("constant", "sinh"), outages=((10.0, 15.0),)))


def test_clean_json_turns_every_non_finite_into_null() -> None:
    doc = {"a": math.nan, "b": [1.0, math.inf, (np.float64(2.5), np.float32(-math.inf))], "c": "x", "d": np.int64(3)}
    assert clean_json(doc) == {"a": None, "b": [1.0, None, [2.5, None]], "c": "x", "d": 3}
    json.dumps(clean_json(doc), allow_nan=False)  # strict JSON


def test_the_csv_has_a_row_per_solution_and_the_sensors_on_their_rows(result: ReplayResult, tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    write_csv(result, path)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    grid = result.modes["constant"].t_s
    assert len(rows) == grid.size and float(rows[0]["t_s"]) == grid[0]
    assert {"constant_alt_m", "sinh_vz_std_mps", "gps_alt_msl_m", "baro_aligned_m", "ap_alt_m"} <= set(rows[0])
    t_log = np.array([float(r["t_log_s"]) for r in rows])
    outage = np.array([r["outage"] == "1.0" for r in rows])
    assert outage[(t_log > 10.1) & (t_log < 14.9)].all() and not outage[(t_log < 9.9) | (t_log > 15.1)].any()
    gps_rows = [r for r in rows if r["gps_alt_msl_m"]]
    removed = [r for r in gps_rows if r["gps_removed"] == "1.0"]
    assert gps_rows and removed and len(removed) == sum(1 for f in result.gps_removed if f.valid)
    assert all(10.0 - 0.011 <= float(r["t_log_s"]) < 15.011 for r in removed)  # each on the row at or after it
    assert any(r["baro_alt_m"] for r in rows) and not all(r["baro_alt_m"] for r in rows)  # empty = no sample


def test_the_report_says_what_was_run_in_strict_json(result: ReplayResult, tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    write_json(result, path)
    doc = json.loads(path.read_text())
    assert doc == json.loads(json.dumps(report(result), allow_nan=False))
    assert doc["log"]["format"] == "hilnav" and doc["log"]["reference"] is not None
    assert doc["settings"]["modes"] == ["constant", "sinh"]
    assert doc["settings"]["windows_from_log_start_s"] == [[pytest.approx(10.0), pytest.approx(15.0)]]
    assert doc["settings"]["outage_origin"] == "log start" and doc["settings"]["nav"]["mode"] == NavConfig().mode
    assert set(doc["modes"]) == {"constant", "sinh"} and doc["speed"]["x_real_time"] > 0
