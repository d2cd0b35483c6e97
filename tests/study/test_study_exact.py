"""The exact side of the study (issue 14): the filter told the truth, the optimum row, the closed loop's
exact covariance against the Monte Carlo, and rows refused by their config."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.configload import EX_CONFIG, ConfigError
from hilnav.nav.vertical import VerticalChannel
from hilnav.study import exact as ex
from hilnav.study.errors import SensorErrors
from hilnav.study.runner import run_study
from hilnav.study.scenario import Rates, Scenario, scenario_from_mapping, truth_nav
from hilnav.study.table import mean_ci, window_mask

SMALL = ["montecarlo", "--runs", "3", "--duration-s", "60", "--outages", "30:45", "--no-progress"]


def test_the_filter_is_told_the_truth_and_dump_scenario_shows_it(capsys):
    s = Scenario()
    assert s.model_mismatch() == []
    nav = s.row("kalman").nav
    # Table 1: a random-constant accelerometer bias of 1e-4 m/s², GPS velocity noise 1e-3 m/s (issue 14:
    # the filter had 1e-3, a random walk of 1e-5 and a floor of 0.05 m/s)
    assert (nav.accel_bias_sigma_mps2, nav.accel_bias_rw_mps2_sqrt_s) == (1e-4, 0.0)
    assert nav.gps_vel_noise_floor_mps == 1e-3 and nav.gps_vel_noise_mps == 1e-3
    assert main(["montecarlo", "--dump-scenario"]) == 0
    text = capsys.readouterr().out
    assert "accel_bias_sigma_mps2 = 0.0001" in text and "gps_vel_noise_floor_mps = 0.001" in text
    # the truth's errors reach the filter unless [nav] says otherwise; then the table lists the difference
    sc = scenario_from_mapping({"errors": {"baro": {"noise_m": 2.0}}})
    assert all(r.nav.baro_noise_m == 2.0 for r in sc.rows) and sc.model_mismatch() == []
    sc = scenario_from_mapping({"nav": {"accel_bias_sigma_mps2": 1e-3},
                                "rows": [{"name": "constant", "mode": "constant"}]})
    assert sc.model_mismatch() == ["constant: nav.accel_bias_sigma_mps2 = 0.001 (truth 0.0001)"]


def test_mismatch_is_printed_in_the_table(capsys):
    assert main([*SMALL, "--rows", "constant", "--set", "nav.gps_vel_noise_floor_mps=0.05"]) == 0
    out = capsys.readouterr().out
    assert "filter noise model differs from the truth's" in out
    assert "constant: nav.gps_vel_noise_floor_mps = 0.05 (truth 0.001)" in out


@pytest.fixture(scope="module")
def linear():
    """64 runs of 100 s with one 30 s outage: the linear rows, the optimum and their exact variances."""
    sc = scenario_from_mapping({
        "runs": 64, "seed": 2, "profile": {"duration_s": 100.0}, "outages": [[60.0, 90.0]],
        "rows": [{"name": "constant", "mode": "constant"}, {"name": "kalman", "mode": "kalman"},
                 {"name": "designed", "mode": "constant", "gain_source": "noise"}],
    })
    return run_study(sc)


def test_monte_carlo_agrees_with_the_exact_covariance(linear):
    # the per-run mean squares of each window: the exact mean square lies in their 99 % interval
    res = linear
    sc = res.scenario
    masks = {"outage": window_mask(res.t_s, sc.outages, sc.settle_s),
             "gps": window_mask(res.t_s, None, sc.settle_s) & ~window_mask(res.t_s, sc.outages, sc.settle_s)}
    assert set(res.exact_var) == {"constant", "kalman", "designed", "optimum"}
    for name, (var_h, var_v) in res.exact_var.items():
        r = res.names.index(name)
        for w, mask in masks.items():
            for err, var in ((res.err_alt_m[r], var_h), (res.err_vz_mps[r], var_v)):
                _, lo, hi = mean_ci(np.mean(err[:, mask] ** 2, axis=1), 0.99)
                assert lo < np.mean(var[mask]) < hi, (name, w)


def test_the_optimum_is_never_beaten_by_a_linear_row(linear):
    # the MMSE filter's covariance is below the true covariance of every linear filter of the same
    # measurements, at every instant (a theorem: a test of the recursion, not of the draws)
    opt_h, opt_v = linear.exact_var["optimum"]
    for name in ("constant", "kalman", "designed"):
        var_h, var_v = linear.exact_var[name]
        assert np.all(opt_h <= var_h * (1 + 1e-9)), name
        assert np.all(opt_v <= var_v * (1 + 1e-9)), name
    # and the constant loop of the paper's gains is far from it in the outage (30 s: 3× the mean square)
    mask = window_mask(linear.t_s, linear.scenario.outages, linear.scenario.settle_s)
    assert np.mean(linear.exact_var["constant"][0][mask]) > 2 * np.mean(opt_h[mask])


@pytest.mark.parametrize(("mode", "tol"), [("constant", 1e-3), ("kalman", 0.02)])
def test_a_linear_rows_own_covariance_is_its_exact_one(mode, tol):
    # Told the truth, a linear row's streamed P is the exact covariance of its errors: the constant loop's
    # Joseph form of its fixed gains to 1e-3 (measured: 1e-6 in outages, 1.3e-4 with GPS), the kalman
    # mode's (Φ to second order, Q to third, continuous-time baro bias) within 2 %: two implementations
    # of one model that agree
    errors, rates = SensorErrors(), Rates()
    nav = truth_nav(errors, rates, mode=mode)
    model = ex.TruthModel.of(errors, rates.imu_hz, rates.baro_hz, 45.0)
    n = 6000
    gps_ok = np.ones(n + 1, dtype=bool)
    gps_ok[3000:4000] = False
    schedule = ex.Schedule(n, 10, 10, 10, gps_ok, True)
    gains = ex.oracle_gains([nav, nav], schedule, 0.01, 45.0)
    both_h, both_v = ex.closed_loop_covariance(gains, model, schedule)
    assert np.array_equal(both_h[0], both_h[1])  # the rows of one call do not interact
    var_h, var_v = both_h[0], both_v[0]
    vc = VerticalChannel.single(nav, 0.0, 0.0, 45.0)
    own_h, own_v = [], []
    for k in range(10, n + 1, 10):
        vc.propagate(vc.grav.g(0.0), 0.1)
        vc.h = vc.v = vc.ab = vc.bb = 0.0
        vc.baro_update(0.0, 0.1, bool(gps_ok[k]))
        if gps_ok[k]:
            vc.gps_update(0.0, 0.0)
        own_h.append(vc.alt_std_m ** 2)
        own_v.append(vc.vz_std_mps ** 2)
    assert var_v.shape == var_h.shape == (600,)
    assert np.all(np.abs(np.array(own_h)[200:] / var_h[200:] - 1) < tol)
    assert np.all(np.abs(np.array(own_v)[200:] / var_v[200:] - 1) < tol)


def test_no_exact_rows_for_a_scale_factor_error(capsys):
    assert main([*SMALL, "--rows", "constant", "--set", "errors.baro.scale_std=1e-4"]) == 0
    out = capsys.readouterr().out
    assert "no exact rows: a scale-factor error" in out and "optimum" not in out


def test_optimum_row_name_is_reserved():
    with pytest.raises(ConfigError, match="optimum"):
        scenario_from_mapping({"rows": [{"name": "constant", "mode": "constant"},
                                        {"name": "optimum", "mode": "kalman"}]})
    sc = scenario_from_mapping({"optimum_row": False, "rows": [{"name": "constant", "mode": "constant"},
                                                               {"name": "optimum", "mode": "kalman"}]})
    assert [r.name for r in sc.rows] == ["constant", "optimum"]


def test_a_row_with_an_unstable_reachable_set_is_refused_and_reported(tmp_path, capsys):
    # Dmax = 3 m: sinh's outage set fails C1 (C2 - c0) > C3; the study runs the other rows
    out = tmp_path / "r.json"
    assert main([*SMALL, "--dmax-m", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "refused row sinh:" in text and "Routh–Hurwitz" in text
    rep = json.loads(out.read_text())
    assert "sinh" not in rep["modes"] and rep["refused"][0][0] == "sinh"
    assert "sinh-paper-kf" in rep["modes"]  # its outage set is explicit, Dmax does not touch it
    assert main([*SMALL, "--dmax-m", "3", "--dump-scenario"]) == 0
    assert capsys.readouterr().out.startswith("# refused row sinh: ")
    # the paper's literal tanh law (no floor) can reach C1 = C2 = 0: refused
    assert main([*SMALL, "--rows", "constant,tanh", "--set", "nav.adaptive_min_ratio=0"]) == 0
    assert "refused row tanh:" in capsys.readouterr().out
    # every row refused, or the reference row refused: a configuration error naming why
    assert main([*SMALL, "--rows", "sinh", "--dmax-m", "3", "--set", 'reference_row="sinh"']) == EX_CONFIG
    assert "every row is refused" in capsys.readouterr().err


def test_a_sweep_crossing_into_instability_reports_it(capsys):
    assert main([*SMALL, "--runs", "2", "--rows", "constant,sinh", "--sweep", "nav.dmax_m=2:3:1"]) == 0
    out = capsys.readouterr().out
    assert "refused at nav.dmax_m = 3: sinh:" in out
    assert out.count("refused") >= 3  # one cell per quantity block and the reason


def test_the_schedules_events_are_its_steps_one_by_one() -> None:
    """Schedule.events (array operations) gives, at every step with an event, what the step-by-step
    reading of the runner's schedule gives: (k, steps since the last event, baro, GPS, record)."""
    rng = np.random.default_rng(3)
    for n, baro_div, gps_div, stats_div in ((600, 10, 10, 10), (997, 3, 7, 11), (50, 1, 2, 5)):
        ok = rng.random(n + 1) > 0.3
        want, pending = [], 0
        for k in range(1, n + 1):
            pending += 1
            baro, gps, stat = k % baro_div == 0, k % gps_div == 0 and bool(ok[k]), k % stats_div == 0
            if baro or gps or stat:
                want.append((k, pending, baro, gps, stat))
                pending = 0
        got = list(ex.Schedule(n, baro_div, gps_div, stats_div, ok, True).events())
        assert got == want and all(type(x) is bool for e in got for x in e[2:])
