"""MS5611-01BA03 barometer over I2C: PROM with CRC-4, D1/D2 conversions, integer compensation.

Facts from the TE datasheet (DS) and application note AN520, cross-read with Linux
``ms5611_core.c`` and ArduPilot ``AP_Baro_MS5611.cpp`` (reference/drivers.md §2).

Two ways to read it:

* :meth:`MS5611.read` blocks for one full cycle (D2, then D1) and returns one :class:`BaroSample`;
* :meth:`MS5611.start` / :meth:`MS5611.poll` is a non-blocking schedule for the daemon's I2C worker
  thread: ``poll(now)`` reads the ADC when the running conversion's time is up and starts the next
  one. The schedule interleaves one temperature (D2) conversion per ``d1_per_d2`` pressure (D1)
  conversions, as ArduPilot does (temperature changes slowly; pressure is what the filter needs).

An ADC read of 0 means the conversion did not happen or was disturbed (DS: a read without a
finished conversion returns 0); 0xFFFFFF is what a floating bus reads. Both are discarded, counted in
``failed_conversions`` and the same conversion is repeated.

Plausibility (another chip at 0x76/0x77 can answer the same commands: a BMP180's calibration words
may pass the CRC-4 by chance, one time in 16): :func:`check_coefficients` refuses at :meth:`MS5611.start`
coefficients with which the datasheet's operating range (−40..85 °C, 10..1200 mbar) does not fit the
24-bit ADC or the compensation's intermediate values leave the datasheet's ranges; in flight a
compensated temperature or pressure outside that range is not a sample (``implausible_samples``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from drivers.i2c import BusDevice, DeviceError, I2CDevice, SMBusLike, be_u16
from hilnav.atmosphere import pressure_altitude_m
from hilnav.samples import BaroSample

CMD_RESET = 0x1E
CMD_ADC_READ = 0x00
CMD_PROM_BASE = 0xA0  # + 2k for word k = 0..7
CMD_CONVERT_D1 = 0x40  # + OSR code
CMD_CONVERT_D2 = 0x50

#: OSR -> (command offset, maximum conversion time in s). Maximum, not typical, times (DS table
#: "ADC conversion time", Linux ms5611_core.c): reading before the maximum risks a 0 result.
OSR_TABLE: dict[int, tuple[int, float]] = {
    256: (0x00, 0.60e-3),
    512: (0x02, 1.17e-3),
    1024: (0x04, 2.28e-3),
    2048: (0x06, 4.54e-3),
    4096: (0x08, 9.04e-3),
}
#: DS: the PROM reload after RESET takes 2.8 ms; ArduPilot waits 4 ms, Linux 3-4 ms
RESET_WAIT_S = 4e-3

def prom_crc4(words: Sequence[int]) -> int:
    """The CRC-4 of the 8 PROM words as AN520 computes it (the low nibble of word 7 excluded)."""
    if len(words) != 8:
        raise ValueError(f"prom_crc4 needs the 8 PROM words, got {len(words)}")
    data = [w & 0xFFFF for w in words]
    data[7] &= 0xFF00  # AN520: the CRC nibble itself is not part of the sum
    rem = 0
    for w in data:
        for byte in (w >> 8, w & 0xFF):
            rem ^= byte
            for _ in range(8):
                rem = ((rem << 1) ^ 0x3000) if rem & 0x8000 else (rem << 1)
                rem &= 0xFFFF
    return (rem >> 12) & 0xF


def check_prom(words: Sequence[int], check_crc: bool = True) -> str | None:
    """Why a PROM cannot be used, or None when it can.

    All-zero and all-0xFFFF contents are refused even without the CRC check (an all-zero PROM has a
    "valid" CRC of 0; Linux rejects CRC 0 for that reason). A zero coefficient C1..C6 is implausible
    for a calibrated part and would make the compensation meaningless.
    """
    if len(words) != 8:
        return f"PROM has {len(words)} words, expected 8"
    if all(w == 0 for w in words):
        return "PROM reads all zero (no chip answering with data, or a dead part)"
    if all(w == 0xFFFF for w in words):
        return "PROM reads all 0xFFFF (bus stuck high: check SDA/SCL pull-ups and the PS pin)"
    if check_crc:
        stored = words[7] & 0xF
        computed = prom_crc4(words)
        if computed != stored:
            return (
                f"PROM CRC-4 mismatch (stored {stored:#x}, computed {computed:#x}); the calibration "
                "cannot be trusted. Retry; if a known-good part fails (e.g. Navio2), pass check_crc=False"
            )
    zero = [f"C{k}" for k in range(1, 7) if words[k] == 0]
    if zero:
        return f"PROM coefficient(s) {', '.join(zero)} are zero, which no calibrated part has"
    return None


#: DS "pressure and temperature calculation" table: the ranges of the variables (TEMP in 0.01 °C, P in Pa)
TEMP_MIN, TEMP_MAX = -4000, 8500
P_MIN_PA, P_MAX_PA = 1000, 120000
DT_MIN, DT_MAX = -16776960, 16777216
OFF_MIN, OFF_MAX = -8589672450, 12884705280
SENS_MIN, SENS_MAX = -4294836225, 6442352640
ADC_MAX = (1 << 24) - 1


def check_coefficients(coeffs: Sequence[int]) -> str | None:
    """Why C1..C6 cannot be an MS5611's, or None when they can: at the datasheet's extreme and reference
    temperatures (−40, 20, 85 °C), the D2 that gives the temperature, OFF and SENS must lie in the
    datasheet's ranges and the pressures 10 and 1200 mbar must be D1 values the 24-bit ADC can give
    (first-order compensation, DS; the second order changes them by less than the margins here)."""
    c1, c2, c3, c4, c5, c6 = (int(c) for c in coeffs)
    if c6 <= 0 or c1 <= 0:
        return f"C1 = {c1}, C6 = {c6}: pressure and temperature sensitivities must be positive"
    for temp in (TEMP_MIN, 2000, TEMP_MAX):
        dt = ((temp - 2000) << 23) // c6
        d2 = (c5 << 8) + dt
        off = (c2 << 16) + ((c4 * dt) >> 7)
        sens = (c1 << 15) + ((c3 * dt) >> 8)
        if not (DT_MIN <= dt <= DT_MAX and 0 < d2 <= ADC_MAX):
            return f"{temp / 100:g} °C would need D2 = {d2}, outside the 24-bit ADC (C5 = {c5}, C6 = {c6})"
        if not (OFF_MIN <= off <= OFF_MAX and 0 < sens <= SENS_MAX):
            return f"at {temp / 100:g} °C OFF = {off} or SENS = {sens} is outside the datasheet's range"
        for p in (P_MIN_PA, P_MAX_PA):
            d1 = (((p << 15) + off) << 21) // sens
            if not 0 < d1 <= ADC_MAX:
                return (f"{p / 100:g} mbar at {temp / 100:g} °C would need D1 = {d1}, outside the 24-bit ADC "
                        f"(C1 = {c1}, C2 = {c2})")
    return None


def compensate(coeffs: Sequence[int], d1: int, d2: int) -> tuple[int, int]:
    """DS first- and second-order compensation in integers: (TEMP in 0.01 °C, P in Pa).

    ``coeffs`` = (C1, ..., C6) from PROM words 1..6. All divisions by powers of two are Python ``>>``,
    i.e. floor for negative values (as Linux ``ms5611_core.c``, which shifts signed 64-bit values);
    ArduPilot computes in float and can differ by one count in TEMP below 20 °C. Python ints cannot
    overflow (D1·SENS is about 1.2e16, beyond float precision but not beyond an int).
    """
    c1, c2, c3, c4, c5, c6 = (int(c) for c in coeffs)
    dt = d2 - (c5 << 8)
    temp = 2000 + ((dt * c6) >> 23)
    off = (c2 << 16) + ((c4 * dt) >> 7)
    sens = (c1 << 15) + ((c3 * dt) >> 8)
    if temp < 2000:  # DS "second order temperature compensation", low temperature
        t2 = (dt * dt) >> 31
        d = temp - 2000
        off2 = (5 * d * d) >> 1
        sens2 = (5 * d * d) >> 2
        if temp < -1500:  # very low temperature
            e = temp + 1500
            off2 += 7 * e * e
            sens2 += (11 * e * e) >> 1
        temp -= t2
        off -= off2
        sens -= sens2
    pressure = (((d1 * sens) >> 21) - off) >> 15
    return temp, pressure


@dataclass(frozen=True, slots=True)
class Prom:
    """The factory calibration: the 8 raw words and C1..C6."""

    words: tuple[int, ...]

    @property
    def coeffs(self) -> tuple[int, int, int, int, int, int]:
        w = self.words
        return (w[1], w[2], w[3], w[4], w[5], w[6])

    @property
    def crc_stored(self) -> int:
        return self.words[7] & 0xF

    @property
    def crc_computed(self) -> int:
        return prom_crc4(self.words)


_D1 = "D1"
_D2 = "D2"


class MS5611(BusDevice):
    """MS5611 on an I2C bus. The constructor checks the settings and touches no bus: :meth:`start`
    resets the chip and reads and checks its PROM; :meth:`reinitialise` does it again (on a new bus
    handle if given) keeping every counter. :meth:`poll` begins the interleaved schedule by itself.

    Counters: ``failed_conversions`` (ADC 0 / 0xFFFFFF, conversion repeated), ``bus_errors``
    (transfer attempts that failed), ``samples`` (BaroSamples produced), ``implausible_samples``
    (compensated temperature or pressure outside the datasheet's range: not returned).
    """

    def __init__(
        self,
        bus: SMBusLike,
        address: int = 0x77,
        osr: int = 4096,
        *,
        check_crc: bool = True,
        d1_per_d2: int = 4,
        device_id: str = "baro0",
        bus_name: str | None = None,
        retries: int = 3,
        max_conversion_retries: int = 3,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if osr not in OSR_TABLE:
            raise ValueError(f"MS5611: osr={osr!r} is not supported; choose one of {sorted(OSR_TABLE)}")
        if d1_per_d2 < 1:
            raise ValueError(
                f"MS5611: d1_per_d2 must be >= 1 (pressure conversions per temperature), got {d1_per_d2}"
            )
        self.dev = I2CDevice(bus, address, "MS5611", bus_name, retries)
        self.osr = osr
        self._osr_code, self.conversion_time_s = OSR_TABLE[osr]
        self.d1_per_d2 = d1_per_d2
        self.device_id = device_id
        self.max_conversion_retries = max_conversion_retries
        self._clock = clock
        self._sleep = sleep
        self.failed_conversions = 0
        self.samples = 0
        self.implausible_samples = 0
        # non-blocking schedule state
        self._running: str | None = None  # which conversion is in progress
        self._started_at = 0.0
        self._due_at = 0.0
        self._d1_since_d2 = 0
        self._d2_raw: int | None = None
        self._check_crc = check_crc
        self._prom: Prom | None = None

    # --- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """RESET, then read and check the PROM (raises DeviceError); the schedule starts at the next poll."""
        self._prom = None
        self.reset()
        self._prom = self._read_prom(self._check_crc)

    def reinitialise(self, bus: SMBusLike | None = None) -> None:
        """:meth:`start` again (on ``bus``, a reopened handle, if given): the counters run on."""
        if bus is not None:
            self.rebind(bus)
        self.start()

    @property
    def prom(self) -> Prom:
        if self._prom is None:
            raise self.dev.error("used before start(): the PROM has not been read")
        return self._prom

    # --- set-up ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """RESET command, then the PROM reload time. A NACK here is "not found"."""
        self.dev.command(CMD_RESET)
        self._sleep(RESET_WAIT_S)
        self._running = None

    def _read_prom(self, check_crc: bool) -> Prom:
        words = tuple(be_u16(self.dev.command_read(CMD_PROM_BASE + 2 * k, 2)) for k in range(8))
        problem = check_prom(words, check_crc)
        if problem is None:
            coeff_problem = check_coefficients(words[1:7])
            if coeff_problem is not None:
                problem = (f"PROM coefficients are not an MS5611's ({coeff_problem}); another chip answers at "
                           "this address (a BMP180/BMP280?), or the PROM read is corrupt")
        if problem is not None:
            raise self.dev.error(problem)
        return Prom(words)

    # --- one conversion ---------------------------------------------------------------------------
    def _start_conversion(self, which: str) -> None:
        base = CMD_CONVERT_D1 if which == _D1 else CMD_CONVERT_D2
        # not retried: a second convert command during a conversion corrupts it (DS); a failed start
        # shows up as an ADC 0 and is repeated by the schedule
        self.dev.command(base + self._osr_code, retry=False)
        self._running = which
        self._started_at = self._clock()
        self._due_at = self._started_at + self.conversion_time_s

    def _read_adc(self) -> int | None:
        """The 24-bit result, or None for a failed conversion (counted)."""
        data = self.dev.command_read(CMD_ADC_READ, 3)
        self._running = None
        raw = (data[0] << 16) | (data[1] << 8) | data[2]
        if raw in (0, 0xFFFFFF):
            self.failed_conversions += 1
            return None
        return raw

    def _convert_blocking(self, which: str) -> tuple[int, float]:
        """(raw, mid-conversion time); repeats a failed conversion a bounded number of times."""
        for _ in range(1 + self.max_conversion_retries):
            self._start_conversion(which)
            t_mid = self._started_at + 0.5 * self.conversion_time_s
            self._sleep(self.conversion_time_s)
            raw = self._read_adc()
            if raw is not None:
                return raw, t_mid
        raise self.dev.error(
            f"{which} conversion returned 0 {1 + self.max_conversion_retries} times; the chip is not "
            "converting (check the supply and that nothing else talks to it)"
        )

    def _sample(self, d1: int, d2: int, t_s: float) -> BaroSample | None:
        """The sample of a D1/D2 pair; None (counted in implausible_samples) outside the DS ranges."""
        temp_centi, pressure_pa = compensate(self.prom.coeffs, d1, d2)
        if not (TEMP_MIN <= temp_centi <= TEMP_MAX and P_MIN_PA <= pressure_pa <= P_MAX_PA):
            self.implausible_samples += 1
            return None
        self.samples += 1
        alt = pressure_altitude_m(float(pressure_pa))
        return BaroSample(
            t_s=t_s,
            pressure_pa=float(pressure_pa),
            temp_c=temp_centi / 100.0,
            alt_m=alt,
            device_id=self.device_id,
        )

    def read(self) -> BaroSample:
        """One full blocking cycle: D2 then D1; the sample time is the middle of the D1 conversion."""
        self._running = None
        if self._prom is None:  # refuses a chip that was never started, before any conversion
            raise self.dev.error("read before start(): the PROM has not been read")
        d2, _ = self._convert_blocking(_D2)
        self._d2_raw = d2
        d1, t_mid = self._convert_blocking(_D1)
        sample = self._sample(d1, d2, t_mid)
        if sample is None:
            raise self.dev.error(
                f"compensated reading outside the datasheet's range ({TEMP_MIN / 100:g}..{TEMP_MAX / 100:g} °C, "
                f"{P_MIN_PA / 100:g}..{P_MAX_PA / 100:g} mbar): D1 = {d1}, D2 = {d2}")
        return sample

    # --- non-blocking schedule --------------------------------------------------------------------
    def _begin_schedule(self) -> None:
        """Begin the interleaved schedule with a temperature conversion."""
        self._d1_since_d2 = 0
        self._d2_raw = None
        self._start_conversion(_D2)

    @property
    def next_due_s(self) -> float:
        """Clock time at which the running conversion is finished (when to call :meth:`poll`)."""
        return self._due_at

    def poll(self, now: float | None = None) -> BaroSample | None:
        """If the running conversion is done: read it, start the next, and return a sample if one is complete.

        Never blocks. Returns a BaroSample after each good D1 once a D2 is known; otherwise None.
        Bus failures raise :class:`~drivers.i2c.DeviceError` after the bounded retries.
        """
        t = self._clock() if now is None else now
        if self._running is None:
            if self._prom is None:
                raise self.dev.error("polled before start(): the PROM has not been read")
            self._begin_schedule()
            return None
        if t < self._due_at:
            return None
        which = self._running
        t_mid = self._started_at + 0.5 * self.conversion_time_s
        raw = self._read_adc()
        if raw is None:
            self._start_conversion(which)  # repeat the same conversion
            return None
        sample: BaroSample | None = None
        if which == _D2:
            self._d2_raw = raw
            self._d1_since_d2 = 0
        else:
            self._d1_since_d2 += 1
            if self._d2_raw is not None:
                sample = self._sample(raw, self._d2_raw, t_mid)
        nxt = _D2 if self._d1_since_d2 >= self.d1_per_d2 else _D1
        self._start_conversion(nxt)
        return sample

    @property
    def sample_rate_hz(self) -> float:
        """Pressure samples per second of the interleaved schedule at this OSR (upper bound)."""
        cycle_s = self.conversion_time_s * (self.d1_per_d2 + 1)
        return self.d1_per_d2 / cycle_s


__all__ = [
    "MS5611",
    "OSR_TABLE",
    "DeviceError",
    "Prom",
    "check_coefficients",
    "check_prom",
    "compensate",
    "prom_crc4",
]
