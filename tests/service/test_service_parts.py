"""The service's parts on their own: the publish gate's transitions, the health timeouts, the recorder
sink's thread, the runtime restoring process state."""

from __future__ import annotations

import asyncio
import gc
import sys
import threading
from typing import Any

import pytest

from hilnav.config import DevicesConfig, ServiceConfig
from hilnav.nav.status import AidSourceStatus, EstimatorStatus
from hilnav.service.health import HealthTimeouts
from hilnav.service.publish_gate import HOLD_JUDGE_S, PROBATION_S, GateState, PublishGate, aiding_agrees
from hilnav.service.runtime import AsyncRuntime
from hilnav.service.sinks import RecorderSink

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


def test_gps_timeout_from_the_devices_rate_not_the_simulator() -> None:
    svc = ServiceConfig(sensor_timeout_s=0.5)
    mtk5 = DevicesConfig(gps_mtk_setup=True, gps_rate_hz=5.0)
    assert HealthTimeouts.from_config(svc, mtk5).gps_s == pytest.approx(3.0 / 5.0)
    # rate left alone: the source's promise (NMEA default 1 Hz on a board, 10 Hz simulated)
    assert HealthTimeouts.from_config(svc, DevicesConfig()).gps_s == pytest.approx(3.0)
    assert HealthTimeouts.from_config(svc, DevicesConfig(), source_gps_rate_hz=10.0).gps_s == pytest.approx(0.5)
    t = HealthTimeouts.from_config(svc, mtk5, speed=20.0)  # host jitter, multiplied by the speed
    assert t.imu_s == pytest.approx(0.5 + 0.05 * 20.0) and t.gps_s == t.imu_s
    with pytest.raises(ValueError, match="rate"):
        HealthTimeouts.from_config(svc, DevicesConfig(), source_gps_rate_hz=0.0)


class _Clock:
    speed = 1.0

    @staticmethod
    def now() -> float:
        import time

        return time.monotonic()


def test_recorder_writes_off_the_event_loop_and_the_runtime_restores_process_state() -> None:
    written_on: set[int] = set()
    items: list[int] = []

    def write(item: int) -> None:
        written_on.add(threading.get_ident())
        items.append(item)

    closed = threading.Event()
    sink = RecorderSink(write, closed.set, interval_s=0.02)
    switch0, frozen0 = sys.getswitchinterval(), gc.get_freeze_count()

    async def main() -> int:
        rt = AsyncRuntime(_Clock())
        rt.bind()
        rt.start_worker("hilnav-rec", sink.step, sink.finish, wake=sink.wake)
        loop_thread = threading.get_ident()

        async def produce() -> None:
            for i in range(200):
                sink.put(i)  # on the loop: never blocks
                await asyncio.sleep(0.001)
            rt.stop()

        task = asyncio.create_task(produce())
        await rt.run(None)
        await task
        assert sys.getswitchinterval() == pytest.approx(switch0)  # restored on exit
        return loop_thread

    loop_thread = asyncio.run(main())
    assert items == list(range(200)) and closed.is_set()
    assert written_on and loop_thread not in written_on
    assert sink.counters()["dropped"] == 0 and sink.errors == 0
    assert gc.get_freeze_count() == frozen0  # gc.freeze undone


def test_recorder_sink_counts_what_a_full_queue_drops_and_survives_write_errors() -> None:
    def write(item: int) -> None:
        if item == 3:
            raise OSError(28, "No space left on device")

    sink = RecorderSink(write, lambda: None, maxlen=4)
    for i in range(10):
        sink.put(i)
    sink.step()
    c = sink.counters()
    assert c["dropped"] == 6 and c["written"] == 4 - 0 and c["errors"] == 0  # 6..9 kept, 3 pushed out
    sink.put(3)
    sink.step()
    assert sink.counters()["errors"] == 1


def test_the_simulated_receiver_writes_from_the_loop_and_never_after_the_rig_closed() -> None:
    """The I2C worker's ``woke`` hook only queues the receiver's epochs on the runtime's loop (written
    from the worker, the receiver held the interpreter against the loop it had just woken); a pump still
    queued when the rig closes does nothing (it raised from a closed pty at SIGTERM)."""
    from types import SimpleNamespace

    from hilnav import config as hconfig
    from hilnav.service.simrig import SimRig
    from sim.clock import VirtualClock

    rig = SimRig(hconfig.from_dict({}, "test"), clock=VirtualClock())
    queued: list[Any] = []
    try:
        rig.attach(SimpleNamespace(call_soon_threadsafe=queued.append))
        rig.clock.advance(1.0)
        rig.woke()
        assert len(queued) == 1 and rig.gps.stats["bytes_written"] == 0  # nothing from the worker's thread
        queued.pop()()
        assert rig.gps.stats["bytes_written"] > 0  # the due epochs, from the loop
        rig.clock.advance(1.0)
        rig.woke()
    finally:
        rig.close()
    written = rig.gps.stats["bytes_written"]
    queued.pop()()  # after close: no error, nothing written
    assert rig.gps.stats["bytes_written"] == written
