"""sim.faults: fault tables validate their values, load from TOML tables, and time their events."""

from __future__ import annotations

import pytest

from hilnav.configload import ConfigError, from_mapping
from sim.faults import (
    BaroFaults,
    GpsFaults,
    I2cFaults,
    MpuFaults,
    in_periodic_burst,
    in_windows,
    periodic_events,
)


def test_defaults_inject_nothing() -> None:
    for cls in (I2cFaults, MpuFaults, BaroFaults, GpsFaults):
        f = cls()
        for name, value in vars(f).items():
            if name in ("burst_errno", "garbage_len", "jump_len_s", "jump_m", "spike_m"):
                continue  # sizes of a fault, not whether it happens
            assert value in (0, 0.0, False, ()), f"{cls.__name__}.{name} = {value!r} is not 'no fault'"


def test_bad_values_are_refused_with_the_field_named() -> None:
    with pytest.raises(ValueError, match=r"I2cFaults.error_rate is a probability"):
        I2cFaults(error_rate=1.5)
    with pytest.raises(ValueError, match=r"MpuFaults.silent_reset_every_s must be"):
        MpuFaults(silent_reset_every_s=-1.0)
    with pytest.raises(ValueError, match=r"GpsFaults.no_fix_windows: each window"):
        GpsFaults(no_fix_windows=((1.0, 2.0, 3.0),))  # type: ignore[arg-type]


def test_loads_from_a_toml_table_through_configload() -> None:
    f = from_mapping(I2cFaults, {"error_rate": 0.01, "absent_windows": [[10, 5]]}, "sim.toml", "sim.faults.mpu")
    assert f.absent_windows == ((10.0, 5.0),)
    with pytest.raises(ConfigError, match=r"sim\.faults\.gps"):
        from_mapping(GpsFaults, {"merge_rate": 2.0}, "sim.toml", "sim.faults.gps")
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(BaroFaults, {"prom_bad": True}, "sim.toml", "sim.faults.baro")


def test_event_timing() -> None:
    assert in_windows(10.0, ((10.0, 5.0),)) and not in_windows(15.0, ((10.0, 5.0),))
    assert not in_periodic_burst(0.5, 10.0, 1.0)  # the first burst is at k = 1
    assert in_periodic_burst(10.5, 10.0, 1.0) and not in_periodic_burst(11.5, 10.0, 1.0)
    assert periodic_events(0.0, 35.0, 10.0) == 3
    assert periodic_events(10.0, 20.0, 10.0) == 1  # (t0, t1]
    assert periodic_events(0.0, 100.0, 0.0) == 0


def test_injected_summary_flattens_every_counter() -> None:
    import numpy as np

    from sim.clock import VirtualClock
    from sim.faults import injected_summary
    from sim.i2c import SimBus
    from sim.mpu6050 import SimMPU6050
    from sim.world import TruthWorld

    clock = VirtualClock()
    bus = SimBus(clock)
    mpu = SimMPU6050(TruthWorld("static"), clock, rng=np.random.default_rng(0),
                     faults=MpuFaults(silent_reset_at_s=(1.0,)))
    bus.attach(0x68, mpu, faults=I2cFaults(absent_windows=((0.5, 0.2),)))
    bus.read_byte_data(0x68, 0x75)
    clock.advance(0.6)
    with pytest.raises(OSError):
        bus.read_byte_data(0x68, 0x75)
    clock.advance(0.6)
    bus.read_byte_data(0x68, 0x75)
    assert injected_summary(bus=bus, mpu=mpu) == {"bus.0x68.absent": 1, "mpu.silent_reset": 1}
    with pytest.raises(TypeError, match="clock"):
        injected_summary(clock=clock)
