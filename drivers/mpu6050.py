"""MPU-6050 IMU over I2C, read through its FIFO so that sample times come from the sensor's clock.

Register facts from InvenSense RM-MPU-6000A-00 rev 4.2 (RM) and the product specification (PS),
sequences cross-read with ArduPilot ``AP_InertialSensor_Invensense.cpp`` and Linux
``inv_mpu6050`` (reference/drivers.md §1).

The chip samples accel, temperature and gyro at ``gyro_rate / (1 + SMPLRT_DIV)`` and appends one
14-byte packet per sample to a 1024-byte FIFO. :meth:`MPU6050.read` drains whole packets in one burst,
so the Python scheduler only decides *when* samples are collected, never *when* they were taken.

Frames: the chip axes (mounted flat, component side up) are x forward, y left, z up, and read +1 g on
z at rest. ``orientation`` maps them to the body frame FRD of :class:`~hilnav.samples.ImuSample`,
whose accelerometer reads specific force (-g on z at rest).
"""

from __future__ import annotations

import itertools
import math
import struct
import time
from collections.abc import Callable, Sequence

from drivers.i2c import BusDevice, DeviceError, I2CDevice, SMBusLike, be_u16
from hilnav.atmosphere import G0_MPS2
from hilnav.samples import ImuSample

# --- registers (RM section 3, register map) --------------------------------------------------------
REG_SMPLRT_DIV = 0x19
REG_CONFIG = 0x1A
REG_GYRO_CONFIG = 0x1B
REG_ACCEL_CONFIG = 0x1C
REG_FIFO_EN = 0x23
REG_INT_PIN_CFG = 0x37
REG_INT_ENABLE = 0x38
REG_INT_STATUS = 0x3A
REG_ACCEL_XOUT_H = 0x3B
REG_TEMP_OUT_H = 0x41
REG_USER_CTRL = 0x6A
REG_PWR_MGMT_1 = 0x6B
REG_FIFO_COUNTH = 0x72
REG_FIFO_R_W = 0x74
REG_WHO_AM_I = 0x75

WHO_AM_I_MPU6050 = 0x68
#: other InvenSense parts that answer at the same addresses (ArduPilot's table), for a useful message
KNOWN_WHO_AM_I: dict[int, str] = {
    0x68: "MPU-6050/MPU-6000",
    0x70: "MPU-6500",
    0x71: "MPU-9250",
    0x73: "MPU-9255",
    0x98: "ICM-20689",
    0x12: "ICM-20602",
    0x11: "ICM-20608",
    0xAF: "ICM-20608-G",
    0xEA: "ICM-20948",
}

PWR_DEVICE_RESET = 0x80
PWR_SLEEP = 0x40
PWR_CLKSEL_PLL_ZGYRO = 0x03  # RM 4.28: a gyro PLL is recommended over the internal 8 MHz oscillator
USER_FIFO_EN = 0x40
USER_I2C_MST_EN = 0x20
USER_FIFO_RESET = 0x04
FIFO_EN_TEMP_GYRO_ACCEL = 0xF8  # TEMP, XG, YG, ZG, ACCEL (RM 4.7)
INT_FIFO_OFLOW = 0x10
INT_DATA_RDY = 0x01

FIFO_SIZE_B = 1024
PACKET_B = 14  # accel xyz, temp, gyro xyz: int16 big-endian each, in register order (RM 4.7)
_PACKET = struct.Struct(">7h")

# datasheet delays (ArduPilot start-up; Linux inv_mpu_core.c)
RESET_WAIT_S = 0.100
I2C_MST_OFF_WAIT_S = 0.010
CLOCK_WAIT_S = 0.005
#: gyro start-up 30 ms typ (PS 6.1), Linux waits 60 ms; accel 20 ms
SENSOR_STARTUP_S = 0.060


#: AFS_SEL -> (range in g, LSB per g) (RM 4.17)
ACCEL_RANGES: dict[int, tuple[int, float]] = {
    2: (0, 16384.0),
    4: (1, 8192.0),
    8: (2, 4096.0),
    16: (3, 2048.0),
}
#: FS_SEL -> (range in °/s, LSB per °/s) (RM 4.19)
GYRO_RANGES: dict[int, tuple[int, float]] = {
    250: (0, 131.0),
    500: (1, 65.5),
    1000: (2, 32.8),
    2000: (3, 16.4),
}

#: chip axes (x fwd, y left, z up) -> body FRD, rows are body axes
ORIENTATIONS: dict[str, tuple[tuple[int, int, int], ...]] = {
    # component side up: FRD = (x, -y, -z)
    "flat_up": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    # component side down, x still forward (rolled 180° about x): FRD = (x, y, z)
    "flat_down": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
}


def temperature_c(raw: int) -> float:
    """Die temperature from TEMP_OUT (RM 4.18: raw/340 + 36.53)."""
    return raw / 340.0 + 36.53


def gyro_rate_hz(dlpf_cfg: int) -> float:
    """The gyro output rate the sample-rate divider divides (RM 4.2: 8 kHz with DLPF off)."""
    return 8000.0 if dlpf_cfg in (0, 7) else 1000.0


def _scaled_rows(m: Sequence[Sequence[int]], scale: float) -> tuple[tuple[float, float, float], ...]:
    """The orientation matrix times an LSB scale: body = rows · raw in one step."""
    return tuple((r[0] * scale, r[1] * scale, r[2] * scale) for r in m)


def resolve_orientation(orientation: str | Sequence[Sequence[int]]) -> tuple[tuple[int, int, int], ...]:
    """A named preset or a 3x3 signed permutation (a proper rotation), checked."""
    if isinstance(orientation, str):
        try:
            return ORIENTATIONS[orientation]
        except KeyError:
            raise ValueError(
                f"MPU6050: unknown orientation {orientation!r}; use one of {sorted(ORIENTATIONS)} "
                "or a 3x3 signed permutation matrix (chip axes -> body FRD)"
            ) from None
    rows = tuple(tuple(int(v) for v in row) for row in orientation)
    ok = len(rows) == 3 and all(len(r) == 3 for r in rows)
    ok = ok and all(v in (-1, 0, 1) for r in rows for v in r)
    ok = ok and all(sum(abs(v) for v in r) == 1 for r in rows)
    ok = ok and all(sum(abs(rows[i][j]) for i in range(3)) == 1 for j in range(3))
    if not ok:
        raise ValueError(f"MPU6050: orientation {orientation!r} is not a 3x3 signed permutation matrix")
    m = rows
    det = (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )
    if det != 1:
        raise ValueError(
            f"MPU6050: orientation {orientation!r} is a reflection (determinant -1); both frames are "
            "right-handed, so the matrix must be a rotation"
        )
    return rows  # type: ignore[return-value]


class CadenceClock:
    """Sample times t_k = t_{k-1} + period: the sensor's cadence, kept on the host clock without its jitter.

    Each FIFO packet is one sensor tick, so consecutive samples are one sensor period apart and
    Python's scheduling jitter must not enter them. What the host clock can tell is an upper
    bound: the packets counted by a FIFO_COUNT read existed when that transfer ended, so with
    ``t_read`` the clock read right after it, ``t_read - t_newest >= 0`` (the packet's age).
    However late the thread runs, jitter only makes this margin larger, never smaller; so the
    *minimum* margin over a window (``window_s``), reached by the read that came soonest after a
    packet, measures the error of our time base (the "minimum delay" filter of clock
    synchronisation). Once per window a critically damped second-order loop (double pole at
    z = 0.5 per window) turns that minimum into a fractional period correction: an integral part
    that tracks the sensor's oscillator drift (PS: ±1 % internal oscillator, less with the gyro
    PLL; clamped to ``max_drift``) and a proportional part that slews the phase error out over the
    next window, so corrections never appear as steps between samples.

    One correction is immediate: a negative margin means a packet already read would lie in the
    future, so the time base is provably late and is stepped back at once (at start-up, or with a
    sensor faster than nominal); the step still counts as error for the drift estimate.
    ``reset(now)`` re-anchors after the FIFO is (re)started.
    """

    PHASE_GAIN = 1.0
    FREQ_GAIN = 0.25

    def __init__(self, rate_hz: float, window_s: float = 1.0, max_drift: float = 0.05) -> None:
        if rate_hz <= 0 or window_s <= 0:
            raise ValueError("CadenceClock: rate_hz and window_s must be positive")
        self.nominal_period_s = 1.0 / rate_hz
        self.window_s = window_s
        self.max_drift = max_drift
        self.drift = 0.0  # fractional period error of the sensor's oscillator (integral part)
        self.slew = 0.0  # fractional period change that removes the last phase error over a window
        self.t_last_s = 0.0
        self._window_start_s: float | None = None
        self._margin_s = math.inf  # min over the window of t_read - t_newest
        self._stepped_s = 0.0  # causality steps taken in the window (phase error as well)
        self._acquiring = True
        #: the time-base error measured in the last completed window (s), for diagnostics
        self.last_error_s = 0.0

    @property
    def period_s(self) -> float:
        return self.nominal_period_s * (1.0 + self.drift + self.slew)

    def reset(self, now: float) -> None:
        """The FIFO has just been (re)started at ``now``: its first packet comes within a period."""
        self.t_last_s = now
        self.slew = 0.0
        # the first window after a (re)start measures the unknown phase of the chip's sample clock
        # (up to one period): a phase error, not oscillator drift, so it does not feed the integral
        self._acquiring = True
        self._start_window(now)

    def _start_window(self, now: float) -> None:
        self._window_start_s = now
        self._margin_s = math.inf
        self._stepped_s = 0.0

    def stamp(self, n: int, t_read: float | None = None) -> list[float]:
        """Times of the next ``n`` packets. With ``t_read`` (the host time right after the FIFO_COUNT read
        that counted them) none is later than ``t_read``: the packets existed by then, so a time base
        that would stamp the newest one after it is provably late and is stepped back first, as
        :meth:`correct` would step it after the read (and accounted the same way); the packets keep the
        sensor's period, or share the time since the newest one already stamped if the step would take
        them back over it (more packets than a period each: a sensor faster than assumed)."""
        p = self.period_s
        prev = self.t_last_s
        if n and t_read is not None and (late := prev + n * p - t_read) > 0.0:
            self._step_back(late)
            start = t_read - n * p
            if start + p <= prev:
                p = (t_read - prev) / n
                start = prev
            times = [start + (k + 1) * p for k in range(n)]
            times[-1] = t_read  # exactly: the sum above may round a hair past the read
        else:
            times = [prev + (k + 1) * p for k in range(n)]
        if n:
            self.t_last_s = times[-1]
        return times

    def _step_back(self, late_s: float) -> None:
        """The time base was ``late_s`` late: the step counts as phase error of the window, and the
        margins seen earlier in it are re-expressed on the stepped time base."""
        self._stepped_s -= late_s
        self._margin_s += late_s

    def correct(self, t_read: float) -> None:
        """Feed the host time right after a FIFO_COUNT read whose packets end at ``t_last_s``."""
        margin = t_read - self.t_last_s
        if margin < 0.0:  # causality: the packet existed by t_read
            self.t_last_s = t_read
            self._step_back(-margin)
            margin = 0.0
        self._margin_s = min(self._margin_s, margin)
        if self._window_start_s is None:
            self._window_start_s = t_read
        w = t_read - self._window_start_s
        if w < self.window_s:
            return
        phase = self._margin_s
        self.last_error_s = phase + self._stepped_s
        clamp = self.max_drift
        if not self._acquiring:
            self.drift = max(-clamp, min(clamp, self.drift + self.FREQ_GAIN * self.last_error_s / w))
        self._acquiring = False
        self.slew = max(-clamp, min(clamp, self.PHASE_GAIN * phase / w))
        self._start_window(t_read)


class MPU6050(BusDevice):
    """MPU-6050 on an I2C bus. The constructor checks the settings and touches no bus (ArduPilot's
    probe + backend shape): :meth:`start` probes (WHO_AM_I), resets, configures and starts the FIFO;
    :meth:`reinitialise` does it again, on a new bus handle if given, keeping every counter.

    ``sample_rate_hz`` must be reachable as gyro_rate/(1+n), n = 0..255 (gyro_rate 1 kHz, or 8 kHz
    with ``dlpf_cfg`` 0). ``read()`` returns the samples taken since the previous call.

    Counters: ``fifo_overflows`` (FIFO resets after an overflow), ``samples_lost`` (estimated from
    elapsed time at an overflow), ``fifo_misaligned`` (resets because the packet stream lost its
    alignment: a count that stays between packets, or a temperature word that jumps), ``reinits``
    (a silent device reset found by :meth:`check_config`), ``bus_errors``, ``samples``.
    """

    def __init__(
        self,
        bus: SMBusLike,
        address: int = 0x68,
        *,
        sample_rate_hz: float = 200.0,
        dlpf_cfg: int = 3,
        accel_range_g: int = 8,
        gyro_range_dps: int = 1000,
        orientation: str | Sequence[Sequence[int]] = "flat_up",
        device_id: str = "imu0",
        bus_name: str | None = None,
        retries: int = 3,
        config_check_interval_s: float = 1.0,
        cadence_window_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (isinstance(dlpf_cfg, int) and 0 <= dlpf_cfg <= 6):
            raise ValueError(f"MPU6050: dlpf_cfg must be 0..6 (7 is reserved, RM 4.3), got {dlpf_cfg!r}")
        if accel_range_g not in ACCEL_RANGES:
            raise ValueError(
                f"MPU6050: accel_range_g={accel_range_g!r}; choose one of {sorted(ACCEL_RANGES)}"
            )
        if gyro_range_dps not in GYRO_RANGES:
            raise ValueError(
                f"MPU6050: gyro_range_dps={gyro_range_dps!r}; choose one of {sorted(GYRO_RANGES)}"
            )
        base_hz = gyro_rate_hz(dlpf_cfg)
        if not sample_rate_hz > 0:
            raise ValueError(f"MPU6050: sample_rate_hz must be positive, got {sample_rate_hz!r}")
        div = round(base_hz / sample_rate_hz) - 1
        if not 0 <= div <= 255 or abs(base_hz / (1 + div) - sample_rate_hz) > 1e-6 * sample_rate_hz:
            near = sorted({base_hz / (1 + n) for n in (max(0, min(255, div)), max(0, min(255, div + 1)))})
            raise ValueError(
                f"MPU6050: sample_rate_hz={sample_rate_hz!r} is not reachable with dlpf_cfg={dlpf_cfg} "
                f"({base_hz:.0f} Hz gyro rate / (1 + n), n = 0..255); nearest: "
                + ", ".join(f"{r:g}" for r in near)
            )
        self.dev = I2CDevice(bus, address, "MPU-6050", bus_name, retries)
        self.sample_rate_hz = base_hz / (1 + div)
        self.dlpf_cfg = dlpf_cfg
        self.accel_range_g = accel_range_g
        self.gyro_range_dps = gyro_range_dps
        self.orientation = resolve_orientation(orientation)
        self.device_id = device_id
        self.config_check_interval_s = config_check_interval_s
        self._clock = clock
        self._sleep = sleep
        afs, accel_lsb_per_g = ACCEL_RANGES[accel_range_g]
        fs, gyro_lsb_per_dps = GYRO_RANGES[gyro_range_dps]
        self._accel_scale = G0_MPS2 / accel_lsb_per_g
        self._gyro_scale = math.radians(1.0) / gyro_lsb_per_dps
        self._accel_rows = _scaled_rows(self.orientation, self._accel_scale)
        self._gyro_rows = _scaled_rows(self.orientation, self._gyro_scale)
        #: register -> value the chip must hold while running (check_config reads them back)
        self.expected_registers: dict[int, int] = {
            REG_PWR_MGMT_1: PWR_CLKSEL_PLL_ZGYRO,
            REG_SMPLRT_DIV: div,
            REG_CONFIG: dlpf_cfg,
            REG_GYRO_CONFIG: fs << 3,
            REG_ACCEL_CONFIG: afs << 3,
            REG_FIFO_EN: FIFO_EN_TEMP_GYRO_ACCEL,
            REG_USER_CTRL: USER_FIFO_EN,
        }
        self.cadence = CadenceClock(self.sample_rate_hz, window_s=cadence_window_s)
        self.fifo_overflows = 0
        self.samples_lost = 0
        self.fifo_misaligned = 0
        self.reinits = 0
        self.samples = 0
        #: WHO_AM_I as read by the last :meth:`start`; 0 until then (reads refuse to run)
        self.who_am_i = 0
        self._next_check_s = math.inf
        self._last_temp: tuple[float, int] | None = None  # (time, raw) of the newest packet read
        self._odd_counts = 0  # consecutive reads whose FIFO count was not a whole number of packets

    # --- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """Probe, reset, configure and start the FIFO (the datasheet sequence). Raises DeviceError."""
        self.who_am_i = 0
        who = self.probe()
        self._initialise()
        self.who_am_i = who

    def reinitialise(self, bus: SMBusLike | None = None) -> None:
        """:meth:`start` again (on ``bus``, a reopened handle, if given): the counters run on."""
        if bus is not None:
            self.rebind(bus)
        self.start()

    # --- set-up ----------------------------------------------------------------------------------
    def probe(self) -> int:
        """Read WHO_AM_I; raise a DeviceError that says what answered and what to check."""
        value = self.dev.read_u8(REG_WHO_AM_I)
        if value in (0x00, 0xFF):
            raise self.dev.error(
                f"WHO_AM_I reads 0x{value:02x}: something acknowledges the address but returns no data "
                "(SDA stuck, missing pull-ups, or a chip in reset); check the wiring and the supply"
            )
        if value != WHO_AM_I_MPU6050:
            other = KNOWN_WHO_AM_I.get(value)
            what = f"an {other}" if other else "an unknown device"
            raise self.dev.error(
                f"WHO_AM_I reads 0x{value:02x}, expected 0x68: {what} answers at this address. "
                "Check the part number, that no other chip shares the address, and the wiring"
            )
        return value

    def _initialise(self) -> None:
        """Reset and configure, as ArduPilot/Linux do, with the datasheet delays (reference §1)."""
        d = self.dev
        for _attempt in range(5):
            d.write_u8(REG_USER_CTRL, 0)  # I2C master and FIFO off before the reset
            self._sleep(I2C_MST_OFF_WAIT_S)
            d.write_u8(REG_PWR_MGMT_1, PWR_DEVICE_RESET)
            self._sleep(RESET_WAIT_S)
            # DEVICE_RESET self-clears when done (RM 4.28); SLEEP is set after it
            d.write_u8(REG_PWR_MGMT_1, PWR_CLKSEL_PLL_ZGYRO)  # wakes it and selects the PLL
            self._sleep(CLOCK_WAIT_S)
            if d.read_u8(REG_PWR_MGMT_1) == PWR_CLKSEL_PLL_ZGYRO:
                break
        else:
            raise d.error("does not leave sleep / select the gyro PLL after 5 resets (PWR_MGMT_1 read-back)")
        exp = self.expected_registers
        for reg in (REG_SMPLRT_DIV, REG_CONFIG, REG_GYRO_CONFIG, REG_ACCEL_CONFIG):
            d.write_u8(reg, exp[reg])
        d.write_u8(REG_INT_PIN_CFG, 0)
        d.write_u8(REG_INT_ENABLE, INT_FIFO_OFLOW | INT_DATA_RDY)
        self._sleep(SENSOR_STARTUP_S)
        self._restart_fifo()
        self._next_check_s = self._clock() + self.config_check_interval_s

    def _restart_fifo(self) -> None:
        """FIFO off, reset (acts only while disabled, RM 4.29), on; then re-anchor the sample times."""
        d = self.dev
        d.write_u8(REG_FIFO_EN, 0)
        d.write_u8(REG_USER_CTRL, USER_FIFO_RESET)
        d.write_u8(REG_USER_CTRL, USER_FIFO_EN)
        d.read_u8(REG_INT_STATUS)  # clear a stale FIFO_OFLOW
        d.write_u8(REG_FIFO_EN, FIFO_EN_TEMP_GYRO_ACCEL)
        self.cadence.reset(self._clock())
        self._last_temp = None
        self._odd_counts = 0

    def flush(self) -> None:
        """Empty the FIFO and re-anchor the sample times: call it right before the reading loop begins.

        :meth:`start` already starts the FIFO, but at 200 Hz it holds only 365 ms of packets; when
        more set-up follows (other sensors, the GPS, the estimator) the first read would find it
        overflowed. Nothing is counted as lost here: no one was waiting for those samples.
        """
        self._restart_fifo()

    def check_config(self) -> bool:
        """Read back the configuration; re-initialise a chip that has reset itself. True if it was intact."""
        bad = {
            reg: val
            for reg, exp in self.expected_registers.items()
            if (val := self.dev.read_u8(reg)) != exp
        }
        self._next_check_s = self._clock() + self.config_check_interval_s
        if not bad:
            return True
        self.reinits += 1
        # every sample from the last one delivered to the FIFO restart is gone (a reset chip sleeps
        # with its FIFO off, and the start-up takes its datasheet time)
        t_last, period = self.cadence.t_last_s, self.cadence.period_s
        self._initialise()
        self.samples_lost += max(0, round((self.cadence.t_last_s - t_last) / period))
        return False

    # --- data ------------------------------------------------------------------------------------
    def _to_sample(self, t_s: float, raw: tuple[int, ...]) -> ImuSample:
        ax, ay, az, temp, gx, gy, gz = raw
        # the accelerometer reads +1 g up at rest: the reaction to gravity, i.e. specific force. The
        # orientation rows with the LSB scale folded in (_scaled_rows), written out: 200 times a second
        (a0, a1, a2), (a3, a4, a5), (a6, a7, a8) = self._accel_rows
        (g0, g1, g2), (g3, g4, g5), (g6, g7, g8) = self._gyro_rows
        return ImuSample(
            t_s,
            a0 * ax + a1 * ay + a2 * az,
            a3 * ax + a4 * ay + a5 * az,
            a6 * ax + a7 * ay + a8 * az,
            g0 * gx + g1 * gy + g2 * gz,
            g3 * gx + g4 * gy + g5 * gz,
            g6 * gx + g7 * gy + g8 * gz,
            temperature_c(temp),
            self.device_id,
        )

    def _overflow(self, now: float) -> None:
        # lost = every sample since the last one delivered (the FIFO content is dropped as well: after
        # an overflow 1024 mod 14 != 0 leaves it misaligned, so it is reset, not resynchronised)
        missed = round((now - self.cadence.t_last_s) / self.cadence.period_s)
        self.samples_lost += max(1, missed)
        self.fifo_overflows += 1
        self._restart_fifo()

    def read(self) -> list[ImuSample]:
        """All samples the FIFO holds, oldest first, in SI units and body FRD. Never blocks on the sensor."""
        if not self.who_am_i:
            raise self.dev.error("read before start(): the chip is not configured")
        now = self._clock()
        if now >= self._next_check_s and not self.check_config():
            return []
        status = self.dev.read_u8(REG_INT_STATUS)
        count = be_u16(self.dev.read_block(REG_FIFO_COUNTH, 2))  # COUNTH read latches both (RM 4.30)
        # the packets counted existed when that short transfer ended: the clock right after it is the
        # tight bound CadenceClock needs (not the time after the long data transfer)
        t_count = self._clock()
        if status & INT_FIFO_OFLOW or count >= FIFO_SIZE_B - PACKET_B:
            self._overflow(now)
            return []
        if count % PACKET_B:
            # the chip writes a packet in microseconds, so a count between packets is either a read
            # that hit the write (wait for the next read) or, seen twice running, a shifted stream
            self._odd_counts += 1
            if self._odd_counts >= 2:
                self.fifo_misaligned += 1
                self.samples_lost += -(-count // PACKET_B)  # the content is discarded with the reset
                self._restart_fifo()
            return []
        self._odd_counts = 0
        n = count // PACKET_B
        if n == 0:
            return []
        data = self.dev.read_block(REG_FIFO_R_W, n * PACKET_B)
        raws = [_PACKET.unpack_from(data, k * PACKET_B) for k in range(n)]
        if not self._aligned(raws, t_count):
            self.fifo_misaligned += 1
            self.samples_lost += n
            self._restart_fifo()
            return []
        self._last_temp = (t_count, raws[-1][3])
        times = self.cadence.stamp(n, t_count)  # none after t_count: those packets existed by then
        self.cadence.correct(t_count)
        self.samples += n
        return [self._to_sample(t, raw) for t, raw in zip(times, raws)]

    def _aligned(self, raws: Sequence[tuple[int, ...]], now: float) -> bool:
        """ArduPilot's alignment test: the temperature word of consecutive packets barely changes.

        A byte-shifted stream puts accelerometer or gyro bytes into the temperature slot; 400 LSB
        (1.2 °C) between two samples is far more than a die changes in one sample period. The last
        packet of the previous read takes part (if it is recent), so that a stream read one packet
        at a time is checked as well.
        """
        temps = [r[3] for r in raws]
        if self._last_temp is not None and now - self._last_temp[0] < 1.0:
            temps.insert(0, self._last_temp[1])
        return all(abs(b - a) < 400 for a, b in itertools.pairwise(temps))


__all__ = ["MPU6050", "CadenceClock", "DeviceError", "resolve_orientation", "temperature_c"]
