"""The simulator rig: the simulated receiver writes from the loop, never after the rig closed."""

from __future__ import annotations

from typing import Any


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
