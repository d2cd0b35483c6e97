"""hilnav.study.stats: the reductions give the figures the arrays give, non-finite samples kept out of
the table as error_stats keeps them out, and the per-instant sums only when asked for."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hilnav.errstats import error_stats
from hilnav.study.runner import run_study
from hilnav.study.scenario import Profile, Scenario
from hilnav.study.stats import StudyStats, WindowStats, window_masks


def small() -> Scenario:
    return Scenario(runs=4, seed=2, profile=Profile(duration_s=60.0), outages=((30.0, 45.0),), settle_s=5.0)


def test_the_reductions_are_the_arrays_figures() -> None:
    res = run_study(small())
    st = StudyStats.of(res)
    masks = window_masks(res.t_s, res.scenario)
    for r, name in enumerate(res.names):
        for w in ("whole", "outage"):
            m = masks[w]
            for q, err in (("altitude_m", res.err_alt_m), ("velocity_mps", res.err_vz_mps)):
                want = error_stats(err[r][:, m])
                got = st.summary()[name][w][q]
                assert got["max"] == want["max"] and got["min"] == want["min"]
                assert got["rms"] == pytest.approx(want["rms"], rel=1e-13)  # summed per run, then over runs
        nees = float(np.mean((res.err_alt_m[r][:, masks["gps"]] / res.alt_std_m[r][:, masks["gps"]]) ** 2))
        assert st.nees()[name]["gps"]["altitude"] == pytest.approx(nees, rel=1e-13)
    rms_h, _ = st.rms_over_runs()
    assert np.allclose(rms_h, np.sqrt(np.mean(res.err_alt_m**2, axis=1)), rtol=1e-13, atol=0.0)


def test_a_non_finite_error_is_left_out_of_the_table_not_of_the_run() -> None:
    err = np.array([[[1.0, 2.0, np.nan], [3.0, -4.0, 0.0]]])  # 1 row, 2 runs, 3 instants
    ones = np.ones_like(err)
    ws = WindowStats.of((err, err), (ones, ones), np.array([True, True, True]))
    assert ws.error_stats(0, 0) == {"max": 3.0, "min": -4.0, "rms": math.sqrt((1 + 4 + 9 + 16 + 0) / 5)}
    assert math.isnan(ws.per_run_rms(0, 0)[0]) and ws.per_run_rms(0, 0)[1] == math.sqrt(25 / 3)
    none = WindowStats.of((err[:, :1, 2:], err[:, :1, 2:]), (ones[:, :1, 2:],) * 2, np.array([True]))
    assert all(math.isnan(v) for v in none.error_stats(0, 1).values())


def test_without_curves_the_table_is_the_same_and_the_curves_are_refused() -> None:
    res = run_study(dataclasses.replace(small(), runs=3))
    full, bare = StudyStats.of(res), StudyStats.of(res, curves=False)
    assert bare.summary() == full.summary() and bare.sq_blocks == ()
    with pytest.raises(ValueError, match="without the per-instant sums"):
        bare.rms_over_runs()
