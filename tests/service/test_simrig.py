"""The simulator rig advances itself: the receiver writes its epochs from the loop at their times, the
rig's own worker tabulates the IMU truth ahead, a fast simulation is paced by the bus transfers; and
nothing is written after the rig closed."""

from __future__ import annotations

from typing import Any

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
        # paced by the samples: an epoch due queues the pump behind the fusion step, once per epoch
        (pace,) = rig.sinks()
        queued: list[Any] = []
        woke: list[Any] = []  # the threadsafe queue: a wake-up of the loop of its own
        rig._call_soon, rig._call_soon_here = woke.append, queued.append
        rig.clock.advance(pace.next_s - rig.clock.now() - 0.001)
        pace.sample(None, rig.clock.now())
        assert not queued  # not due yet
        rig.clock.advance(0.002)
        pace.sample(None, rig.clock.now())
        pace.sample(None, rig.clock.now())
        assert len(queued) == 1
        assert not woke  # ...on the loop's own queue (call_soon), in the fusion step's wake-up
        n = rig.gps.stats["epochs"]
        queued.pop()()  # on the loop, after the fusion step
        assert rig.gps.stats["epochs"] == n + 1
    finally:
        rig.close()
    written = rig.gps.stats["bytes_written"]
    rig.clock.advance(1.0)
    rig._sim_step()  # overdue epochs after close: a pump queued (from the rig's worker), and it writes nothing
    assert len(woke) == 1
    woke.pop()()
    assert rig.gps.stats["bytes_written"] == written


def test_a_fast_simulation_is_paced_by_the_transfers_and_lets_go_when_none_come() -> None:
    cfg = hconfig.from_dict({"sim": {"speed": 10.0}}, "test")
    rig = SimRig(cfg)
    clock = rig.clock
    assert isinstance(clock, ScaledClock)
    rt = VirtualRuntime(VirtualClock(), 0.01)  # only to take the rig's work; stepped by hand below
    host_s = [100.0]
    rig.real_time = lambda: host_s[0]
    try:
        rig.attach(rt)
        rig.transferred()  # the I2C worker read a chip: the world may run SIM_MAX_LEAD_S beyond now
        assert clock._lead_limit < float("inf")
        host_s[0] += SIM_IDLE_BUS_S + 0.05  # no transfer for that long: both chips failed, backing off
        rig._sim_step()
        assert clock._lead_limit == float("inf")
        rig.transferred()
        assert clock._lead_limit < float("inf")
    finally:
        rig.close()
    assert clock._lead_limit == float("inf")  # nobody keeps up with the world any more
