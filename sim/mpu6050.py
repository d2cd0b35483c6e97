"""A register-level MPU-6050 behind the simulated I2C bus (RM-MPU-6000A rev 4.2; drivers.md 1, 4).

Constructor (the contract other packages build against)::

    SimMPU6050(world, clock, *, address=0x68, rng, errors=ImuErrors(), faults=MpuFaults(),
               die_temp_c=35.0, ahead_samples=AHEAD_SAMPLES, motors=None)
    bus.attach(mpu.address, mpu)

``world`` is anything with ``imu_truth(t_s_array) -> (specific_force_frd (n,3), rate_frd (n,3))``
(a :class:`sim.world.TruthWorld`). ``motors(t_array) -> bool array`` says when the motors run (their
vibration, ``errors.vibration_mps2``, is added then; always, when not given). The chip is mounted
flat, component side up, x forward: chip axes are (x, -y, -z) of body FRD, so a level vehicle at
rest reads +1 g on chip z.

What is modelled:
- Register file with reset values (all 0x00 except PWR_MGMT_1 = 0x40, WHO_AM_I = 0x68 at either
  address). The first byte of a write sets the register pointer; reads and writes auto-increment,
  except at FIFO_R_W (0x74) where a burst keeps popping the FIFO.
- PWR_MGMT_1: DEVICE_RESET restores every register and self-clears; SLEEP (the reset state) or
  CLKSEL = 7 stops sampling and freezes the output registers.
- Sample clock: gyro rate 8 kHz if DLPF_CFG is 0 or 7, else 1 kHz, divided by 1 + SMPLRT_DIV; the
  accelerometer is sampled at 1 kHz (repeated above it). The DLPF is modelled as its group delay
  (RM 4.3 table): the output at t is the truth at t - delay. Writing SMPLRT_DIV, CONFIG or
  waking the chip restarts the sample clock at the time of the write.
- Outputs quantised at the ACCEL_CONFIG / GYRO_CONFIG full scale, rounded, saturated to int16
  (never wrapped); temperature raw = (T - 36.53) * 340 (RM 4.18).
- INT_STATUS: DATA_RDY_INT on each new sample, FIFO_OFLOW_INT on overflow; cleared when read,
  or by any read when INT_PIN_CFG.INT_RD_CLEAR is set.
- FIFO (1024 B): while USER_CTRL.FIFO_EN, each sample appends the fields enabled in FIFO_EN in
  register order (accel xyz, temp, gyro xyz); beyond 1024 B the oldest bytes are dropped (packets
  misalign, since 1024 is not a multiple of 12 or 14); reading FIFO_COUNTH latches the count that
  FIFO_COUNTL then returns; an empty FIFO returns the last byte read. USER_CTRL.FIFO_RESET empties
  it only if the same write leaves USER_CTRL.FIFO_EN clear (RM 4.29), and self-clears.
  SIG_COND_RESET clears the output registers.
- The chip is computed lazily: each bus transaction first produces every sample whose instant
  has passed on the clock (a long stall only computes the samples that can still be in the FIFO).

Not modelled: self-test, cycle mode, the auxiliary I2C master, DLPF amplitude response.

``injected`` counts faults (keys in :class:`sim.faults.MpuFaults`) as the chip produced them: a
spike in a sample that a FIFO overflow later pushes out was injected but can never be detected, so
compare spikes only where the reader lost no samples. ``stats`` counts events
(``samples``, ``fifo_overflow``, ``fifo_reset``, ``fifo_reset_ignored``, ``device_reset``,
``write_ignored``).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import numpy as np

from hilnav.atmosphere import G0_MPS2
from sim.clock import Clock
from sim.errmodels import ImuErrorModel, ImuErrors
from sim.faults import MpuFaults, new_counter, periodic_events
from sim.world import ImuTruthSource

# register addresses (RM section 3)
SMPLRT_DIV = 0x19
CONFIG = 0x1A
GYRO_CONFIG = 0x1B
ACCEL_CONFIG = 0x1C
FIFO_EN = 0x23
INT_PIN_CFG = 0x37
INT_ENABLE = 0x38
INT_STATUS = 0x3A
ACCEL_XOUT_H = 0x3B
GYRO_ZOUT_L = 0x48
SIGNAL_PATH_RESET = 0x68
USER_CTRL = 0x6A
PWR_MGMT_1 = 0x6B
FIFO_COUNTH = 0x72
FIFO_COUNTL = 0x73
FIFO_R_W = 0x74
WHO_AM_I = 0x75

WHO_AM_I_VALUE = 0x68
FIFO_SIZE_B = 1024
#: sample instants the model computes per call when the reader keeps up (1 s at 200 Hz: the model's
#: cost is mostly per call, and what is ahead is dropped only by a register write or a reset)
AHEAD_SAMPLES = 200

# bits
INT_DATA_RDY = 0x01
INT_FIFO_OFLOW = 0x10
INT_RD_CLEAR = 0x10
UC_FIFO_EN = 0x40
UC_FIFO_RESET = 0x04
UC_I2C_MST_RESET = 0x02
UC_SIG_COND_RESET = 0x01
PWR_DEVICE_RESET = 0x80
PWR_SLEEP = 0x40

ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)  # RM 4.17
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)  # RM 4.19
# DLPF_CFG -> delay in seconds (RM 4.3): accelerometer, gyroscope
ACCEL_DELAY_S = (0.0, 2.0e-3, 3.0e-3, 4.9e-3, 8.5e-3, 13.8e-3, 19.0e-3, 0.0)
GYRO_DELAY_S = (0.98e-3, 1.9e-3, 2.8e-3, 4.8e-3, 8.3e-3, 13.4e-3, 18.6e-3, 0.98e-3)

_READ_ONLY = {INT_STATUS, FIFO_COUNTH, FIFO_COUNTL, WHO_AM_I, *range(ACCEL_XOUT_H, 0x61)}
# FIFO_EN bit for each of the 7 output words, in register order (accel x y z, temp, gyro x y z)
_FIFO_BITS = (0x08, 0x08, 0x08, 0x80, 0x40, 0x20, 0x10)
# per FIFO_EN value: which words a packet carries and its size (asked at every register access)
_PACKET_MASK = tuple(tuple(bool(en & b) for b in _FIFO_BITS) for en in range(256))
_PACKET_BYTES = tuple(2 * sum(m) for m in _PACKET_MASK)
_CHIP_FROM_FRD = np.array([1.0, -1.0, -1.0])


class _Ahead:
    """Sample instants computed ahead: raw words (n, 7), which carry a spike, and the same serialised as
    the output registers (14 bytes each) and as FIFO packets for ``mask`` (the FIFO_EN selection)."""

    __slots__ = ("n", "packet_bytes", "packets", "raw", "spiked", "spikes_before", "words")

    def __init__(self, raw: np.ndarray, spiked: np.ndarray, mask: list[bool]) -> None:
        self.raw, self.spiked, self.n = raw, spiked, len(raw)
        big_endian = raw.astype(">i2")  # RM 4.17-4.19: high byte first
        self.words = big_endian.tobytes()
        self.packets = big_endian[:, np.array(mask, dtype=bool)].tobytes()
        self.packet_bytes = 2 * sum(mask)
        self.spikes_before = [0, *np.cumsum(spiked).tolist()]


class Fifo:
    """The 1024-byte FIFO and its count registers (RM 4.29; RM p.43-44), an object the chip holds: bytes
    appended past the end push the oldest out, reading FIFO_COUNTH latches the count that FIFO_COUNTL then
    returns, and a read of an emptied FIFO repeats the last byte read. What goes in (FIFO_EN) and the
    overflow flag are the chip's."""

    __slots__ = ("_buf", "_count_latch", "_last_byte")

    def __init__(self) -> None:
        self._buf = bytearray()
        self._last_byte = 0
        self._count_latch: int | None = None

    def __len__(self) -> int:
        return len(self._buf)

    def append(self, data: bytes) -> bool:
        """Queue ``data``; True when the FIFO overflowed ("the oldest data will be lost", RM p.44)."""
        self._buf += data
        if len(self._buf) <= FIFO_SIZE_B:
            return False
        del self._buf[: len(self._buf) - FIFO_SIZE_B]
        return True

    def pop(self, n: int) -> bytearray:
        """A burst read of FIFO_R_W: the oldest ``n`` bytes, padded with the last byte read (RM p.44)."""
        take = min(n, len(self._buf))
        out = self._buf[:take]
        del self._buf[:take]
        if take:
            self._last_byte = out[-1]
        if take < n:
            out += bytes([self._last_byte]) * (n - take)
        return out

    def count_high(self) -> int:
        """FIFO_COUNTH: latches the count for FIFO_COUNTL (RM p.43: reading COUNTH latches both bytes)."""
        self._count_latch = len(self._buf)
        return self._count_latch >> 8

    def count_low(self) -> int:
        """FIFO_COUNTL: the latched count's low byte (the live count without a latch); frees the latch."""
        count = self._count_latch if self._count_latch is not None else len(self._buf)
        self._count_latch = None
        return count & 0xFF

    def reset(self) -> None:
        """USER_CTRL.FIFO_RESET or a device reset: empty, and no count latched (the last byte read stays)."""
        self._buf.clear()
        self._count_latch = None

    def drop_all(self) -> None:
        """Every byte pushed out by samples the model did not compute (a latched count stays latched)."""
        self._buf.clear()


def reset_registers() -> bytearray:
    regs = bytearray(128)
    regs[PWR_MGMT_1] = PWR_SLEEP
    regs[WHO_AM_I] = WHO_AM_I_VALUE
    return regs


class SimMPU6050:
    """The MPU-6050 as an I2C slave: ``write(bytes)`` / ``read(n)`` per transaction."""

    def __init__(
        self,
        world: ImuTruthSource,
        clock: Clock,
        *,
        address: int = 0x68,
        rng: np.random.Generator,
        errors: ImuErrors | None = None,
        faults: MpuFaults | None = None,
        die_temp_c: float = 35.0,
        ahead_samples: int = AHEAD_SAMPLES,
        motors: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if address not in (0x68, 0x69):
            raise ValueError(f"an MPU-6050 answers at 0x68 (AD0 low) or 0x69 (AD0 high), not {address:#04x}")
        if not hasattr(world, "imu_truth"):
            raise TypeError("SimMPU6050 needs a truth source with imu_truth(t_s) (e.g. sim.world.TruthWorld)")
        if not 1 <= ahead_samples <= 10 * AHEAD_SAMPLES:
            raise ValueError(f"ahead_samples must be within 1..{10 * AHEAD_SAMPLES}, got {ahead_samples}")
        self.world = world
        self.clock = clock
        self.address = address
        # a live truth (sim.livetruth) knows nothing of the future: 1, each sample computed when it is due
        self.ahead_samples = ahead_samples
        # which sample instants the motors run at (their vibration, errors.vibration_mps2): always when
        # not given; drawn from a generator of its own, so the other errors keep their draws
        self.motors = motors
        self._vib_rng = rng.spawn(1)[0] if (errors or ImuErrors()).vibration_mps2 > 0.0 else rng
        self.rng = rng
        self.errors = errors or ImuErrors()
        self.faults = faults or MpuFaults()
        self.die_temp_c = float(die_temp_c)
        self.error_model = ImuErrorModel(self.errors, rng)
        self.injected: Counter[str] = new_counter()
        self.stats: Counter[str] = new_counter()
        self.regs = reset_registers()
        self.fifo = Fifo()
        self._ptr = 0
        self._next_sample_t: float | None = None  # None while the sample clock is stopped
        self._t_updated = clock.now()
        self._pending_resets = sorted(self.faults.silent_reset_at_s)
        self._event_faults = bool(self._pending_resets or self.faults.silent_reset_every_s > 0.0
                                  or self.faults.fifo_flood_every_s > 0.0)
        self.last_sample_t_s = math.nan
        self._ahead: _Ahead | None = None  # the instants from _next_sample_t on, computed ahead
        self._ahead_i = 0
        self.last_raw = np.zeros(7, dtype=np.int16)  # accel xyz, temp, gyro xyz as in the registers

    # --- the I2C slave side: one write(bytes) / read(n) per transaction -------------------------
    def write(self, data: bytes) -> None:
        self._update()
        self._write_bytes(data)

    def read(self, n: int) -> bytes:
        self._update()
        return self._read_bytes(n)

    def write_read(self, data: bytes, n: int) -> bytes:
        """A combined transaction (register pointer, repeated start, read): the chip is brought up to the
        clock once, before it, as :meth:`write` then :meth:`read` would at one instant."""
        self._update()
        self._write_bytes(data)
        return self._read_bytes(n)

    def _write_bytes(self, data: bytes) -> None:
        if not data:
            return
        self._ptr = data[0] & 0x7F
        for v in data[1:]:
            self._write_reg(self._ptr, v)
            if self._ptr != FIFO_R_W:
                self._ptr = (self._ptr + 1) & 0x7F

    def _read_bytes(self, n: int) -> bytes:
        if self._ptr == FIFO_R_W:
            out = self.fifo.pop(n)  # the address does not advance (drivers.md §1)
        else:
            out = bytearray()
            for _ in range(n):
                out.append(self._read_reg(self._ptr))
                if self._ptr != FIFO_R_W:
                    self._ptr = (self._ptr + 1) & 0x7F
        if self.regs[INT_PIN_CFG] & INT_RD_CLEAR:
            self.regs[INT_STATUS] = 0
        return bytes(out)

    def _read_reg(self, r: int) -> int:
        if r == INT_STATUS:
            v = self.regs[INT_STATUS]
            self.regs[INT_STATUS] = 0
            return v
        if r == FIFO_COUNTH:
            return self.fifo.count_high()
        if r == FIFO_COUNTL:
            return self.fifo.count_low()
        if r == FIFO_R_W:  # a burst that started below 0x74 and ran into it
            return self.fifo.pop(1)[0]
        return self.regs[r]

    def _write_reg(self, r: int, v: int) -> None:
        if r in _READ_ONLY or r == FIFO_R_W:
            self.stats["write_ignored"] += 1
            return
        self._ahead = None  # rate, filter, ranges, FIFO contents, power: the samples ahead may be stale
        now = self.clock.now()
        if r == PWR_MGMT_1:
            if v & PWR_DEVICE_RESET:
                self._device_reset()
                return
            was_running = self.running
            self.regs[r] = v
            if self.running and not was_running:
                self._restart_sample_clock(now)
            elif not self.running:
                self._next_sample_t = None
            return
        if r == USER_CTRL:
            if v & UC_FIFO_RESET:
                if v & UC_FIFO_EN:
                    self.stats["fifo_reset_ignored"] += 1  # RM 4.29: only acts while FIFO_EN = 0
                else:
                    self.fifo.reset()
                    self.stats["fifo_reset"] += 1
            if v & UC_SIG_COND_RESET:
                self.regs[ACCEL_XOUT_H : GYRO_ZOUT_L + 1] = bytes(GYRO_ZOUT_L + 1 - ACCEL_XOUT_H)
            self.regs[r] = v & ~(UC_FIFO_RESET | UC_I2C_MST_RESET | UC_SIG_COND_RESET)
            return
        if r == SIGNAL_PATH_RESET:
            self.regs[r] = 0  # self-clearing; the output registers are kept (RM 4.26)
            return
        self.regs[r] = v
        if r in (SMPLRT_DIV, CONFIG) and self.running:
            self._restart_sample_clock(now)

    # --- derived configuration --------------------------------------------------------------------
    @property
    def running(self) -> bool:
        pwr = self.regs[PWR_MGMT_1]
        return not (pwr & PWR_SLEEP) and (pwr & 0x07) != 7

    @property
    def dlpf_cfg(self) -> int:
        return self.regs[CONFIG] & 0x07

    @property
    def sample_rate_hz(self) -> float:
        gyro_rate = 8000.0 if self.dlpf_cfg in (0, 7) else 1000.0
        return gyro_rate / (1 + self.regs[SMPLRT_DIV])

    @property
    def accel_lsb_per_g(self) -> float:
        return ACCEL_LSB_PER_G[(self.regs[ACCEL_CONFIG] >> 3) & 3]

    @property
    def gyro_lsb_per_dps(self) -> float:
        return GYRO_LSB_PER_DPS[(self.regs[GYRO_CONFIG] >> 3) & 3]

    @property
    def fifo_packet_mask(self) -> list[bool]:
        return list(_PACKET_MASK[self.regs[FIFO_EN]])

    @property
    def fifo_packet_bytes(self) -> int:
        return _PACKET_BYTES[self.regs[FIFO_EN]]

    @property
    def fifo_enabled(self) -> bool:
        return bool(self.regs[USER_CTRL] & UC_FIFO_EN) and self.fifo_packet_bytes > 0

    # --- time -----------------------------------------------------------------------------------
    def _restart_sample_clock(self, t: float) -> None:  # from _write_reg, which drops the samples ahead
        self._next_sample_t = t + 1.0 / self.sample_rate_hz if self.running else None

    def _update(self) -> None:
        """Bring the chip up to the clock: faults due, then every sample instant that has passed."""
        now = self.clock.now()
        t0 = self._t_updated
        if not self._event_faults:  # the common case: no fault events to interleave
            self._produce_until(now)
            self._t_updated = now
            return
        events: list[tuple[float, str]] = []
        while self._pending_resets and self._pending_resets[0] <= now:
            t_ev = self._pending_resets.pop(0)
            if t_ev > t0:
                events.append((t_ev, "silent_reset"))
        for every, kind in ((self.faults.silent_reset_every_s, "silent_reset"),
                            (self.faults.fifo_flood_every_s, "fifo_flood")):
            n = periodic_events(t0, now, every)
            first = math.floor(t0 / every) + 1 if n else 0
            events.extend(((first + i) * every, kind) for i in range(n))
        for t_ev, kind in sorted(events):
            self._produce_until(t_ev)
            if kind == "silent_reset":
                self._device_reset()
                self.injected["silent_reset"] += 1
            elif self._flood_fifo():
                self.injected["fifo_flood"] += 1
        self._produce_until(now)
        self._t_updated = now

    def _produce_until(self, t: float) -> None:
        if self._next_sample_t is None or t < self._next_sample_t:
            return
        period = 1.0 / self.sample_rate_hz
        n = math.floor((t - self._next_sample_t) / period + 1e-9) + 1
        # only the samples that can still be in the FIFO (or, without it, the newest) are computed
        keep = min(n, FIFO_SIZE_B // self.fifo_packet_bytes + 2) if self.fifo_enabled else 1
        first = n - keep
        if first:
            # the reader is so late that older samples are pushed out anyway: compute the survivors only
            self._ahead = None
            t_k = self._next_sample_t + period * np.arange(first, n)
            raw, spiked = self._sample(t_k, period * (1 + first))
            self._output(_Ahead(raw, spiked, self.fifo_packet_mask), 0, keep, clear_fifo=True)
        else:
            ahead = self._ahead
            if ahead is None or self._ahead_i + n > ahead.n:
                ahead = self._compute_ahead(n, period)
            self._output(ahead, self._ahead_i, n, clear_fifo=False)
            self._ahead_i += n
        self.last_sample_t_s = self._next_sample_t + period * (n - 1)
        self._next_sample_t += n * period
        self.stats["samples"] += n

    def _compute_ahead(self, n: int, period: float) -> _Ahead:
        """The sensor model for the next :data:`AHEAD_SAMPLES` (at least ``n``) sample instants from
        ``_next_sample_t`` in one vectorised call, serialised as the chip would output them. Its cost is
        mostly per call, so the samples are computed ahead and released as their instants pass. The
        chip's state changes only through a register write or a reset, and both drop what is ahead."""
        assert self._next_sample_t is not None  # only called while the chip samples
        old, i = self._ahead, self._ahead_i
        have = old.raw[i:] if old is not None else np.empty((0, 7), dtype=np.int16)
        have_spiked = old.spiked[i:] if old is not None else np.empty(0, dtype=bool)
        m = max(n - len(have), self.ahead_samples)
        t_k = self._next_sample_t + period * np.arange(len(have), len(have) + m)
        raw, spiked = self._sample(t_k, period)
        self._ahead = _Ahead(np.concatenate([have, raw]), np.concatenate([have_spiked, spiked]),
                             self.fifo_packet_mask)
        self._ahead_i = 0
        return self._ahead

    def _output(self, ahead: _Ahead, i: int, n: int, *, clear_fifo: bool) -> None:
        """Samples ``i .. i+n-1`` of ``ahead`` reach the output registers and the FIFO."""
        j = i + n
        self.injected["spike"] += ahead.spikes_before[j] - ahead.spikes_before[i]  # counted when output
        self.last_raw = ahead.raw[j - 1]
        self.regs[ACCEL_XOUT_H : GYRO_ZOUT_L + 1] = ahead.words[(j - 1) * 14 : j * 14]
        self.regs[INT_STATUS] |= INT_DATA_RDY
        if self.fifo_enabled:
            if clear_fifo:
                # everything older was pushed out by the samples not computed; the append below
                # (keep * packet > 1024 B) overflows and flags it once
                self.fifo.drop_all()
            size = ahead.packet_bytes
            self._fifo_append(ahead.packets[i * size : j * size])

    def _sample(self, t_k: np.ndarray, dt_first: float) -> tuple[np.ndarray, np.ndarray]:
        """Raw register words (n, 7) for the sample instants t_k, and which of them carry a spike."""
        cfg = self.dlpf_cfg
        t_acc = t_k - ACCEL_DELAY_S[cfg]
        if cfg in (0, 7):  # gyro at 8 kHz, accelerometer held at its 1 kHz samples
            t_acc = np.floor(t_acc * 1000.0) / 1000.0
        n = len(t_k)
        # one vectorised call for both delays: the truth model's cost is mostly per call
        f_frd, w_frd = self.world.imu_truth(np.concatenate([t_acc, t_k - GYRO_DELAY_S[cfg]]))
        f_chip = np.asarray(f_frd)[:n] * _CHIP_FROM_FRD
        w_chip = np.asarray(w_frd)[n:] * _CHIP_FROM_FRD
        period = 1.0 / self.sample_rate_hz
        if dt_first == period:
            a_meas, g_meas = self.error_model.apply(f_chip, w_chip, period)
        else:
            # the first computed sample stands for several skipped ones: let the bias walk over them
            a_first, g_first = self.error_model.apply(f_chip[:1], w_chip[:1], dt_first)
            a_rest, g_rest = self.error_model.apply(f_chip[1:], w_chip[1:], period)
            a_meas, g_meas = np.vstack([a_first, a_rest]), np.vstack([g_first, g_rest])
        vib = self.errors.vibration_mps2
        if vib > 0.0:
            on = np.ones(n, dtype=bool) if self.motors is None else np.asarray(self.motors(t_k), dtype=bool)
            if on.any():
                a_meas = np.array(a_meas, dtype=float)
                a_meas[on] += self._vib_rng.normal(0.0, vib, (int(on.sum()), 3))
        words = np.empty((n, 7))
        words[:, 0:3] = a_meas / G0_MPS2 * self.accel_lsb_per_g
        words[:, 3] = (self.die_temp_c - 36.53) * 340.0
        words[:, 4:7] = np.degrees(g_meas) * self.gyro_lsb_per_dps
        raw = np.clip(np.rint(words), -32768, 32767)
        hit = np.zeros(n, dtype=bool)
        if self.faults.spike_rate > 0.0:
            hit = self.rng.random(n) < self.faults.spike_rate
            for i in np.flatnonzero(hit):
                axis = int(self.rng.choice([0, 1, 2, 4, 5, 6]))
                raw[i, axis] = 32767 if self.rng.random() < 0.5 else -32768
        return raw.astype(np.int16), hit

    # --- FIFO -----------------------------------------------------------------------------------
    def _fifo_append(self, data: bytes) -> None:
        if self.fifo.append(data):
            self.regs[INT_STATUS] |= INT_FIFO_OFLOW
            self.stats["fifo_overflow"] += 1

    def _flood_fifo(self) -> bool:
        """Fill the FIFO past its end with copies of the newest packet, as a stalled reader would."""
        if not (self.fifo_enabled and self.running):
            return False
        packet = self.last_raw[np.array(self.fifo_packet_mask)].astype(">i2").tobytes()
        copies = (FIFO_SIZE_B - len(self.fifo)) // len(packet) + 2
        self._fifo_append(packet * copies)
        return True

    # --- resets ---------------------------------------------------------------------------------
    def _device_reset(self) -> None:
        self._ahead = None
        self.regs = reset_registers()
        self.fifo.reset()
        self._next_sample_t = None
        self._ptr = 0
        self.stats["device_reset"] += 1

    def __repr__(self) -> str:
        return f"SimMPU6050({self.address:#04x}, running={self.running}, fifo={len(self.fifo)} B)"
