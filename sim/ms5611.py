"""A command-level MS5611-01BA03 behind the simulated I2C bus (TE datasheet; drivers.md 2, 4).

Constructor (the contract other packages build against)::

    SimMS5611(world, clock, *, address=0x77, rng, prom=DS_PROM, errors=BaroErrors(),
              faults=BaroFaults(), temp_offset_c=0.0)
    bus.attach(baro.address, baro)

``world`` is anything with ``altitude_m(t_s) -> float`` (a :class:`sim.world.TruthWorld`). The
true static pressure is the ISA pressure of the true altitude plus the baro error model (SPEC
section 3, in metres: ``isa_pressure_pa(h_true + dh_B)``); the die temperature is the ISA
temperature there plus ``temp_offset_c``. D1/D2 are found by inverting the datasheet
compensation (first and second order) for that pressure and temperature, so a correct driver
gets back the pressure to the datasheet's 1 Pa resolution.

Commands (a written byte is a command): RESET 0x1E; CONVERT D1 0x40/42/44/46/48 and D2
0x50/52/54/56/58 for OSR 256..4096; ADC READ 0x00 then a 3-byte read (big-endian); PROM READ
0xA0 + 2k then a 2-byte read (big-endian). ``read_i2c_block_data(a, cmd, n)`` is therefore a
command followed by an n-byte read, as Linux's ms5611_i2c.c does it.

ADC semantics (drivers.md section 2): a conversion takes the Linux driver's maximum time for its
OSR (600/1170/2280/4540/9040 us); an ADC read before it is done returns 0 and spoils that
conversion (it goes on, its result is wrong); a read with no finished conversion, or a second
read of the same one, returns 0; a conversion command during a conversion gives a wrong result.
The value of a conversion is that of the middle of its conversion time.

Not modelled: the time a RESET takes to reload the PROM, self-heating, OSR-dependent noise (the
noise is the error model's).

Helpers: ``prom_crc4(words)`` (AN520), ``make_prom(c1..c6)``, ``compensate(prom, d1, d2)`` and its
inverse ``raw_from_physical(prom, pressure_pa, temp_c)``.

``injected`` counts faults (keys in :class:`sim.faults.BaroFaults`); ``stats`` counts events
(``conversions``, ``reads_ok``, ``early_read``, ``read_without_conversion``,
``convert_during_conversion``, ``unknown_command``, ``reset``).
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Sequence

import numpy as np

from hilnav.atmosphere import isa_pressure_pa, isa_temperature_c
from sim.clock import Clock
from sim.errmodels import BaroErrorModel, BaroErrors
from sim.faults import BaroFaults, new_counter
from sim.world import AltitudeSource

CMD_RESET = 0x1E
CMD_ADC_READ = 0x00
CMD_CONVERT_D1 = 0x40
CMD_CONVERT_D2 = 0x50
CMD_PROM_READ = 0xA0
#: maximum conversion time per OSR 256, 512, 1024, 2048, 4096 (Linux ms5611_core.c), seconds
CONVERSION_TIME_S = (600e-6, 1170e-6, 2280e-6, 4540e-6, 9040e-6)
OSR_VALUES = (256, 512, 1024, 2048, 4096)
ADC_MAX = 0xFFFFFF

#: PROM with the datasheet's example coefficients C1..C6 (drivers.md section 2); CRC nibble 3
DS_PROM: tuple[int, ...] = (0x0000, 0x9CBF, 0x903C, 0x5B15, 0x5AF2, 0x82B8, 0x6E98, 0x0103)


def prom_crc4(words: Sequence[int]) -> int:
    """CRC-4 of the 8 PROM words as AN520 computes it (the CRC nibble itself taken as 0)."""
    if len(words) != 8:
        raise ValueError(f"the MS5611 PROM has 8 words, got {len(words)}")
    data = [*words[:7], words[7] & 0xFF00]
    rem = 0
    for word in data:
        for byte in (word >> 8, word & 0xFF):
            rem ^= byte
            for _ in range(8):
                rem = ((rem << 1) ^ 0x3000) if rem & 0x8000 else (rem << 1)
                rem &= 0xFFFF
    return (rem >> 12) & 0xF


def make_prom(c: Sequence[int], factory: int = 0, w7_reserved: int = 0x010) -> tuple[int, ...]:
    """A PROM image from coefficients C1..C6, with a correct CRC nibble in word 7.

    ``w7_reserved`` is word 7's bits 15..4 (0x010 in the datasheet's example part).
    """
    if len(c) != 6 or any(not 0 <= v <= 0xFFFF for v in c):
        raise ValueError(f"need 6 coefficients C1..C6 in 0..65535, got {list(c)!r}")
    words = [factory & 0xFFFF, *c, (w7_reserved & 0xFFF) << 4]
    words[7] |= prom_crc4(words)
    return tuple(words)


def _terms(prom: Sequence[int], d2: int) -> tuple[int, int, int]:
    """(TEMP, OFF, SENS) of D2, datasheet first and second order: what compensation and its inverse share.

    Integer arithmetic with Python's ``>>`` (floor, like Linux ms5611_core.c).
    """
    c1, c2, c3, c4, c5, c6 = prom[1:7]
    dt = d2 - (c5 << 8)
    temp = 2000 + ((dt * c6) >> 23)
    off = (c2 << 16) + ((c4 * dt) >> 7)
    sens = (c1 << 15) + ((c3 * dt) >> 8)
    if temp < 2000:
        t2 = (dt * dt) >> 31
        off2 = (5 * (temp - 2000) ** 2) >> 1
        sens2 = (5 * (temp - 2000) ** 2) >> 2
        if temp < -1500:
            off2 += 7 * (temp + 1500) ** 2
            sens2 += (11 * (temp + 1500) ** 2) >> 1
        temp -= t2
        off -= off2
        sens -= sens2
    return temp, off, sens


def compensate(prom: Sequence[int], d1: int, d2: int) -> tuple[int, int]:
    """(pressure in Pa, temperature in 0.01 degC) from D1/D2, datasheet first and second order.

    Integer arithmetic with Python's ``>>`` (floor, like Linux ms5611_core.c); D1*SENS exceeds 2**53.
    """
    temp, off, sens = _terms(prom, d2)
    p = (((d1 * sens) >> 21) - off) >> 15
    return p, temp


@functools.lru_cache(maxsize=1024)
def _smallest_d2(prom: tuple[int, ...], temp_min: int) -> int:
    """The smallest D2 whose compensated TEMP is >= ``temp_min`` (0.01 degC): a bisection over the
    24-bit ADC range, since TEMP rises with D2 (the second-order term included). Cached: a die's
    temperature stays within a few hundred of these values, and each search costs 24 compensations."""
    lo, hi = 0, ADC_MAX
    while lo < hi:
        mid = (lo + hi) // 2
        if compensate(prom, 0, mid)[1] >= temp_min:
            hi = mid
        else:
            lo = mid + 1
    return lo


def raw_from_physical(prom: Sequence[int], pressure_pa: float, temp_c: float) -> tuple[int, int]:
    """The (D1, D2) a chip with this PROM would convert at this pressure and die temperature.

    D2 is the ADC value whose compensated TEMP is nearest ``temp_c`` (TEMP rises with D2, also
    with the second-order term, so a bisection finds it); D1 then solves the pressure formula with
    that D2's OFF and SENS.
    """
    target_t = temp_c * 100.0
    if not math.isfinite(target_t):
        raise ValueError(f"die temperature must be finite, got {temp_c!r} degC")
    # TEMP is an integer: TEMP >= target_t  <=>  TEMP >= ceil(target_t)
    d2 = _smallest_d2(tuple(prom), math.ceil(target_t))
    if d2 > 0 and abs(compensate(prom, 0, d2 - 1)[1] - target_t) < abs(compensate(prom, 0, d2)[1] - target_t):
        d2 -= 1
    # OFF and SENS of this D2, second order included
    _, off, sens = _terms(prom, d2)
    if sens <= 0:
        raise ValueError(f"PROM coefficients give SENS <= 0 at {temp_c} degC; not a usable MS5611 PROM")
    # P = (D1*SENS/2^21 - OFF)/2^15, floored; aim half a count up so the floor lands on round(P)
    d1 = int(((round(pressure_pa) + 0.5) * 32768.0 + off) * 2097152.0 / sens)
    d1 = min(max(d1, 0), ADC_MAX)
    return d1, d2


class SimMS5611:
    """The MS5611 as an I2C slave: each written byte is a command, reads return its data."""

    def __init__(
        self,
        world: AltitudeSource,
        clock: Clock,
        *,
        address: int = 0x77,
        rng: np.random.Generator,
        prom: Sequence[int] = DS_PROM,
        errors: BaroErrors | None = None,
        faults: BaroFaults | None = None,
        temp_offset_c: float = 0.0,
    ) -> None:
        if address not in (0x76, 0x77):
            raise ValueError(f"an MS5611 answers at 0x77 (CSB low) or 0x76 (CSB high), not {address:#04x}")
        if len(prom) != 8 or any(not isinstance(w, int) or not 0 <= w <= 0xFFFF for w in prom):
            raise ValueError(f"prom must be 8 words 0..0xFFFF, got {list(prom)!r}")
        if not hasattr(world, "altitude_m"):
            raise TypeError("SimMS5611 needs a truth source with altitude_m(t_s) (e.g. sim.world.TruthWorld)")
        self.world = world
        self.clock = clock
        self.address = address
        self.rng = rng
        self.errors = errors or BaroErrors()
        self.faults = faults or BaroFaults()
        self.temp_offset_c = float(temp_offset_c)
        self.error_model = BaroErrorModel(self.errors, rng)
        self.injected: Counter[str] = new_counter()
        self.stats: Counter[str] = new_counter()
        self.true_prom = tuple(prom)  # what the compensation is computed with
        words = list(prom)
        if self.faults.prom_crc_bad:
            # flip one bit of C1; a single-bit error always changes a CRC-4 with this polynomial
            words[1] ^= 0x0001
            self.injected["prom_crc"] += 1
        self.prom = tuple(words)  # what the chip returns
        # an in-flight conversion: (kind "D1"/"D2", t_done, t_mid, spoiled)
        self._conv: tuple[str, float, float, bool] | None = None
        self._result: int | None = None
        self._cmd: int | None = None
        self._t_last_d1: float | None = None
        # the last value behind each kind, for tests: (pressure_pa, temp_c)
        self.last_truth: tuple[float, float] = (float("nan"), float("nan"))

    # --- physics ----------------------------------------------------------------------------
    def _physical(self, t_s: float, for_pressure: bool) -> tuple[float, float]:
        h_true = self.world.altitude_m(t_s)
        temp_c = isa_temperature_c(h_true) + self.temp_offset_c
        if not for_pressure:
            return float("nan"), temp_c
        dt = 0.0 if self._t_last_d1 is None else t_s - self._t_last_d1
        self._t_last_d1 = t_s
        h_meas = float(self.error_model.apply(h_true, dt))
        if self.faults.spike_rate > 0.0 and self.rng.random() < self.faults.spike_rate:
            h_meas += self.faults.spike_m * (1.0 if self.rng.random() < 0.5 else -1.0)
            self.injected["spike"] += 1
        return isa_pressure_pa(h_meas), temp_c

    def _convert(self, kind: str, t_mid: float) -> int:
        p_pa, temp_c = self._physical(t_mid, kind == "D1")
        self.last_truth = (p_pa, temp_c) if kind == "D1" else (self.last_truth[0], temp_c)
        d1, d2 = raw_from_physical(self.true_prom, p_pa if kind == "D1" else 101325.0, temp_c)
        return d1 if kind == "D1" else d2

    def _finish(self, now: float) -> None:
        if self._conv is not None and now >= self._conv[1]:
            kind, _, t_mid, spoiled = self._conv
            value = self._convert(kind, t_mid)
            # a spoiled conversion still ends with a value, just not the right one
            self._result = (value ^ 0x5A5A5A) & ADC_MAX if spoiled else value
            self._conv = None

    # --- the I2C slave --------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        now = self.clock.now()
        self._finish(now)
        for cmd in data:
            self._command(cmd, now)

    def _command(self, cmd: int, now: float) -> None:
        self._cmd = None
        if cmd == CMD_RESET:
            self._conv = None
            self._result = None
            self.stats["reset"] += 1
        elif cmd == CMD_ADC_READ:
            self._cmd = cmd
        elif (cmd & 0xF0) in (CMD_CONVERT_D1, CMD_CONVERT_D2) and (cmd & 0x0F) in (0, 2, 4, 6, 8):
            spoiled = self._conv is not None
            if spoiled:
                self.stats["convert_during_conversion"] += 1
            t_conv = CONVERSION_TIME_S[(cmd & 0x0F) // 2]
            kind = "D1" if (cmd & 0xF0) == CMD_CONVERT_D1 else "D2"
            self._conv = (kind, now + t_conv, now + t_conv / 2, spoiled)
            self._result = None
            self.stats["conversions"] += 1
        elif CMD_PROM_READ <= cmd <= 0xAE and cmd % 2 == 0:
            self._cmd = cmd
        else:
            self.stats["unknown_command"] += 1

    def read(self, n: int) -> bytes:
        now = self.clock.now()
        self._finish(now)
        if self._cmd == CMD_ADC_READ:
            value = self._adc_read()
            data = value.to_bytes(3, "big")
        elif self._cmd is not None:
            data = self.prom[(self._cmd - CMD_PROM_READ) // 2].to_bytes(2, "big")
        else:
            data = b""
        return (data + bytes(n))[:n]

    def _adc_read(self) -> int:
        if self._conv is not None:
            kind, t_done, t_mid, _ = self._conv
            self._conv = (kind, t_done, t_mid, True)  # it goes on, but its result is now wrong
            self.stats["early_read"] += 1
            return 0
        if self._result is None:
            self.stats["read_without_conversion"] += 1
            return 0
        value, self._result = self._result, None
        f = self.faults
        if f.adc_zero_rate > 0.0 and self.rng.random() < f.adc_zero_rate:
            self.injected["adc_zero"] += 1
            return 0
        if f.adc_saturate_rate > 0.0 and self.rng.random() < f.adc_saturate_rate:
            self.injected["adc_saturate"] += 1
            return ADC_MAX
        self.stats["reads_ok"] += 1
        return value

    def __repr__(self) -> str:
        return f"SimMS5611({self.address:#04x}, converting={self._conv is not None})"
