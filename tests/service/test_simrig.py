"""The simulator rig advances itself: the receiver writes its epochs from the loop at their times, the
rig's own worker tabulates the IMU truth ahead, a fast simulation is paced by the bus transfers; and
nothing is written after the rig closed."""

from __future__ import annotations

import time

from hilnav import config as hconfig
from hilnav.service.runtime import VirtualRuntime
from hilnav.service.simrig import SIM_IDLE_BUS_S, TRUTH_PREFETCH_S, SimRig
from sim.clock import ScaledClock, VirtualClock


def test_the_rig_runs_its_receiver_and_truth_on_the_runtime_and_nothing_after_it_closed() -> None:
    rig = SimRig(hconfig.from_dict({}, "test"), clock=VirtualClock())
    rt = VirtualRuntime(rig.clock, 0.01)
    try:
        rig.attach(rt)
        rt.advance(1.0)
        epochs = rig.gps.stats["epochs"]
        assert 10 <= epochs <= 11 and rig.gps.stats["bytes_written"] > 0  # 10 Hz, at their clock times
        truth = rig.imu_truth
        assert truth.chunks_computed >= 1  # the chunk the chip model reads next, already there
        ahead_s = rig.clock.now() + TRUTH_PREFETCH_S
        n = truth.chunks_computed
        truth.prefetch(ahead_s)
        assert truth.chunks_computed == n  # the rig's worker had computed it
    finally:
        rig.close()
    written = rig.gps.stats["bytes_written"]
    rt.advance(1.0)  # the scheduled pump after close: no error, nothing written
    assert rig.gps.stats["bytes_written"] == written


def test_a_fast_simulation_is_paced_by_the_transfers_and_lets_go_when_none_come() -> None:
    cfg = hconfig.from_dict({"sim": {"speed": 10.0}}, "test")
    rig = SimRig(cfg)
    clock = rig.clock
    assert isinstance(clock, ScaledClock)
    rt = VirtualRuntime(VirtualClock(), 0.01)  # only to take the rig's work; stepped by hand below
    try:
        rig.attach(rt)
        rig.transferred()  # the I2C worker read a chip: the world may run SIM_MAX_LEAD_S beyond now
        assert clock._lead_limit < float("inf")
        time.sleep(SIM_IDLE_BUS_S + 0.05)  # no transfer for that long: both chips failed, backing off
        rig._sim_step()
        assert clock._lead_limit == float("inf")
        rig.transferred()
        assert clock._lead_limit < float("inf")
    finally:
        rig.close()
    assert clock._lead_limit == float("inf")  # nobody keeps up with the world any more
