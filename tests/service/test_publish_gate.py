"""The publish gate on its own: its transitions, and the aiding verdict from two estimator statuses."""

from __future__ import annotations

from hilnav.nav.status import AidSourceStatus, EstimatorStatus
from hilnav.service.publish_gate import HOLD_JUDGE_S, PROBATION_S, GateState, PublishGate, aiding_agrees

G = GateState


def test_gate_start_gap_hold_probation_and_back() -> None:
    g = PublishGate()
    assert g.state is G.ALIGNING and not g.publishing
    assert g.imu_gap(1.0) is None and g.imu_lost(1.0) is None  # nothing to withhold before the alignment
    assert g.aligned(10.0).new is G.NAVIGATING and g.publishing and g.reason == ""
    tr = g.imu_gap(20.0)
    assert tr is not None and tr.new is G.GAP_HOLD and not g.publishing and "bridged blind" in g.reason
    assert not g.verdict_due(20.0 + HOLD_JUDGE_S / 2) and g.verdict_due(20.0 + HOLD_JUDGE_S)
    assert g.verdict(20.5, agree=False) is None and g.state is G.GAP_HOLD
    assert g.verdict(21.0, agree=True).new is G.PROBATION and g.publishing
    assert g.verdict(21.5, agree=True) is None  # still in probation
    assert g.verdict(21.0 + PROBATION_S, agree=True).new is G.NAVIGATING


def test_gate_probation_disagreement_and_imu_lost() -> None:
    g = PublishGate()
    g.aligned(0.0)
    g.imu_gap(1.0)
    g.verdict(1.5, agree=True)
    assert g.verdict(2.0, agree=False).new is G.GAP_HOLD and "probation" in g.reason
    assert g.imu_lost(2.1).new is G.IMU_LOST and "IMU lost" in g.reason
    assert g.imu_gap(2.2) is None and g.imu_lost(2.3) is None  # already withheld for it
    assert g.imu_back(3.0).new is G.GAP_HOLD  # the estimator bridged the outage blind
    assert g.imu_back(3.1) is None


def test_gate_estimator_fault_recovering_then_probation() -> None:
    g = PublishGate()
    g.aligned(0.0)
    assert g.estimator_failed(5.0).new is G.ESTIMATOR_FAULT and not g.publishing
    assert g.estimator_failed(5.1) is None and g.imu_lost(5.1) is None
    tr = g.aligned(5.6)
    assert tr.new is G.RECOVERING and g.publishing and g.reason  # published, but reported degraded
    assert not g.verdict_due(5.6) and g.verdict(6.1, agree=False) is None
    assert g.verdict(6.6, agree=True).new is G.PROBATION and g.reason == ""
    assert g.counts["estimator_fault"] == 1 and g.counts["recovering"] == 1


def _status(gps: tuple[int, int], baro: tuple[int, int] = (0, 0), gate_resets: int = 0,
            gps_valid: bool = True) -> EstimatorStatus:
    return EstimatorStatus(
        t_s=1.0, navigating=True, gps_valid=gps_valid, degraded=False, aligned_by="static",
        baro=AidSourceStatus(*baro, 0.5), gps_alt=AidSourceStatus(*gps, 0.5), gps_vel=AidSourceStatus(0, 0, 0.0),
        gate_resets=gate_resets, baro_bias_resets=0, vel_resets=0, reinits=0, inputs_rejected=0, repairs=0)


def test_aiding_verdict() -> None:
    assert aiding_agrees(_status((5, 2)), None)
    assert not aiding_agrees(_status((5, 3)), None)
    assert not aiding_agrees(_status((5, 2), gate_resets=1), None)
    assert not aiding_agrees(_status((5, 2), gps_valid=False), None)  # without GPS the baro must carry it
    assert aiding_agrees(_status((5, 2), baro=(10, 1), gps_valid=False), None)
    # the change since the previous verdict counts, not the totals
    before = _status((100, 0), baro=(40, 0), gate_resets=2)
    assert aiding_agrees(_status((105, 2), baro=(40, 0), gate_resets=2), before)
    assert not aiding_agrees(_status((105, 3), baro=(40, 0), gate_resets=2), before)
    assert not aiding_agrees(_status((100, 0), baro=(40, 0), gate_resets=2), before)  # nothing fused
    assert not aiding_agrees(_status((105, 0), baro=(40, 0), gate_resets=3), before)
