"""sim.mpu6050 against its own physics and the register semantics of RM-MPU-6000A rev 4.2."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from smbus2 import i2c_msg

from sim.clock import VirtualClock
from sim.errmodels import ImuErrors
from sim.faults import MpuFaults
from sim.i2c import SimBus
from sim.mpu6050 import ACCEL_DELAY_S, FIFO_SIZE_B, GYRO_DELAY_S, Fifo, SimMPU6050
from sim.world import Profile, TruthWorld

ADDR = 0x68
NO_ERRORS = ImuErrors(**{k: 0.0 for k in ImuErrors.__dataclass_fields__})
LEVEL_STATIC = Profile(vertical_pulses=(), speed_pulses=(), turn_pulses=(), pitch_ref_speed_mps=0.0,
                       tilt_std_deg=0.0, random_heading=False)


class ConstantSource:
    """A truth source with a fixed specific force and rate (FRD), for saturation tests."""

    def __init__(self, f_frd: tuple[float, float, float], w_frd: tuple[float, float, float]) -> None:
        self.f = np.array(f_frd)
        self.w = np.array(w_frd)

    def imu_truth(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = np.atleast_1d(t_s).shape[0]
        return np.tile(self.f, (n, 1)), np.tile(self.w, (n, 1))


def setup(world: object = None, errors: ImuErrors = NO_ERRORS, faults: MpuFaults | None = None,
          address: int = ADDR, t0: float = 0.0):  # type: ignore[no-untyped-def]
    clock = VirtualClock(t0)
    bus = SimBus(clock)
    mpu = SimMPU6050(world if world is not None else TruthWorld(LEVEL_STATIC), clock, address=address,
                     rng=np.random.default_rng(3), errors=errors, faults=faults)
    bus.attach(address, mpu)
    return bus, mpu, clock


def start(bus: SimBus, *, div: int = 0, dlpf: int = 1, afs: int = 0, fs: int = 0, fifo_en: int = 0) -> None:
    """The bring-up sequence of drivers.md section 1 (PLL clock, rate, ranges, FIFO)."""
    bus.write_byte_data(ADDR, 0x6B, 0x80)
    bus.write_byte_data(ADDR, 0x6B, 0x03)
    bus.write_i2c_block_data(ADDR, 0x19, [div, dlpf, fs << 3, afs << 3])  # auto-increment 0x19..0x1C
    if fifo_en:
        bus.write_byte_data(ADDR, 0x23, fifo_en)
        bus.write_byte_data(ADDR, 0x6A, 0x04)  # FIFO_RESET with FIFO_EN clear
        bus.write_byte_data(ADDR, 0x6A, 0x40)


def snapshot(bus: SimBus) -> tuple[int, ...]:
    return struct.unpack(">7h", bytes(bus.read_i2c_block_data(ADDR, 0x3B, 14)))


def fifo_count(bus: SimBus) -> int:
    hi, lo = bus.read_i2c_block_data(ADDR, 0x72, 2)
    return (hi << 8) | lo


def read_fifo(bus: SimBus, n: int) -> bytes:
    rd = i2c_msg.read(ADDR, n)
    bus.i2c_rdwr(i2c_msg.write(ADDR, [0x74]), rd)
    return bytes(rd)


@pytest.mark.parametrize("address", [0x68, 0x69])
def test_reset_values(address: int) -> None:
    bus, _, _ = setup(address=address)
    regs = [bus.read_byte_data(address, r) for r in range(0x76)]
    expected = [0] * 0x76
    expected[0x6B] = 0x40  # SLEEP
    expected[0x75] = 0x68  # WHO_AM_I does not show AD0
    assert regs == expected


def test_asleep_after_reset_then_samples_once_woken() -> None:
    bus, _, clock = setup()
    bus.write_byte_data(ADDR, 0x23, 0x78)
    bus.write_byte_data(ADDR, 0x6A, 0x40)
    clock.advance(0.5)
    assert snapshot(bus) == (0,) * 7 and fifo_count(bus) == 0  # asleep: nothing happens
    bus.write_byte_data(ADDR, 0x1A, 0x01)  # DLPF 1: 1 kHz
    bus.write_byte_data(ADDR, 0x6B, 0x01)
    clock.advance(0.0105)
    assert fifo_count(bus) == 10 * 12
    frozen = snapshot(bus)
    assert frozen[2] > 16000  # chip z up reads +1 g
    bus.write_byte_data(ADDR, 0x6B, 0x41)  # back to sleep
    clock.advance(1.0)
    assert snapshot(bus) == frozen and fifo_count(bus) == 120


def test_device_reset_restores_defaults_and_self_clears() -> None:
    bus, mpu, clock = setup()
    start(bus, div=9, dlpf=3, afs=2, fs=3, fifo_en=0xF8)
    clock.advance(0.1)
    assert fifo_count(bus) > 0
    bus.write_byte_data(ADDR, 0x6B, 0x80)
    assert bus.read_byte_data(ADDR, 0x6B) == 0x40
    assert [bus.read_byte_data(ADDR, r) for r in (0x19, 0x1A, 0x1B, 0x1C, 0x23, 0x6A)] == [0] * 6
    assert fifo_count(bus) == 0 and mpu.stats["device_reset"] == 2


@pytest.mark.parametrize(("div", "dlpf", "rate_hz"), [(0, 1, 1000.0), (9, 3, 100.0), (4, 6, 200.0),
                                                      (7, 0, 1000.0), (0, 0, 8000.0)])
def test_sample_rate_divider_and_dlpf(div: int, dlpf: int, rate_hz: float) -> None:
    bus, mpu, clock = setup()
    start(bus, div=div, dlpf=dlpf)
    assert mpu.sample_rate_hz == rate_hz
    before = mpu.stats["samples"]
    clock.advance(0.05)
    bus.read_byte_data(ADDR, 0x3A)
    assert mpu.stats["samples"] - before == round(0.05 * rate_hz)


@pytest.mark.parametrize("afs", [0, 1, 2, 3])
@pytest.mark.parametrize("dlpf", [0, 3, 6])
def test_outputs_equal_truth_within_quantisation(afs: int, dlpf: int) -> None:
    world = TruthWorld("default3d", seed=5)
    bus, mpu, clock = setup(world, t0=124.0)  # in a turn: rolled, yawing, accelerating
    start(bus, div=9, dlpf=dlpf, afs=afs, fs=afs)
    for _ in range(20):
        clock.advance(0.0137)
        raw = np.array(snapshot(bus), dtype=float)
        t = mpu.last_sample_t_s
        t_acc = t - ACCEL_DELAY_S[dlpf]
        if dlpf in (0, 7):
            t_acc = np.floor(t_acc * 1000.0) / 1000.0
        f_frd, _ = world.imu_truth(np.array([t_acc]))
        _, w_frd = world.imu_truth(np.array([t - GYRO_DELAY_S[dlpf]]))
        f_chip = f_frd[0] * np.array([1, -1, -1])
        w_chip = w_frd[0] * np.array([1, -1, -1])
        accel_lsb = 16384.0 / 2**afs
        gyro_lsb = (131.0, 65.5, 32.8, 16.4)[afs]
        np.testing.assert_allclose(raw[0:3], f_chip / 9.80665 * accel_lsb, atol=0.5 + 1e-6)
        np.testing.assert_allclose(raw[4:7], np.degrees(w_chip) * gyro_lsb, atol=0.5 + 1e-6)
        assert raw[3] == round((35.0 - 36.53) * 340.0)


def test_dlpf_delay_is_visible_at_a_pulse_edge() -> None:
    # the climb pulse at 60 s: a 19 ms delay (DLPF 6) shows as the truth 19 ms earlier
    world = TruthWorld("vertical1d")
    bus, mpu, clock = setup(world, t0=60.5)
    start(bus, div=0, dlpf=6, afs=3)
    clock.advance(0.003)
    az = snapshot(bus)[2] / 2048.0 * 9.80665
    t = mpu.last_sample_t_s
    f_then = -world.imu_truth(np.array([t - 0.019]))[0][0, 2]
    f_now = -world.imu_truth(np.array([t]))[0][0, 2]
    assert abs(f_now - f_then) > 0.02
    assert abs(az - f_then) < 0.01


def test_int16_saturation_never_wraps() -> None:
    g = 9.80665
    for sign in (1.0, -1.0):
        src = ConstantSource((sign * 3 * g, 0.0, 0.0), (0.0, 0.0, sign * np.radians(400.0)))
        bus, _, clock = setup(src)
        start(bus, afs=0, fs=0)  # +-2 g, +-250 deg/s
        clock.advance(0.01)
        ax, _, _, _, _, _, gz = snapshot(bus)
        assert ax == (32767 if sign > 0 else -32768)
        assert gz == (-32768 if sign > 0 else 32767)  # chip z = -FRD z


def test_temperature_formula() -> None:
    for temp_c, raw in ((36.53, 0), (33.589, -1000)):  # RM 4.18 vectors, drivers.md section 1
        clock = VirtualClock()
        bus = SimBus(clock)
        mpu = SimMPU6050(TruthWorld(LEVEL_STATIC), clock, rng=np.random.default_rng(0), errors=NO_ERRORS,
                         die_temp_c=temp_c)
        bus.attach(ADDR, mpu)
        start(bus)
        clock.advance(0.01)
        assert snapshot(bus)[3] == raw


def test_fifo_packets_in_register_order() -> None:
    bus, _, clock = setup()
    start(bus, div=9, dlpf=3, fifo_en=0xF8)  # temp + gyro xyz + accel: 14 B
    clock.advance(0.0305)
    assert fifo_count(bus) == 3 * 14
    data = read_fifo(bus, 42)
    words = struct.unpack(">21h", data)
    assert words[0:7] == words[7:14] == words[14:21] == snapshot(bus)  # static, no noise: identical


def test_fifo_overflow_drops_oldest_and_misaligns() -> None:
    bus, _, clock = setup()
    start(bus, div=0, dlpf=1, fifo_en=0xF8)
    assert bus.read_byte_data(ADDR, 0x3A) & 0x10 == 0
    clock.advance(0.1)  # 100 samples x 14 B = 1400 B
    assert fifo_count(bus) == 1024
    status = bus.read_byte_data(ADDR, 0x3A)
    assert status & 0x10 and status & 0x01  # FIFO_OFLOW_INT and DATA_RDY_INT
    assert bus.read_byte_data(ADDR, 0x3A) == 0  # cleared by the read
    packet = struct.pack(">7h", *snapshot(bus))
    head = read_fifo(bus, 14)
    # 1400 - 1024 = 376 B lost = 26 packets + 12 B: the FIFO now starts 12 B into a packet
    assert head == packet[12:] + packet[:12]


def test_long_stall_is_cheap_and_ends_full() -> None:
    bus, mpu, clock = setup()
    start(bus, div=0, dlpf=1, fifo_en=0x78)
    clock.advance(3600.0)  # an hour at 1 kHz
    assert fifo_count(bus) == 1024
    assert mpu.stats["samples"] == 3_600_000
    # 3.6e6 x 12 B: the FIFO holds the last 1024 B; 1024 mod 12 = 4, so it starts 8 B into a packet
    packet = struct.pack(">3h", *snapshot(bus)[0:3]) + struct.pack(">3h", *snapshot(bus)[4:7])
    assert read_fifo(bus, 12) == packet[8:] + packet[:8]


def test_fifo_count_latch_and_empty_fifo_repeats_last_byte() -> None:
    bus, _, clock = setup()
    start(bus, div=0, dlpf=1, fifo_en=0x08)  # accel only: 6 B per ms
    clock.advance(0.0425)  # 42 samples = 252 B = 0x00FC
    assert bus.read_byte_data(ADDR, 0x72) == 0x00
    clock.advance(0.0100)  # 10 more samples arrive between the two reads
    assert bus.read_byte_data(ADDR, 0x73) == 0xFC  # the latched low byte
    n = fifo_count(bus)
    assert n == 312
    data = read_fifo(bus, n)
    extra = read_fifo(bus, 3)
    assert extra == bytes([data[-1]]) * 3


def test_fifo_reset_needs_fifo_en_clear() -> None:
    bus, mpu, clock = setup()
    start(bus, div=0, dlpf=1, fifo_en=0x78)
    clock.advance(0.01)
    n = fifo_count(bus)
    assert n == 120
    bus.write_byte_data(ADDR, 0x6A, 0x44)  # FIFO_EN | FIFO_RESET: RM 4.29 says it does not act
    assert fifo_count(bus) == n and mpu.stats["fifo_reset_ignored"] == 1
    bus.write_byte_data(ADDR, 0x6A, 0x04)
    assert fifo_count(bus) == 0
    assert bus.read_byte_data(ADDR, 0x6A) == 0x00  # self-cleared, and the FIFO is now off
    clock.advance(0.01)
    assert fifo_count(bus) == 0


def test_int_rd_clear_clears_status_on_any_read() -> None:
    bus, _, clock = setup()
    start(bus)
    bus.write_byte_data(ADDR, 0x37, 0x10)
    clock.advance(0.01)
    snapshot(bus)
    assert bus.read_byte_data(ADDR, 0x3A) == 0


def test_noise_statistics_in_lsb() -> None:
    errors = ImuErrors(accel_noise_mps2=0.05, accel_bias_mps2=0.0, gyro_noise_radps=1e-3, gyro_bias_radps=0.0)
    bus, _, clock = setup(errors=errors)
    start(bus, div=9, dlpf=3, afs=0, fs=0)
    samples = []
    for _ in range(3000):
        clock.advance(0.01)
        samples.append(snapshot(bus))
    s = np.array(samples, dtype=float)
    sd_acc = s[:, 0:3].std(axis=0) / 16384.0 * 9.80665
    sd_gyr = np.radians(s[:, 4:7].std(axis=0) / 131.0)
    # std of a std from n = 3000 samples: ~1.3 %; quantisation adds LSB^2 / 12
    np.testing.assert_allclose(sd_acc, 0.05, rtol=0.06)
    np.testing.assert_allclose(sd_gyr, np.hypot(1e-3, np.radians(1 / 131.0) / np.sqrt(12)), rtol=0.06)


def test_silent_reset_is_injected_and_counted() -> None:
    bus, mpu, clock = setup(faults=MpuFaults(silent_reset_at_s=(0.5,), silent_reset_every_s=2.0))
    start(bus, div=9, dlpf=3, fifo_en=0x78)
    clock.advance(0.4)
    assert bus.read_byte_data(ADDR, 0x6B) == 0x03
    clock.advance(0.2)
    assert bus.read_byte_data(ADDR, 0x6B) == 0x40  # asleep again, configuration gone
    assert bus.read_byte_data(ADDR, 0x1A) == 0 and fifo_count(bus) == 0
    start(bus, div=9, dlpf=3, fifo_en=0x78)  # the driver notices and re-initialises
    clock.advance(2.0)  # the periodic one at t = 2.0
    assert bus.read_byte_data(ADDR, 0x6B) == 0x40
    assert mpu.injected["silent_reset"] == 2


def test_fifo_flood_and_spikes_are_injected_and_counted() -> None:
    bus, mpu, clock = setup(faults=MpuFaults(fifo_flood_every_s=1.0, spike_rate=0.1))
    start(bus, div=9, dlpf=3, fifo_en=0x78)
    spikes = 0
    for _ in range(150):
        clock.advance(0.01)
        words = snapshot(bus)
        spikes += any(w in (32767, -32768) for i, w in enumerate(words) if i != 3)
        if fifo_count(bus) >= 1024:
            assert bus.read_byte_data(ADDR, 0x3A) & 0x10
            bus.write_byte_data(ADDR, 0x6A, 0x04)
            bus.write_byte_data(ADDR, 0x6A, 0x40)
    assert mpu.injected["fifo_flood"] == 1
    assert mpu.injected["spike"] == spikes  # each snapshot is one fresh sample here
    assert 5 <= spikes <= 30  # 150 samples at 10 %


def test_motor_vibration_only_while_the_motors_run() -> None:
    # the chip's own noise on the ground (0.04 m/s²), the airframe's vibration (0.6 m/s²) added while armed
    errors = ImuErrors(accel_noise_mps2=0.04, accel_bias_mps2=0.0, gyro_noise_radps=0.0, gyro_bias_radps=0.0,
                       vibration_mps2=0.6)
    clock = VirtualClock(0.0)
    bus = SimBus(clock)
    mpu = SimMPU6050(TruthWorld(LEVEL_STATIC), clock, address=ADDR, rng=np.random.default_rng(3), errors=errors,
                     motors=lambda t: np.asarray(t) >= 15.0)
    bus.attach(ADDR, mpu)
    start(bus, div=9, dlpf=3)
    still, armed = [], []
    for _ in range(3000):
        clock.advance(0.01)
        (still if clock.now() < 14.9 else armed).append(snapshot(bus)[0:3])
    sd_still = np.array(still, dtype=float).std(axis=0) / 16384.0 * 9.80665
    sd_armed = np.array(armed, dtype=float).std(axis=0) / 16384.0 * 9.80665
    np.testing.assert_allclose(sd_still, 0.04, rtol=0.1)
    np.testing.assert_allclose(sd_armed, np.hypot(0.04, 0.6), rtol=0.1)


def test_ahead_samples_is_checked() -> None:
    with pytest.raises(ValueError, match="ahead_samples"):
        SimMPU6050(TruthWorld(LEVEL_STATIC), VirtualClock(0.0), rng=np.random.default_rng(3), ahead_samples=0)


def test_the_fifo_object_drops_the_oldest_and_latches_its_count() -> None:
    fifo = Fifo()
    assert not fifo.append(bytes(range(200)) * 5)  # 1000 B fit
    assert fifo.append(bytes([0xEE]) * 30)  # 1030 B: the oldest 6 are pushed out
    assert len(fifo) == FIFO_SIZE_B and fifo.pop(2) == bytes([6, 7])
    assert (fifo.count_high(), len(fifo)) == (FIFO_SIZE_B - 2 >> 8, FIFO_SIZE_B - 2)
    assert fifo.pop(10)[-1] == 17  # the count stays latched until COUNTL is read
    assert fifo.count_low() == (FIFO_SIZE_B - 2) & 0xFF and fifo.count_low() == (FIFO_SIZE_B - 12) & 0xFF
    fifo.drop_all()
    assert fifo.pop(3) == bytes([17]) * 3  # emptied: the last byte read, repeated
    fifo.append(b"\x01\x02")
    fifo.count_high()
    fifo.drop_all()  # samples pushed out: a latched count survives, as it would on the chip
    assert fifo.count_low() == 2
    fifo.append(b"\x03")
    fifo.count_high()
    fifo.reset()  # FIFO_RESET: empty, and the latch gone
    assert fifo.count_low() == 0 and fifo.pop(1) == bytes([17])  # the last byte read stays
