"""MS5611 driver: datasheet and AN520 vectors, integer compensation, PROM refusal, conversion schedule."""

from __future__ import annotations

import errno
import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.i2c import DeviceError, DeviceNotFound
from drivers.ms5611 import (
    MS5611,
    OSR_TABLE,
    check_prom,
    compensate,
    prom_crc4,
)
from hilnav.atmosphere import pressure_altitude_m

from .fakes import DS_PROM, AbsentBus, ManualClock, ScriptedMS5611Bus

DS_C = (40127, 36924, 23317, 23282, 33464, 28312)
DS_D1, DS_D2 = 9085466, 8569150


def test_datasheet_worked_example() -> None:
    assert compensate(DS_C, DS_D1, DS_D2) == (2007, 100009)


def test_an520_crc_vector() -> None:
    words = [0x3132, 0x3334, 0x3536, 0x3738, 0x3940, 0x4142, 0x4344, 0x4500]
    assert prom_crc4(words) == 0xB
    words[7] = 0x450B  # the same PROM with its CRC stored: valid
    assert check_prom(words) is None


def test_prom_vectors() -> None:
    assert prom_crc4(DS_PROM) == 3
    assert check_prom(DS_PROM) is None
    assert tuple(DS_PROM[1:7]) == DS_C
    # all zero: the CRC "matches" (0 == 0) but the PROM is refused anyway
    assert prom_crc4([0] * 8) == 0
    assert "all zero" in (check_prom([0] * 8, check_crc=False) or "")
    assert "0xFFFF" in (check_prom([0xFFFF] * 8, check_crc=False) or "")
    bad = [*DS_PROM[:7], 0x0100]
    assert "CRC-4 mismatch" in (check_prom(bad) or "")
    assert check_prom(bad, check_crc=False) is None  # the Navio2 option
    zero_c3 = [*DS_PROM]
    zero_c3[3] = 0
    zero_c3[7] = (zero_c3[7] & 0xFFF0) | prom_crc4(zero_c3)
    assert "C3" in (check_prom(zero_c3) or "")


@pytest.mark.parametrize(
    ("pressure_pa", "alt_m"), [(89874.6, 1000.0), (54019.9, 5000.0), (22632.1, 11000.0), (100009.0, 110.13)]
)
def test_isa_altitude_vectors(pressure_pa: float, alt_m: float) -> None:
    assert pressure_altitude_m(pressure_pa) == pytest.approx(alt_m, abs=0.02)


def test_isa_altitude_refuses_nonpositive_pressure() -> None:
    with pytest.raises(ValueError, match="positive"):
        pressure_altitude_m(0.0)


def _float_reference(c: tuple[int, ...], d1: int, d2: int) -> tuple[float, float]:
    """The datasheet formulas with exact division (ArduPilot's float variant)."""
    c1, c2, c3, c4, c5, c6 = c
    dt = d2 - c5 * 2**8
    temp = 2000 + dt * c6 / 2**23
    off = c2 * 2**16 + c4 * dt / 2**7
    sens = c1 * 2**15 + c3 * dt / 2**8
    if temp < 2000:
        t2 = dt * dt / 2**31
        off2 = 5 * (temp - 2000) ** 2 / 2
        sens2 = 5 * (temp - 2000) ** 2 / 4
        if temp < -1500:
            off2 += 7 * (temp + 1500) ** 2
            sens2 += 11 * (temp + 1500) ** 2 / 2
        temp -= t2
        off -= off2
        sens -= sens2
    return temp, (d1 * sens / 2**21 - off) / 2**15


@settings(max_examples=300, deadline=None, derandomize=True)
@given(d1=st.integers(6_000_000, 10_000_000), d2=st.integers(6_800_000, 10_400_000))
def test_integer_compensation_matches_float_formulas_within_rounding(d1: int, d2: int) -> None:
    """Over the DS operating range (-40..85 °C) the floor-shift rounding is the only difference from the
    exact formulas: under one count in TEMP, and that count squared in OFF2/SENS2 stays under 5 Pa."""
    temp_i, p_i = compensate(DS_C, d1, d2)
    temp_f, p_f = _float_reference(DS_C, d1, d2)
    assert isinstance(temp_i, int) and isinstance(p_i, int)
    if not -4000 <= temp_f <= 8500:
        return
    assert abs(temp_i - temp_f) <= 1.0
    assert abs(p_i - p_f) <= 5.0


def test_second_order_applies_below_20c_and_below_minus_15c() -> None:
    # a D2 giving a cold die: the second-order correction makes TEMP and P differ from first order
    d2_cold = (DS_C[4] << 8) - 1_400_000  # about -27 °C
    temp, p = compensate(DS_C, DS_D1, d2_cold)
    first_temp = 2000 + (((d2_cold - (DS_C[4] << 8)) * DS_C[5]) >> 23)
    assert first_temp < -1500
    assert temp < first_temp  # T2 > 0 is subtracted
    t_f, p_f = _float_reference(DS_C, DS_D1, d2_cold)
    assert abs(temp - t_f) <= 1 and abs(p - p_f) <= 5


def _sensor(clock: ManualClock, adc: list[int] | None = None, start: bool = True,
            **kw: object) -> tuple[MS5611, ScriptedMS5611Bus]:
    bus = ScriptedMS5611Bus(clock, DS_PROM, adc)
    dev = MS5611(bus, clock=clock.now, sleep=clock.sleep, bus_name="/dev/i2c-1", **kw)  # type: ignore[arg-type]
    if start:
        dev.start()
    return dev, bus


def test_constructor_touches_no_bus_and_start_resets_then_reads_prom(clock: ManualClock) -> None:
    dev, bus = _sensor(clock, start=False)
    assert bus.log == []
    with pytest.raises(DeviceError, match="before start"):
        dev.read()
    dev.start()
    assert bus.log[0][1:] == ("cmd", 0x1E)
    assert [r for _, k, r in bus.log[1:]] == [0xA0 + 2 * k for k in range(8)]
    assert bus.log[1][0] - bus.log[0][0] >= 2.8e-3  # DS: PROM reload after reset
    assert dev.prom.coeffs == DS_C and dev.prom.crc_stored == dev.prom.crc_computed == 3


def test_blocking_read_reproduces_worked_example(clock: ManualClock) -> None:
    dev, bus = _sensor(clock, adc=[DS_D2, DS_D1])
    s = dev.read()
    assert (s.pressure_pa, s.temp_c) == (100009.0, 20.07)
    assert s.alt_m == pytest.approx(110.13, abs=0.01)
    cmds = [(t, v) for t, k, v in bus.log if k == "cmd"]
    assert [v for _, v in cmds[-2:]] == [0x58, 0x48]  # D2 then D1 at OSR 4096
    reads = [t for t, k, r in bus.log if k == "read" and r == 0x00]
    # each ADC read comes no earlier than the maximum conversion time after its command
    for (t_cmd, _), t_read in zip(cmds[-2:], reads[-2:]):
        assert t_read - t_cmd >= OSR_TABLE[4096][1] - 1e-12
    assert s.t_s == pytest.approx(cmds[-1][0] + 0.5 * OSR_TABLE[4096][1])


@pytest.mark.parametrize("osr", sorted(OSR_TABLE))
def test_each_osr_uses_its_command_and_conversion_time(clock: ManualClock, osr: int) -> None:
    dev, bus = _sensor(clock, adc=[DS_D2, DS_D1], osr=osr)
    dev.read()
    code, t_conv = OSR_TABLE[osr]
    cmds = [v for _, k, v in bus.log if k == "cmd"]
    assert cmds[-2:] == [0x50 + code, 0x40 + code]
    assert clock.sleeps[-2:] == [t_conv, t_conv]


def test_zero_adc_is_a_failed_conversion_and_is_repeated(clock: ManualClock) -> None:
    dev, _bus = _sensor(clock, adc=[0, DS_D2, 0xFFFFFF, DS_D1])
    s = dev.read()
    assert s.pressure_pa == 100009.0
    assert dev.failed_conversions == 2
    with pytest.raises(DeviceError, match="returned 0"):
        dev.read()  # the queue is empty: every conversion reads 0


def test_poll_schedule_interleaves_one_d2_per_n_d1(clock: ManualClock) -> None:
    dev, bus = _sensor(clock, adc=[DS_D2] + [DS_D1] * 4 + [DS_D2] + [DS_D1] * 4, d1_per_d2=4)
    n_cmd0 = len([1 for _, k, _v in bus.log if k == "cmd"])
    samples = []
    while len(samples) < 8:
        assert dev.poll(clock.now()) is None  # nothing is due yet
        clock.t_s = dev.next_due_s
        s = dev.poll(clock.now())
        if s is not None:
            samples.append(s)
    cmds = [v for _, k, v in bus.log if k == "cmd"][n_cmd0:]
    assert cmds[:11] == [0x58, 0x48, 0x48, 0x48, 0x48, 0x58, 0x48, 0x48, 0x48, 0x48, 0x58]
    assert all(s.pressure_pa == 100009.0 for s in samples)
    ts = [s.t_s for s in samples]
    assert all(b > a for a, b in itertools.pairwise(ts))
    assert dev.samples == 8


def test_poll_repeats_a_failed_conversion(clock: ManualClock) -> None:
    dev, bus = _sensor(clock, adc=[DS_D2, 0, DS_D1])
    assert dev.poll() is None  # begins the schedule with a D2 conversion
    out = []
    for _ in range(3):
        clock.t_s = dev.next_due_s
        out.append(dev.poll())
    assert out[:2] == [None, None] and out[2] is not None
    cmds = [v for _, k, v in bus.log if k == "cmd"]
    assert cmds[-3:] == [0x48, 0x48, 0x48]  # D1 repeated after the 0, then the next D1
    assert dev.failed_conversions == 1


def test_absent_device_names_bus_and_address(clock: ManualClock) -> None:
    with pytest.raises(DeviceNotFound, match=r"MS5611 at 0x77 on /dev/i2c-1: not found \(I2C NACK\)"):
        MS5611(AbsentBus(), clock=clock.now, sleep=clock.sleep, bus_name="/dev/i2c-1").start()


def test_bad_prom_refused_with_a_clear_error(clock: ManualClock) -> None:
    bus = ScriptedMS5611Bus(clock, [*DS_PROM[:7], 0x0100])
    with pytest.raises(DeviceError, match="CRC-4 mismatch"):
        MS5611(bus, clock=clock.now, sleep=clock.sleep).start()
    bus0 = ScriptedMS5611Bus(clock, [0] * 8)
    with pytest.raises(DeviceError, match="all zero"):
        MS5611(bus0, check_crc=False, clock=clock.now, sleep=clock.sleep).start()
    dev = MS5611(ScriptedMS5611Bus(clock, [*DS_PROM[:7], 0x0100]), check_crc=False, clock=clock.now, sleep=clock.sleep)
    dev.start()
    assert dev.prom.crc_stored != dev.prom.crc_computed


def test_transient_bus_errors_are_retried_and_counted(clock: ManualClock) -> None:
    dev, bus = _sensor(clock, adc=[DS_D2, DS_D1])
    bus.fail_next = [errno.EIO]  # the next transfer (D2 start, not retried) fails once
    with pytest.raises(DeviceError, match="bus error"):
        dev.read()
    assert dev.bus_errors == 1
    # an ADC read is retried: one EIO costs one counted retry, the conversion result still arrives
    dev2, bus2 = _sensor(clock, adc=[DS_D2, DS_D1])
    bus2.fail_next = []
    assert dev2.poll() is None  # begins the schedule
    clock.t_s = dev2.next_due_s
    bus2.fail_next = [errno.EIO]
    assert dev2.poll() is None
    assert dev2.bus_errors == 1
    clock.t_s = dev2.next_due_s
    s = dev2.poll()
    assert s is not None and s.pressure_pa == 100009.0


def test_bad_arguments() -> None:
    clock = ManualClock()
    with pytest.raises(ValueError, match="osr"):
        MS5611(ScriptedMS5611Bus(clock, DS_PROM), osr=300)
    with pytest.raises(ValueError, match="d1_per_d2"):
        MS5611(ScriptedMS5611Bus(clock, DS_PROM), d1_per_d2=0)
    assert math.isclose(
        MS5611(ScriptedMS5611Bus(clock, DS_PROM), osr=1024, clock=clock.now, sleep=clock.sleep).sample_rate_hz,
        4 / (5 * 2.28e-3),
    )


#: the BMP180 datasheet's example calibration words (AC1 .. AC6, B1, B2 as read at 0xA0 .. 0xAE), whose
#: last nibble happens to be the MS5611 CRC-4 of them (one chip in 16): a BMP180 at 0x77 passes the CRC
BMP180_WORDS = [0x0198, 0xFFB8, 0xC7D1, 0x7FE5, 0x7FF5, 0x5A71, 0x182E, 0x0000]
BMP180_WORDS[7] |= prom_crc4(BMP180_WORDS)


def test_break9_a_bmp180_that_passes_the_crc_is_not_taken_for_an_ms5611(clock: ManualClock) -> None:
    assert check_prom(BMP180_WORDS) is None  # the CRC-4 alone lets it through
    dev = MS5611(ScriptedMS5611Bus(clock, BMP180_WORDS, [8_000_000] * 4), clock=clock.now, sleep=clock.sleep,
                 bus_name="/dev/i2c-1")
    with pytest.raises(DeviceError, match=r"MS5611 at 0x77 on /dev/i2c-1: .*not an MS5611's.*BMP180"):
        dev.start()


def test_break9_readings_outside_the_datasheet_range_are_counted_not_returned(clock: ManualClock) -> None:
    d1_vacuum = 1_000  # with the datasheet's coefficients: a negative pressure
    assert compensate(DS_C, d1_vacuum, DS_D2)[1] < 0
    dev, _bus = _sensor(clock, adc=[DS_D2, d1_vacuum, DS_D1])
    got = []
    for _ in range(4):  # D2 begun, D2 read and D1 begun, D1 (vacuum) read, D1 read
        clock.t_s = max(clock.t_s, dev.next_due_s)
        got.append(dev.poll(clock.now()))
    assert dev.implausible_samples == 1 and got[:3] == [None, None, None]
    assert got[3] is not None and got[3].pressure_pa == 100009.0 and math.isfinite(got[3].alt_m)
    assert dev.samples == 1
    with pytest.raises(DeviceError, match="outside the datasheet's range"):
        _sensor(clock, adc=[DS_D2, d1_vacuum])[0].read()
