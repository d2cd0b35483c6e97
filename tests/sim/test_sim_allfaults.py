"""All three simulators on one clock with every fault switched on: nothing but the documented errors
escapes, and every fault kind shows up in injected_summary (what the soak run compares with)."""

from __future__ import annotations

import os

import numpy as np

from sim.clock import VirtualClock
from sim.faults import BaroFaults, GpsFaults, I2cFaults, MpuFaults, injected_summary
from sim.gps import SimGps
from sim.i2c import SimBus
from sim.mpu6050 import SimMPU6050
from sim.ms5611 import SimMS5611
from sim.world import TruthWorld


def test_every_fault_at_once(tmp_path) -> None:  # type: ignore[no-untyped-def]
    clock = VirtualClock()
    world = TruthWorld(seed=12)
    rng = np.random.default_rng(12)
    bus = SimBus(clock, rng=rng)
    i2c = I2cFaults(error_rate=0.01, nack_rate=0.01, burst_every_s=7.0, burst_len_s=0.1,
                    absent_windows=((12.0, 0.5),))
    mpu = SimMPU6050(world, clock, rng=rng, faults=MpuFaults(silent_reset_every_s=9.0, fifo_flood_every_s=5.0,
                                                             spike_rate=0.01))
    baro = SimMS5611(world, clock, rng=rng, faults=BaroFaults(adc_zero_rate=0.02, adc_saturate_rate=0.02,
                                                             spike_rate=0.02, prom_crc_bad=True))
    bus.attach(0x68, mpu, faults=i2c)
    bus.attach(0x77, baro, faults=i2c)
    link = tmp_path / "gps"
    gps = SimGps(world, clock, rng=rng, baud=115200, link_path=str(link), protocol="both",
                 faults=GpsFaults(garbage_rate=0.05, bad_checksum_rate=0.05, truncate_rate=0.05, merge_rate=0.05,
                                  nan_rate=0.05, jump_every_s=6.0, jump_len_s=0.5, no_fix_windows=((3.0, 1.0),),
                                  silent_windows=((8.0, 1.0),), disconnect_windows=((15.0, 1.0),)))
    errors = 0
    fd = -1
    try:
        for step in range(2000):  # 20 s at 100 Hz
            clock.advance(0.01)
            try:
                if step % 50 == 0:  # a careful driver re-initialises now and then
                    bus.write_byte_data(0x68, 0x6B, 0x01)
                    bus.write_byte_data(0x68, 0x23, 0x78)
                    bus.write_byte_data(0x68, 0x6A, 0x04)
                    bus.write_byte_data(0x68, 0x6A, 0x40)
                hi, lo = bus.read_i2c_block_data(0x68, 0x72, 2)
                n = min((hi << 8) | lo, 32)
                assert len(bus.read_i2c_block_data(0x68, 0x74, n)) == n
                # as ArduPilot schedules it: read the conversion started 10 ms ago, start the next
                assert len(bus.read_i2c_block_data(0x77, 0x00, 3)) == 3
                bus.write_byte(0x77, 0x48 if step % 2 else 0x58)
            except OSError as exc:
                assert exc.errno in (5, 121)
                errors += 1
            gps.pump()
            if fd < 0 and os.path.lexists(link):
                fd = os.open(link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            if fd >= 0:
                try:
                    os.read(fd, 65536)
                except BlockingIOError:
                    pass
                except OSError:  # the device went away: open it again when it is back
                    os.close(fd)
                    fd = -1
    finally:
        if fd >= 0:
            os.close(fd)
        gps.close()
    summary = injected_summary(bus=bus, mpu=mpu, baro=baro, gps=gps)
    bus_errors = sum(v for k, v in summary.items() if k.startswith("bus."))
    assert bus_errors == errors
    kinds = {k.split(".")[-1] for k in summary}
    assert kinds >= {"eio", "nack", "burst", "absent", "silent_reset", "fifo_flood", "prom_crc", "adc_zero",
                     "adc_saturate", "garbage", "bad_checksum", "truncate", "merge", "nan", "jump", "no_fix",
                     "silent", "disconnect"}
