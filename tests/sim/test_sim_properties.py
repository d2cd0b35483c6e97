"""Properties over many inputs (hypothesis): the MS5611 inversion holds over the datasheet's whole range,
the CRC catches every single-bit PROM error, and no byte sequence from a driver can break a chip model."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.clock import VirtualClock
from sim.gps import SimGps, nmea_sentence
from sim.i2c import SimBus
from sim.mpu6050 import FIFO_SIZE_B, SimMPU6050
from sim.ms5611 import DS_PROM, SimMS5611, prom_crc4, raw_from_physical
from sim.world import TruthWorld

from .test_sim_ms5611 import DS_C, reference_compensation

WORLD = TruthWorld("default3d", seed=8)


@settings(max_examples=300, deadline=None)
@given(st.floats(1000.0, 120000.0), st.floats(-40.0, 85.0))
def test_ms5611_inversion_over_the_operating_range(pressure_pa: float, temp_c: float) -> None:
    # DS: operating range 10..1200 mbar, -40..+85 degC
    d1, d2 = raw_from_physical(DS_PROM, pressure_pa, temp_c)
    p, temp, _ = reference_compensation(DS_C, d1, d2)
    assert abs(temp - temp_c * 100.0) <= 1.0
    assert abs(p - pressure_pa) <= 1.0


def test_crc_catches_every_single_bit_error() -> None:
    good = prom_crc4(DS_PROM)
    for word in range(8):
        for bit in range(16):
            if word == 7 and bit < 8:
                continue  # AN520 leaves out word 7's low byte (the CRC nibble and 4 bits beside it)
            flipped = list(DS_PROM)
            flipped[word] ^= 1 << bit
            assert prom_crc4(flipped) != good, (word, bit)


ops = st.lists(
    st.one_of(
        st.tuples(st.just("w"), st.binary(min_size=0, max_size=6)),
        st.tuples(st.just("r"), st.integers(0, 40)),
        st.tuples(st.just("t"), st.floats(0.0, 0.5)),
    ),
    max_size=40,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops)
def test_no_byte_sequence_breaks_the_mpu(seq: list[tuple[str, object]]) -> None:
    clock = VirtualClock()
    mpu = SimMPU6050(WORLD, clock, rng=np.random.default_rng(0))
    for kind, arg in seq:
        if kind == "w":
            mpu.write(arg)  # type: ignore[arg-type]
        elif kind == "r":
            assert len(mpu.read(arg)) == arg  # type: ignore[arg-type]
        else:
            clock.advance(arg)  # type: ignore[arg-type]
        assert len(mpu.fifo) <= FIFO_SIZE_B
    mpu.write(b"\x75")
    assert mpu.read(1) == b"\x68"


@settings(max_examples=150, deadline=None)
@given(ops)
def test_no_byte_sequence_breaks_the_ms5611(seq: list[tuple[str, object]]) -> None:
    clock = VirtualClock()
    baro = SimMS5611(WORLD, clock, rng=np.random.default_rng(0))
    bus = SimBus(clock)
    bus.attach(0x77, baro)
    for kind, arg in seq:
        if kind == "w":
            baro.write(arg)  # type: ignore[arg-type]
        elif kind == "r":
            assert len(baro.read(arg)) == arg  # type: ignore[arg-type]
        else:
            clock.advance(arg)  # type: ignore[arg-type]
    assert bus.read_i2c_block_data(0x77, 0xA2, 2) == [DS_PROM[1] >> 8, DS_PROM[1] & 0xFF]


def test_gps_survives_noise_from_the_host() -> None:
    clock = VirtualClock(50.0)
    rng = np.random.default_rng(5)
    with SimGps(WORLD, clock, rng=np.random.default_rng(1), baud=115200) as gps:
        fd = os.open(gps.port_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            for _ in range(50):
                os.write(fd, rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes())
                clock.advance(0.1)
                gps.pump()
                while True:
                    try:
                        if not os.read(fd, 65536):
                            break
                    except BlockingIOError:
                        break
            os.write(fd, b"\r\n" + nmea_sentence("PMTK220,200"))  # still understood after the noise
            gps.pump()
            assert gps.period_s == 0.2
        finally:
            os.close(fd)
