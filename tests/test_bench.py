"""``hilnav bench --what nav``: what it measures, not how fast (speed is the bench's, never a test's)."""

from __future__ import annotations

import math

import pytest

from hilnav import bench
from hilnav.nav import MODES, Estimator, NavConfig
from hilnav.samples import BaroSample, GpsFix, ImuSample


def test_the_nav_bench_reports_every_key_issue_27_names() -> None:
    r = bench.run_nav(seconds=40.0)
    assert r["interleaved"] is True and r["blocks"] >= 5
    for mode in MODES:
        m = r["modes"][mode]
        for key in ("update_us_per_imu_sample", "update_plus_solution_at_50hz_us",
                    "step_with_solution_us_per_imu_sample", "update_over_floor"):
            assert m[key] > 0.0, (mode, key)
    assert r["floor_us_per_imu_sample"] > 0.0
    # the service case's floor: the floor plus its 50 Hz solutions, so above the floor alone
    assert r["floor_with_solution_at_50hz_us"] > r["floor_us_per_imu_sample"]
    # the IMU step alone, fed the same blocks' IMU samples: it coasts without a repair over the flight
    assert r["imu_step_alone_us_per_imu_sample"] > 0.0 and r["imu_step_alone_over_floor"] > 0.0
    assert r["imu_step_alone_repairs"] == 0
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


def test_the_bench_flight_keeps_every_sensor_in_range_so_every_update_is_fused() -> None:
    """The per-sample figures are those of the aided filter: over the bench's whole flight (10 min) every
    mode fuses every baro sample and, outside the GPS outage (200-260 s), every fix. (The flight once
    dived below the baro's -1500 m at 255 s: the estimator then refused every update and the median per
    IMU sample was that of the INS alone, 2.3 µs where the aided filter takes 5-6.)"""
    samples = bench.make_samples(600.0)
    alts = [s.alt_m for s in samples if type(s) is BaroSample]
    assert min(alts) > 90.0 and max(alts) < 240.0
    n_baro = len(alts)
    n_fix = sum(1 for s in samples if type(s) is GpsFix)
    for mode in MODES:
        est = Estimator(NavConfig(mode=mode))  # type: ignore[arg-type]
        for s in samples:
            est.update(s)
        c = est.all_counters()
        assert c["baro_bad"] == 0 and c["gps_bad"] == 0 and c["inputs_rejected"] == 0, (mode, c)
        assert c["baro_rejected"] == 0 and c["gps_rejected"] == 0, (mode, c)
        # every sample from the end of the alignment on is an update
        assert c["baro_updates"] > 0.95 * n_baro and c["gps_updates"] > 0.9 * n_fix, (mode, c)


def _figures(update_50hz_us: float, floor_us: float, speedup: float, floor_speedup: float) -> dict:
    return {"nav": {"targets": {"update_plus_solution_at_50hz_us": 1.5, "speedup_vs_filterpy": 8.0},
                    "modes": {"constant": {"update_plus_solution_at_50hz_us": update_50hz_us},
                              "tanh": {"update_plus_solution_at_50hz_us": update_50hz_us / 2}},
                    "floor_us_per_imu_sample": floor_us,
                    "speedup_vs_filterpy": {"constant": speedup, "tanh": speedup * 2},
                    "floor_speedup_vs_filterpy": floor_speedup}}


def test_a_target_is_met_open_or_beyond_the_floor_measured_beside_it() -> None:
    # the worst mode stands for the estimator: 3.0 µs (constant) against 1.5, its floor under the target
    cost, speed = bench.verdicts(_figures(3.0, 1.0, 4.0, 9.0))
    assert (cost["measured"], cost["floor"], cost["status"]) == (3.0, 1.0, bench.OPEN)
    assert (speed["measured"], speed["floor"], speed["status"]) == (4.0, 9.0, bench.OPEN)
    cost, speed = bench.verdicts(_figures(3.0, 2.0, 4.0, 7.0))  # the floors themselves miss the targets
    assert cost["status"] == speed["status"] == bench.BEYOND_FLOOR
    cost, speed = bench.verdicts(_figures(1.5, 2.0, 8.0, 7.0))  # on the line is met, whatever the floor says
    assert cost["status"] == speed["status"] == bench.MET


def test_the_solution_floor_builds_the_services_solutions_from_the_floors_state() -> None:
    """A NavSolution per fourth IMU sample of the block, its numbers the floor's state (h, v, the two 1σ,
    the tilt's roll): the floor of the service's case does the output's work, not an empty loop."""
    samples = bench.make_samples(30.0)
    blocks = bench._blocks(samples, 0)
    st: list[float] = []
    bench.runner_floor(samples, 0, st)(0, len(samples))
    built: list = []
    real = bench.BUILDERS[bench.NavSolution]
    bench.BUILDERS[bench.NavSolution] = lambda *a: built.append(real(*a))  # type: ignore[assignment]
    try:
        run = bench.runner_solutions(st, blocks)
    finally:
        bench.BUILDERS[bench.NavSolution] = real
    a, b, n = blocks[0]
    run(a, b)
    assert len(built) == n // 4 == 250
    sol = built[-1]
    assert isinstance(sol, bench.NavSolution)
    assert (sol.alt_m, sol.vz_down_mps, sol.alt_std_m) == (st[3], -st[4], math.sqrt(st[8]))
    assert sol.roll_rad == math.atan2(st[1], st[2])


def test_the_cost_target_is_judged_against_the_floor_with_its_solutions() -> None:
    fig = _figures(3.0, 1.0, 4.0, 9.0)
    fig["nav"]["floor_with_solution_at_50hz_us"] = 1.6
    cost = bench.verdicts(fig)[0]
    assert (cost["floor"], cost["status"]) == (1.6, bench.BEYOND_FLOOR)
    assert cost["floor_is"] == "the arithmetic floor with a NavSolution at 50 Hz"


def test_verdicts_cover_the_sections_present_and_say_where_no_floor_was_measured() -> None:
    assert bench.verdicts({}) == []
    out = {"replay": {"dataflash": {"replay_x": 250.0, "target_x": 300.0},
                      "ulog": {"replay_x": 310.0, "target_x": 300.0, "library_parse_x": 700.0}},
           "study": {"wall_s": 4.0, "budget_s": 2.5, "floor_wall_s": 2.0, "parallel_floor_s": 3.0}}
    got = {v["what"]: v for v in bench.verdicts(out)}
    df = got["replay: the DataFlash log, parsing included, × real time"]
    assert df["floor"] is None and df["status"] == bench.OPEN
    assert got["replay: the PX4 ULog, parsing included, × real time"]["status"] == bench.MET
    study = got["study: wall s of montecarlo --runs 100 on every core"]
    assert study["floor"] == 3.0 and study["status"] == bench.BEYOND_FLOOR  # the larger of the two floors
