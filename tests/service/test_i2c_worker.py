"""The I2C worker: its passes timed to the output instants, the same on a board and in the simulator."""

from __future__ import annotations

from typing import Any

import pytest

from hilnav import config as hconfig
from sim.clock import VirtualClock


def test_the_i2c_source_takes_no_simulator_hooks() -> None:
    """Point 5 of issue 26: the production worker is the same on a board and in the simulator; the
    simulator advances itself behind its bus and on the runtime (tests/service/test_simrig.py)."""
    import inspect

    from hilnav.service.i2c_worker import I2cSource

    assert list(inspect.signature(I2cSource).parameters) == ["cfg", "opener", "bus_name", "clock"]


def test_the_i2c_passes_read_the_fifo_at_each_output_instant_and_the_baro_between() -> None:
    from hilnav.service.i2c_worker import I2C_PHASE_MARGIN_S, I2cSource
    from hilnav.service.simrig import SimRig
    from hilnav.telemetry.streams import next_output_instant_s

    cfg = hconfig.from_dict({"service": {"i2c_period_s": 0.025}}, "test")
    rig = SimRig(cfg, clock=VirtualClock())
    grid_s = 0.05
    batches: list[tuple[float, list[Any]]] = []

    class Grid:
        def offer(self, samples: Any, gap: bool = False) -> bool:
            batches.append((rig.clock.now(), list(samples)))
            return True

        def push(self, samples: Any) -> None:
            pass

        @staticmethod
        def next_output_s(after_s: float) -> float:
            return next_output_instant_s(after_s, grid_s)

    class OneWorker:
        step: Any = None

        def start_worker(self, name: str, step: Any, on_exit: Any = None) -> None:
            self.step = step

    src = I2cSource(cfg, rig.open_bus, bus_name="sim", clock=rig.clock)
    try:
        src.open()
        sched = OneWorker()
        src.attach(sched, Grid())  # type: ignore[arg-type]
        wait = 0.0
        passes = 0
        while rig.clock.now() < 3.0:
            rig.clock.advance(wait)
            wait = sched.step()
            passes += rig.clock.now() >= 1.0
    finally:
        src.close()
        rig.close()
    imu_reads = [(t, [s for s in b if type(s).__name__ == "ImuSample"]) for t, b in batches if t >= 1.0]
    with_imu = [(t, imu) for t, imu in imu_reads if imu]
    assert len(with_imu) == pytest.approx(2.0 / grid_s, abs=1)  # one FIFO read an output instant ...
    assert passes == pytest.approx(2 * len(with_imu), abs=2)  # ... and a baro pass between two
    for t, imu in with_imu:
        # read within a sample period of each output instant (the first sample at or after it, and the
        # phase margin), the instant's sample then in the FIFO
        instant = next_output_instant_s(t, grid_s) - grid_s
        assert instant + I2C_PHASE_MARGIN_S <= t + 1e-9 <= instant + 0.0051 + I2C_PHASE_MARGIN_S
        assert 9 <= len(imu) <= 11  # ten samples a read at 200 Hz
