"""The estimator's typed status (hilnav.nav.status, Estimator.status) and its fault boundary: a numerical
fault is caught, counted and repaired; a programming error is not swallowed."""

from __future__ import annotations

import math

import pytest

from hilnav.nav import Estimator
from hilnav.samples import BaroSample, GpsFix
from tests.nav.test_robust import LAT, _aligned, _run, _samples


def test_status_before_the_first_sample_and_while_aligning():
    st = Estimator().status()
    assert math.isnan(st.t_s) and not st.navigating and not st.gps_valid and st.aligned_by == ""
    assert (st.baro.fused, st.gps_alt.fused, st.gps_vel.fused, st.gate_resets, st.reinits) == (0, 0, 0, 0, 0)


def test_status_reports_each_aiding_source_as_the_counters_do():
    est = _aligned()
    _run(est, _samples(10.0, t0=20.0))
    st = est.status()
    c = est.all_counters()
    assert st.navigating and st.gps_valid and st.aligned_by == "static"
    assert st.t_s == est.solution().t_s
    assert (st.baro.fused, st.baro.rejected) == (c["baro_updates"], c["baro_rejected"])
    assert (st.gps_alt.fused, st.gps_alt.rejected) == (c["gps_updates"], c["gps_rejected"])
    assert (st.gps_vel.fused, st.gps_vel.rejected) == (c["gps_vel_updates"], c["gps_vel_rejected"])
    assert st.gps_alt.fused > 0 and st.baro.fused > 0 and st.gps_vel.fused > 0
    assert 0.0 < st.gps_alt.test_ratio < 6.0 and st.baro.test_ratio >= 0.0 and st.gps_vel.test_ratio > 0.0
    assert (st.inputs_rejected, st.repairs, st.reinits) == (c["inputs_rejected"], c["repairs"], c["reinits"])
    # a refused sample shows as an input rejected, and the status is a snapshot (a new one per call)
    est.step(BaroSample(est._t_imu, 0.0, 20.0, math.nan))
    assert est.status().inputs_rejected == st.inputs_rejected + 1 and st.inputs_rejected == c["inputs_rejected"]


def test_a_numerical_fault_is_repaired_and_a_programming_error_propagates(monkeypatch: pytest.MonkeyPatch):
    est = _aligned()
    vc = est.vc
    assert vc is not None

    def overflow(*_a: object, **_k: object) -> None:
        raise OverflowError("math range error")

    monkeypatch.setattr(vc, "baro_update", overflow)
    est.step(BaroSample(est._t_imu, 0.0, 20.0, 70.0))
    assert est.counters["exceptions"] == 1 and est.status().reinits == 1
    assert est.vc is not vc  # re-initialised from the aiding

    def bug(*_a: object, **_k: object) -> None:
        raise AttributeError("a typo in the filter")

    assert est.vc is not None
    monkeypatch.setattr(est.vc, "gps_update", bug)
    with pytest.raises(AttributeError, match="typo"):
        est.step(GpsFix(est._t_imu, 3, LAT, 10.0, 100.0, 0.0, 0.0, 0.0))
    assert est.counters["exceptions"] == 1
