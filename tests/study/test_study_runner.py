"""The batched run: pairing of the rows, independence of the batch elements, determinism, and the
truth/IMU/schedule consistency (perfect sensors give no error)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hilnav.study.errors import SensorErrors
from hilnav.study.report import build_report, dumps_report
from hilnav.study.runner import run_study
from hilnav.study.scenario import Profile, Rates, Row, Scenario, truth_nav
from hilnav.study.stats import StudyStats
from sim.errmodels import BaroErrors, GpsErrors, ImuErrors


def small(**changes) -> Scenario:
    """4 runs of 120 s with one 30 s outage over the second manoeuvre (100-104 s)."""
    base = Scenario(runs=4, seed=3, settle_s=20.0, outages=((80.0, 110.0),), profile=Profile(duration_s=120.0))
    return dataclasses.replace(base, **changes)


def rows(*pairs: tuple[str, str]) -> tuple[Row, ...]:
    """Rows of these modes told the truth (the study's default noise model, issue 14)."""
    return tuple(Row(name, truth_nav(SensorErrors(), Rates(), mode=mode)) for name, mode in pairs)


@pytest.fixture(scope="module")
def four_modes():
    return run_study(small())


def test_shapes_and_schedule(four_modes):
    res = four_modes
    assert res.names == ("constant", "tanh", "sinh", "kalman", "constant-designed", "sinh-paper-kf", "optimum")
    assert res.err_alt_m.shape == (7, 4, 1200)  # 6 rows and the optimum, 4 runs, 10 Hz over 120 s
    assert res.t_s[0] == pytest.approx(0.1) and res.t_s[-1] == pytest.approx(120.0)
    assert res.baro_err_run0_m.shape == (1200,)
    # 30 s of the 120 s without GPS: 10 Hz fixes in 90 s, baro always
    for c in res.counters.values():
        assert c["gps_updates"] == 4 * 900 and c["baro_updates"] == 4 * 1200


def test_rows_see_the_same_draws(four_modes):
    # While GPS is valid the adaptive modes use the constant gains (SPEC §6 table): with the same draws
    # they are bit-identical to the constant row until the outage starts, and differ after it.
    res = four_modes
    before = res.t_s < 80.0
    during = (res.t_s >= 80.5) & (res.t_s < 110.0)
    for r in (1, 2):
        assert np.array_equal(res.err_alt_m[r][:, before], res.err_alt_m[0][:, before])
        assert not np.array_equal(res.err_alt_m[r][:, during], res.err_alt_m[0][:, during])


def test_two_rows_with_one_config_are_identical_and_elements_do_not_interact(four_modes):
    res = run_study(small(rows=rows(("constant", "constant"), ("twin", "constant"))))
    assert np.array_equal(res.err_alt_m[0], res.err_alt_m[1])
    assert np.array_equal(res.err_vz_mps[0], res.err_vz_mps[1])
    # the constant row alone equals the constant row batched with three other modes
    assert np.array_equal(res.err_alt_m[0], four_modes.err_alt_m[0])


def test_fewer_runs_are_the_first_runs_with_iid_draws(four_modes):
    # iid: a run's draws depend on (seed, run) only; stratified: the strata depend on the number of runs
    only_constant = rows(("constant", "constant"))
    iid = run_study(small(rows=only_constant, sampling="iid"))
    res = run_study(small(runs=2, rows=only_constant, sampling="iid"))
    assert np.array_equal(res.err_alt_m, iid.err_alt_m[:, :2])
    assert not np.array_equal(run_study(small(runs=2, rows=only_constant)).err_alt_m[0], four_modes.err_alt_m[0, :2])


def test_same_seed_same_json_bit_for_bit(four_modes):
    again = run_study(small())
    assert dumps_report(build_report(StudyStats.of(again))) == dumps_report(build_report(StudyStats.of(four_modes)))
    other = run_study(small(seed=4))
    assert dumps_report(build_report(StudyStats.of(other))) != dumps_report(build_report(StudyStats.of(four_modes)))


def test_perfect_sensors_give_no_error():
    # Zero sensor errors: every error left is the truth model's or the schedule's (a baro sample a step
    # late would show as V·dt = 0.1 m at 10 m/s; the trapezoid INS on interval-mean specific force is
    # exact in velocity and within dt²·jerk in altitude).
    perfect = SensorErrors(
        imu=ImuErrors(accel_noise_mps2=0.0, accel_bias_mps2=0.0),
        baro=BaroErrors(noise_m=0.0, bias_m=0.0),
        gps=GpsErrors(alt_noise_m=0.0, alt_bias_m=0.0, vel_noise_mps=0.0, vel_bias_mps=0.0),
        init_alt_sigma_m=0.0,
        init_vz_sigma_mps=0.0,
    )
    res = run_study(small(runs=2, errors=perfect))
    assert np.max(np.abs(res.err_alt_m)) < 1e-3
    assert np.max(np.abs(res.err_vz_mps)) < 1e-3


def test_errors_grow_in_outages_and_the_filter_sigma_is_honest(four_modes):
    res = four_modes
    summary = StudyStats.of(res).summary()
    for name in res.names:
        assert summary[name]["outage"]["altitude_m"]["rms"] > 3 * summary[name]["whole"]["altitude_m"]["rms"] / 4
    # the settled GPS-aided error is within a few cm (GPS altitude noise 5 cm)
    settled = (res.t_s > 30.0) & (res.t_s < 80.0)
    assert np.sqrt(np.mean(res.err_alt_m[0][:, settled] ** 2)) < 0.05
    # normalized squared errors near 1 (16 runs·rows, ~10^4 correlated samples: a loose band)
    for per in StudyStats.of(res).nees().values():
        v = per["whole"]
        assert 0.3 < v["altitude"] < 3.0
        assert 0.3 < v["velocity"] < 3.0


def test_progress_is_reported_up_to_one():
    seen: list[float] = []
    run_study(small(runs=2, profile=Profile(duration_s=25.0), outages=()), seen.append)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0) and len(seen) >= 2
