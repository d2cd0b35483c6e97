"""hilnav.replay.evaluate_out: the evaluation's CSV, one row per log, window and estimate, with the ratios to
the baro baselines and empty cells for what is missing."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from hilnav.replay.evaluate import LogResult, WindowResult
from hilnav.replay.evaluate_out import COLUMNS, csv_rows, write_csv


def window(autopilot: bool) -> WindowResult:
    return WindowResult(
        start_s=100.0, end_s=130.0, n=30,
        modes={"sinh": {"alt_rms_m": 0.5, "vz_rms_mps": 0.1}, "kalman": {"error": "unstable gains"}},
        baselines={"baro_offset": {"alt_rms_m": 2.0}, "baro_derivative": {"vz_rms_mps": 0.4}},
        autopilot={"alt_rms_m": 1.0, "vz_rms_mps": math.nan} if autopilot else None,
    )


def logs() -> list[LogResult]:
    return [LogResult("a.bin", [window(True)], {}, {}, [], 1.0), LogResult("b.ulg", [window(False)], {}, {}, [], 1.0)]


def test_a_row_per_estimate_with_its_ratio_to_the_baseline() -> None:
    rows = csv_rows(logs())
    assert [(r["log"], r["estimate"]) for r in rows] == [
        ("a.bin", "sinh"), ("a.bin", "kalman"), ("a.bin", "autopilot"), ("a.bin", "baro_offset"),
        ("a.bin", "baro_derivative"),
        ("b.ulg", "sinh"), ("b.ulg", "kalman"), ("b.ulg", "baro_offset"), ("b.ulg", "baro_derivative")]
    sinh = rows[0]
    assert (sinh["alt_ratio"], sinh["vz_ratio"]) == (pytest.approx(0.25), pytest.approx(0.25))
    assert rows[1]["error"] == "unstable gains" and rows[1]["alt_ratio"] is None
    assert rows[3]["alt_ratio"] == 1.0 and rows[3]["vz_rms_mps"] is None  # the baseline against itself


def test_the_file_has_the_columns_and_empty_cells_for_missing_values(tmp_path: Path) -> None:
    path = tmp_path / "e.csv"
    write_csv(logs(), path)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert tuple(reader.fieldnames or ()) == COLUMNS and len(rows) == 9
    autopilot = rows[2]
    assert autopilot["alt_rms_m"] == "1.0" and autopilot["vz_rms_mps"] == "" and autopilot["vz_ratio"] == ""
    assert rows[0]["start_s"] == "100.0" and rows[0]["n"] == "30" and rows[0]["error"] == ""
