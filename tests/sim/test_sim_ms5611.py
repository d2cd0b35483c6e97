"""sim.ms5611 against the datasheet: PROM and CRC vectors, D1/D2 round trip through an independent
compensation, conversion timing and ADC semantics, faults."""

from __future__ import annotations

import numpy as np
import pytest

from hilnav.atmosphere import isa_pressure_pa, isa_temperature_c
from sim.clock import VirtualClock
from sim.errmodels import BaroErrors
from sim.faults import BaroFaults, I2cFaults
from sim.i2c import SimBus
from sim.ms5611 import CONVERSION_TIME_S, DS_PROM, SimMS5611, compensate, make_prom, prom_crc4, raw_from_physical
from sim.world import Profile, TruthWorld

ADDR = 0x77
DS_C = (40127, 36924, 23317, 23282, 33464, 28312)
NO_ERRORS = BaroErrors(noise_m=0.0, bias_m=0.0, bias_tau_s=300.0, scale_std=0.0)
STATIC = Profile(vertical_pulses=(), speed_pulses=(), turn_pulses=(), pitch_ref_speed_mps=0.0,
                 tilt_std_deg=0.0, random_heading=False)


def reference_compensation(c: tuple[int, ...], d1: int, d2: int) -> tuple[int, int, dict[str, int]]:
    """The datasheet's formulas written out again, independently of sim/ (floor division)."""
    c1, c2, c3, c4, c5, c6 = c
    d_t = d2 - c5 * 256
    temp = 2000 + (d_t * c6) // 8388608
    off = c2 * 65536 + (c4 * d_t) // 128
    sens = c1 * 32768 + (c3 * d_t) // 256
    first = {"dT": d_t, "TEMP": temp, "OFF": off, "SENS": sens}
    if temp < 2000:
        t2 = (d_t * d_t) // 2147483648
        off2 = 5 * (temp - 2000) * (temp - 2000) // 2
        sens2 = 5 * (temp - 2000) * (temp - 2000) // 4
        if temp < -1500:
            off2 += 7 * (temp + 1500) * (temp + 1500)
            sens2 += 11 * (temp + 1500) * (temp + 1500) // 2
        temp, off, sens = temp - t2, off - off2, sens - sens2
    p = ((d1 * sens) // 2097152 - off) // 32768
    return p, temp, first


def setup(world: object = None, errors: BaroErrors = NO_ERRORS, faults: BaroFaults | None = None,
          i2c: I2cFaults | None = None, alt0_m: float = 500.0):  # type: ignore[no-untyped-def]
    clock = VirtualClock()
    bus = SimBus(clock)
    baro = SimMS5611(world if world is not None else TruthWorld(STATIC, alt0_m=alt0_m), clock,
                     rng=np.random.default_rng(11), errors=errors, faults=faults)
    bus.attach(ADDR, baro, faults=i2c)
    return bus, baro, clock


def adc(bus: SimBus) -> int:
    b = bus.read_i2c_block_data(ADDR, 0x00, 3)
    return (b[0] << 16) | (b[1] << 8) | b[2]


def convert(bus: SimBus, clock: VirtualClock, cmd: int) -> int:
    bus.write_byte(ADDR, cmd)
    clock.advance(CONVERSION_TIME_S[(cmd & 0x0F) // 2])
    return adc(bus)


def read_prom(bus: SimBus) -> list[int]:
    out = []
    for k in range(8):
        hi, lo = bus.read_i2c_block_data(ADDR, 0xA0 + 2 * k, 2)
        out.append((hi << 8) | lo)
    return out


def test_crc_vectors() -> None:
    assert prom_crc4([0x3132, 0x3334, 0x3536, 0x3738, 0x3940, 0x4142, 0x4344, 0x4500]) == 0xB  # AN520
    assert prom_crc4(DS_PROM) == 3 == DS_PROM[7] & 0xF
    assert prom_crc4([0] * 8) == 0
    assert prom_crc4([0xFFFF] * 8) == 0
    assert make_prom(DS_C) == DS_PROM


def test_prom_over_the_bus_and_word_order() -> None:
    bus, _, _ = setup()
    assert read_prom(bus) == list(DS_PROM)
    # an SMBus word read arrives low byte first: read_word_data is byte-swapped for this chip
    w = bus.read_word_data(ADDR, 0xA2)
    assert ((w & 0xFF) << 8 | w >> 8) == DS_C[0]


def test_datasheet_worked_example() -> None:
    p, temp, first = reference_compensation(DS_C, 9085466, 8569150)
    assert (first["dT"], first["TEMP"], first["OFF"], first["SENS"]) == (2366, 2007, 2420281617, 1315097036)
    assert (p, temp) == (100009, 2007)
    assert compensate(DS_PROM, 9085466, 8569150) == (100009, 2007)


@pytest.mark.parametrize("temp_c", [40.0, 20.07, 19.5, 5.0, -10.0, -14.99, -15.01, -30.0, -40.0])
@pytest.mark.parametrize("pressure_pa", [101325.0, 100009.0, 95461.4, 54019.9, 30000.0])
def test_raw_round_trips_through_the_datasheet_formulas(pressure_pa: float, temp_c: float) -> None:
    d1, d2 = raw_from_physical(DS_PROM, pressure_pa, temp_c)
    assert 0 < d1 < 2**24 and 0 < d2 < 2**24
    p, temp, _ = reference_compensation(DS_C, d1, d2)
    assert abs(temp - temp_c * 100.0) <= 1.0  # one count of 0.01 degC
    assert abs(p - pressure_pa) <= 1.0  # one count of 1 Pa (the formula's resolution)


def test_reads_the_true_pressure_through_the_bus() -> None:
    bus, _, clock = setup(alt0_m=500.0)
    d2 = convert(bus, clock, 0x58)
    d1 = convert(bus, clock, 0x48)
    p, temp, _ = reference_compensation(DS_C, d1, d2)
    assert abs(p - float(isa_pressure_pa(500.0))) <= 1.0
    assert abs(temp / 100.0 - float(isa_temperature_c(500.0))) <= 0.01


@pytest.mark.parametrize("osr_index", range(5))
def test_conversion_time_per_osr_and_early_read(osr_index: int) -> None:
    bus, baro, clock = setup()
    t_conv = CONVERSION_TIME_S[osr_index]
    bus.write_byte(ADDR, 0x40 + 2 * osr_index)
    clock.advance(t_conv - 1e-6)
    assert adc(bus) == 0  # early: 0, and this conversion is spoiled
    clock.advance(2e-6)
    spoiled = adc(bus)
    good = convert(bus, clock, 0x40 + 2 * osr_index)
    assert good != 0 and spoiled != good
    assert baro.stats["early_read"] == 1


def test_read_without_conversion_or_twice_returns_zero() -> None:
    bus, baro, clock = setup()
    assert adc(bus) == 0
    assert convert(bus, clock, 0x48) != 0
    assert adc(bus) == 0  # the same result is not read twice
    assert baro.stats["read_without_conversion"] == 2


def test_convert_during_conversion_gives_a_wrong_result() -> None:
    bus, baro, clock = setup()
    good = convert(bus, clock, 0x48)
    bus.write_byte(ADDR, 0x48)
    clock.advance(0.002)
    bus.write_byte(ADDR, 0x48)  # while the first is still converting
    clock.advance(CONVERSION_TIME_S[4])
    assert adc(bus) not in (0, good)
    assert baro.stats["convert_during_conversion"] == 1


def test_reset_abandons_a_conversion() -> None:
    bus, baro, clock = setup()
    bus.write_byte(ADDR, 0x48)
    bus.write_byte(ADDR, 0x1E)
    clock.advance(0.01)
    assert adc(bus) == 0 and baro.stats["reset"] == 1


def test_pressure_follows_the_altitude_and_the_error_model() -> None:
    world = TruthWorld("vertical1d")
    errors = BaroErrors(noise_m=0.5, bias_m=0.0, bias_tau_s=300.0, scale_std=0.0)
    bus, _, clock = setup(world, errors=errors)
    clock.advance(100.0)
    err = []
    for _ in range(400):
        d2 = convert(bus, clock, 0x58)
        d1 = convert(bus, clock, 0x48)
        p, _, _ = reference_compensation(DS_C, d1, d2)
        t_mid = clock.now() - CONVERSION_TIME_S[4] / 2
        err.append(float(np.asarray(
            (288.15 / 0.0065) * (1.0 - (p / 101325.0) ** 0.190263)) - world.altitude_m(t_mid)))
        clock.advance(0.05)
    e = np.array(err)
    # 0.5 m white noise plus the 1 Pa quantisation (~0.085 m / sqrt(12)); n = 400 -> ~3.5 % on the std
    assert abs(e.mean()) < 5 * 0.5 / np.sqrt(400)
    assert abs(e.std() - 0.5) < 0.1


def test_prom_crc_fault() -> None:
    bus, baro, _ = setup(faults=BaroFaults(prom_crc_bad=True))
    prom = read_prom(bus)
    assert prom_crc4(prom) != prom[7] & 0xF
    assert baro.injected["prom_crc"] == 1


def test_adc_zero_and_saturation_faults_are_counted() -> None:
    bus, baro, clock = setup(faults=BaroFaults(adc_zero_rate=0.2, adc_saturate_rate=0.1))
    values = [convert(bus, clock, 0x48) for _ in range(500)]
    zeros = sum(v == 0 for v in values)
    sat = sum(v == 0xFFFFFF for v in values)
    assert zeros == baro.injected["adc_zero"] and sat == baro.injected["adc_saturate"]
    assert abs(zeros - 100) < 5 * np.sqrt(500 * 0.2 * 0.8)
    assert abs(sat - 500 * 0.8 * 0.1) < 5 * np.sqrt(500 * 0.08 * 0.92)


def test_spike_fault() -> None:
    bus, baro, clock = setup(faults=BaroFaults(spike_rate=0.1, spike_m=20.0))
    d2 = convert(bus, clock, 0x58)
    alts = []
    for _ in range(300):
        p, _, _ = reference_compensation(DS_C, convert(bus, clock, 0x48), d2)
        alts.append((288.15 / 0.0065) * (1.0 - (p / 101325.0) ** 0.190263))
    spikes = sum(abs(a - 500.0) > 10.0 for a in alts)
    assert spikes == baro.injected["spike"] > 10


def test_device_that_stops_answering_comes_back() -> None:
    bus, _, clock = setup(i2c=I2cFaults(absent_windows=((1.0, 0.5),)))
    assert convert(bus, clock, 0x48) != 0
    clock.advance(1.0)
    with pytest.raises(OSError) as exc:
        bus.write_byte(ADDR, 0x48)
    assert exc.value.errno == 121
    clock.advance(0.5)
    assert read_prom(bus) == list(DS_PROM)
    assert bus.injected_for(ADDR)["absent"] == 1


def test_bad_construction_is_refused() -> None:
    clock = VirtualClock()
    with pytest.raises(ValueError, match="0x77"):
        SimMS5611(TruthWorld(STATIC), clock, address=0x68, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="8 words"):
        SimMS5611(TruthWorld(STATIC), clock, rng=np.random.default_rng(0), prom=DS_PROM[:7])
