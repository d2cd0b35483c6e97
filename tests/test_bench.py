"""``hilnav bench --what nav``: what it measures, not how fast (speed is the bench's, never a test's)."""

from __future__ import annotations

import math

import pytest

from hilnav import bench
from hilnav.nav import MODES
from hilnav.samples import ImuSample


def test_the_nav_bench_reports_every_key_issue_27_names() -> None:
    r = bench.run_nav(seconds=40.0)
    assert r["interleaved"] is True and r["blocks"] >= 5
    for mode in MODES:
        m = r["modes"][mode]
        for key in ("update_us_per_imu_sample", "update_plus_solution_at_50hz_us",
                    "step_with_solution_us_per_imu_sample", "update_over_floor"):
            assert m[key] > 0.0, (mode, key)
    assert r["floor_us_per_imu_sample"] > 0.0
    assert set(r["targets"]) == {"update_plus_solution_at_50hz_us", "speedup_vs_filterpy"}
    if r["filterpy_us_per_imu_sample"] is not None:
        assert set(r["speedup_vs_filterpy"]) == set(MODES) and r["floor_speedup_vs_filterpy"] > 0.0


def test_the_floor_is_a_working_filter_not_an_empty_loop() -> None:
    """The floor yardstick does the estimator's arithmetic: fed the bench's flight, its altitude follows the
    truth the samples were made from (a loop that skipped the work would not)."""
    samples = bench.make_samples(60.0)
    st: list[float] = []
    bench.runner_floor(samples, 0, st)(0, len(samples))
    last_gps = [s for s in samples if type(s) is not ImuSample and hasattr(s, "alt_msl_m")][-1]
    assert st[3] == pytest.approx(last_gps.alt_msl_m, abs=2.0)  # h within the fixes' noise of the truth
    assert abs(st[0] ** 2 + st[1] ** 2 + st[2] ** 2 - 1.0) < 1e-9  # the tilt stays a unit vector
    # and it follows the flight's roll (make_samples: 15° at a 25 s period), which only the IMU step sees
    t_end = st[7]
    roll_rad = math.radians(15.0) * math.sin(2 * math.pi * t_end / 25.0)
    assert abs(roll_rad) > math.radians(5.0)
    assert math.atan2(st[1], st[2]) == pytest.approx(roll_rad, abs=math.radians(1.0))
