"""The unmodified drivers against the register-level simulators of sim/ on a virtual clock.

Start-up, every configuration (rates, DLPF, ranges, OSR), FIFO overflow recovery, silent resets,
bus faults and the MS5611 conversion timing. The GPS driver against sim.gps is at the end (skipped
while that simulator does not exist).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from drivers.gps import GpsReceiver
from drivers.i2c import DeviceError, DeviceNotFound
from drivers.mpu6050 import (
    ACCEL_RANGES,
    GYRO_RANGES,
    MPU6050,
    REG_PWR_MGMT_1,
    REG_WHO_AM_I,
)
from drivers.ms5611 import MS5611, OSR_TABLE
from hilnav.atmosphere import isa_pressure_pa, pressure_altitude_m
from sim.clock import ScaledClock, VirtualClock
from sim.errmodels import BaroErrors, GpsErrors, ImuErrors
from sim.faults import BaroFaults, GpsFaults, I2cFaults, MpuFaults
from sim.gps import SimGps
from sim.i2c import SimBus
from sim.mpu6050 import SimMPU6050
from sim.ms5611 import SimMS5611
from sim.world import TruthWorld

QUIET_IMU = ImuErrors(
    accel_noise_mps2=0.0, accel_bias_mps2=0.0, gyro_noise_radps=0.0, gyro_bias_radps=0.0
)
QUIET_BARO = BaroErrors(noise_m=0.0, bias_m=0.0)


@dataclass
class Rig:
    clock: VirtualClock
    world: TruthWorld
    bus: SimBus
    mpu: SimMPU6050 | None = None
    baro: SimMS5611 | None = None


def rig(
    profile: str = "static",
    mpu_faults: MpuFaults | None = None,
    baro_faults: BaroFaults | None = None,
    i2c_faults: I2cFaults | None = None,
    imu_errors: ImuErrors = QUIET_IMU,
    seed: int = 7,
) -> Rig:
    clock = VirtualClock(0.0)
    world = TruthWorld(profile=profile, seed=0)
    rng = np.random.default_rng(seed)
    bus = SimBus(clock, rng=np.random.default_rng(seed + 1))
    mpu = SimMPU6050(world, clock, rng=rng, errors=imu_errors, faults=mpu_faults)
    baro = SimMS5611(world, clock, rng=rng, errors=QUIET_BARO, faults=baro_faults)
    bus.attach(0x68, mpu, faults=i2c_faults)
    bus.attach(0x77, baro, faults=i2c_faults)
    return Rig(clock, world, bus, mpu, baro)


def make_imu(r: Rig, **kw: object) -> MPU6050:
    imu = MPU6050(r.bus, clock=r.clock.now, sleep=r.clock.sleep, bus_name="/dev/i2c-1", **kw)  # type: ignore[arg-type]
    imu.start()
    return imu


def make_baro(r: Rig, **kw: object) -> MS5611:
    baro = MS5611(r.bus, clock=r.clock.now, sleep=r.clock.sleep, bus_name="/dev/i2c-1", **kw)  # type: ignore[arg-type]
    baro.start()
    return baro


def run_imu(r: Rig, imu: MPU6050, seconds: float, read_every_s: float = 0.02, jitter_s: float = 1e-3) -> list:  # type: ignore[type-arg]
    """Read every ``read_every_s`` for ``seconds`` of virtual time, each read up to ``jitter_s`` late
    (seeded): a worker thread is never exactly periodic, and exactly periodic reads would be a
    degenerate case for any time-base estimate (a packet landing on the read instant every time)."""
    rng = np.random.default_rng(11)
    out = []
    t_end = r.clock.now() + seconds
    t_next = r.clock.now()
    while True:
        t_next += read_every_s
        if t_next > t_end + 1e-9:
            break
        late = float(rng.uniform(0.0, jitter_s))
        r.clock.advance(max(0.0, min(t_next + late, t_end) - r.clock.now()))
        out.extend(imu.read())
    r.clock.advance(max(0.0, t_end - r.clock.now()))
    out.extend(imu.read())
    return out


# --- MPU-6050 -------------------------------------------------------------------------------------
def test_mpu_startup_sequence_and_registers() -> None:
    r = rig()
    imu = make_imu(r)
    assert imu.who_am_i == 0x68
    # reset (100 ms) + I2C master off (10 ms) + clock (5 ms) + sensor start-up (60 ms) on the virtual clock
    assert r.clock.now() >= 0.175 - 1e-9
    for reg, value in imu.expected_registers.items():
        assert r.bus.read_byte_data(0x68, reg) == value, hex(reg)
    assert r.bus.read_byte_data(0x68, REG_PWR_MGMT_1) & 0x07 == 3  # gyro-Z PLL
    assert r.mpu is not None and r.mpu.stats["device_reset"] >= 1


def test_mpu_static_samples_match_truth_in_body_frd() -> None:
    r = rig()
    imu = make_imu(r, sample_rate_hz=100.0)
    samples = run_imu(r, imu, 1.0)
    assert 99 <= len(samples) <= 101
    f_b, w_b = r.world.imu_truth(np.array([s.t_s for s in samples]))
    lsb_a = 9.80665 / ACCEL_RANGES[8][1]
    a = np.array([[s.ax_mps2, s.ay_mps2, s.az_mps2] for s in samples])
    np.testing.assert_allclose(a, f_b, atol=lsb_a)
    assert np.all(a[:, 2] < -9.5)  # FRD specific force: -g on z when level at rest
    g = np.array([[s.gx_radps, s.gy_radps, s.gz_radps] for s in samples])
    np.testing.assert_allclose(g, w_b, atol=math.radians(1 / 32.8))
    assert all(abs(s.temp_c - 35.0) < 0.01 for s in samples)


@pytest.mark.parametrize(
    ("rate_hz", "dlpf"), [(1000.0, 1), (500.0, 2), (200.0, 3), (100.0, 4), (50.0, 5), (10.0, 6), (8000.0, 0), (4.0, 6)]
)
def test_mpu_sample_rates_and_dlpf(rate_hz: float, dlpf: int) -> None:
    r = rig()
    imu = make_imu(r, sample_rate_hz=rate_hz, dlpf_cfg=dlpf)
    read_every = 0.02 if rate_hz <= 1000 else 0.0025  # well inside the 73-packet FIFO
    # acquisition: the phase of the chip's sample clock is learnt over the first few 1 s windows
    # (the initial uncertainty is up to one period, so it matters most at low rates)
    warm_s = 5.0 if rate_hz <= 1000 else 1.0
    warm = run_imu(r, imu, warm_s, read_every_s=read_every)
    assert abs(len(warm) - warm_s * rate_hz) <= 1
    seconds = max(0.5, 6.0 / rate_hz)
    samples = run_imu(r, imu, seconds, read_every_s=read_every)
    assert abs(len(samples) - seconds * rate_hz) <= 1
    dts = np.diff([s.t_s for s in warm[-1:] + samples])
    rel = np.abs(dts * rate_hz - 1.0)
    # the spacing is the sensor's period; a rare causality step (CadenceClock) stays a few percent
    assert np.mean(rel < 1e-3) >= 0.95 and rel.max() < 0.05
    assert imu.fifo_overflows == 0 and imu.fifo_misaligned == 0
    assert r.bus.read_byte_data(0x68, 0x1A) == dlpf


def test_mpu_read_never_stamps_a_sample_after_the_read_that_counted_it() -> None:
    r = rig()
    imu = make_imu(r, sample_rate_hz=200.0)
    warm = run_imu(r, imu, 3.0)
    # a time base 4 ms late (what a pass woken early by the host makes of the newest packet): the next
    # read counts packets the cadence would put after the read itself
    imu.cadence.t_last_s += 0.004
    r.clock.advance(0.05)
    t_read = r.clock.now()
    batch = imu.read()
    assert len(batch) == 10
    assert max(s.t_s for s in batch) <= t_read  # none in the future
    times = [warm[-1].t_s] + [s.t_s for s in batch]
    assert all(b > a for a, b in itertools.pairwise(times))  # and still after the last delivered
    # the step is the time base's: the following reads keep the sensor's period again
    later = run_imu(r, imu, 1.0)
    dts = np.diff([s.t_s for s in later[5:]])
    assert np.abs(dts * 200.0 - 1.0).max() < 0.05


@pytest.mark.parametrize("accel_g", sorted(ACCEL_RANGES))
@pytest.mark.parametrize("gyro_dps", sorted(GYRO_RANGES))
def test_mpu_full_scale_ranges(accel_g: int, gyro_dps: int) -> None:
    r = rig(profile="default3d")
    imu = make_imu(r, accel_range_g=accel_g, gyro_range_dps=gyro_dps, sample_rate_hz=100.0)
    r.clock.advance(60.0)  # into the manoeuvres of the default profile (turns, climbs)
    imu.read()  # overflowed while nobody read: reset, counted
    assert imu.fifo_overflows == 1
    samples = run_imu(r, imu, 0.5)
    f_b, w_b = r.world.imu_truth(np.array([s.t_s for s in samples]))
    a = np.array([[s.ax_mps2, s.ay_mps2, s.az_mps2] for s in samples])
    g = np.array([[s.gx_radps, s.gy_radps, s.gz_radps] for s in samples])
    # DLPF 3 delays the output by 4.9/4.8 ms; the signals move slowly enough for these bounds
    full_scale = accel_g * 9.80665
    lsb_a = 9.80665 / ACCEL_RANGES[accel_g][1]
    np.testing.assert_allclose(a, np.clip(f_b, -full_scale, full_scale), atol=0.05 + lsb_a)
    np.testing.assert_allclose(g, w_b, atol=2e-3 + math.radians(1 / GYRO_RANGES[gyro_dps][1]))


def test_mpu_timestamps_follow_the_sensor_clock_not_the_read_jitter() -> None:
    r = rig()
    imu = make_imu(r, sample_rate_hz=200.0)
    jitter = np.random.default_rng(3)
    samples = []
    worst_settled = 0.0
    for _ in range(500):  # 10 s of reads at 50 Hz with up to 15 ms scheduling jitter
        r.clock.advance(0.02 + float(jitter.uniform(-0.005, 0.010)))
        samples.extend(imu.read())
        assert r.mpu is not None
        if samples:
            # the newest sample's time is within one period of the chip's real sample instant,
            # and once the loop has settled (a few 1 s windows) within a small part of a period
            err = abs(samples[-1].t_s - r.mpu.last_sample_t_s)
            assert err < 1.0 / 200.0 + 1e-9
            if r.clock.now() > 5.0:
                worst_settled = max(worst_settled, err)
    print("settled timestamp error", worst_settled)
    assert worst_settled < 1e-3
    dts = np.diff([s.t_s for s in samples])
    assert dts.std() < 1e-5 and abs(dts.mean() - 0.005) < 1e-6
    assert imu.samples == len(samples) and imu.samples_lost == 0


@pytest.mark.parametrize(("orientation", "az_sign"), [("flat_up", -1), ("flat_down", 1)])
def test_mpu_orientation_presets(orientation: str, az_sign: int) -> None:
    r = rig()
    imu = make_imu(r, orientation=orientation)
    s = run_imu(r, imu, 0.1)[-1]
    assert az_sign * s.az_mps2 > 9.5


def test_mpu_orientation_matrix_and_reflection_refused() -> None:
    r = rig()
    # chip x backwards, y right, z down... expressed as rows: body = M @ chip
    imu = make_imu(r, orientation=((-1, 0, 0), (0, 1, 0), (0, 0, -1)))
    s = run_imu(r, imu, 0.1)[-1]
    f_b, _ = r.world.imu_truth(np.array([s.t_s]))
    assert s.ax_mps2 == pytest.approx(-f_b[0, 0], abs=0.01) and s.ay_mps2 == pytest.approx(-f_b[0, 1], abs=0.01)
    with pytest.raises(ValueError, match="reflection"):
        make_imu(rig(), orientation=((1, 0, 0), (0, 1, 0), (0, 0, -1)))
    with pytest.raises(ValueError, match="signed permutation"):
        make_imu(rig(), orientation=((1, 1, 0), (0, 1, 0), (0, 0, 1)))
    with pytest.raises(ValueError, match="unknown orientation"):
        make_imu(rig(), orientation="sideways")


def test_mpu_fifo_overflow_is_detected_and_recovered() -> None:
    r = rig()
    imu = make_imu(r, sample_rate_hz=1000.0, dlpf_cfg=1)
    run_imu(r, imu, 0.1, read_every_s=0.01)
    r.clock.advance(0.5)  # a stall of 500 ms: the 73-packet FIFO overflows
    assert imu.read() == []
    assert imu.fifo_overflows == 1
    assert 480 <= imu.samples_lost <= 520
    after = run_imu(r, imu, 0.2, read_every_s=0.01)
    assert abs(len(after) - 200) <= 1 and imu.fifo_misaligned == 0
    assert np.all(np.array([s.az_mps2 for s in after]) < -9.5)  # aligned packets again


@pytest.mark.parametrize("rate_hz", [50.0, 200.0])
def test_mpu_misaligned_fifo_is_detected_and_reset(rate_hz: float) -> None:
    r = rig()
    imu = make_imu(r, sample_rate_hz=rate_hz)
    run_imu(r, imu, 0.5)
    r.clock.advance(0.05)
    assert len(r.bus.read_i2c_block_data(0x68, 0x74, 3)) == 3  # someone pops 3 bytes: the stream is shifted
    after = run_imu(r, imu, 0.5)
    assert imu.fifo_misaligned == 1
    assert np.all(np.array([s.az_mps2 for s in after]) < -9.5)  # no shifted packet got through
    # the FIFO content at the reset (and the packet the 3 bytes came from) is lost, and counted
    assert imu.samples_lost >= 0.05 * rate_hz
    assert abs(len(after) + imu.samples_lost - 0.55 * rate_hz) <= 2


def test_mpu_fifo_flood_fault_is_recovered() -> None:
    r = rig(mpu_faults=MpuFaults(fifo_flood_every_s=1.0))
    imu = make_imu(r)
    samples = run_imu(r, imu, 3.0)
    assert r.mpu is not None and r.mpu.injected["fifo_flood"] >= 2
    assert imu.fifo_overflows + imu.fifo_misaligned >= r.mpu.injected["fifo_flood"]
    assert np.all(np.array([s.az_mps2 for s in samples]) < -9.5)  # no misaligned packet got through


def test_mpu_silent_reset_is_found_by_the_config_check() -> None:
    r = rig(mpu_faults=MpuFaults(silent_reset_at_s=(1.0,)))
    imu = make_imu(r, config_check_interval_s=0.5)
    samples = run_imu(r, imu, 3.0)
    assert imu.reinits == 1
    t = np.array([s.t_s for s in samples])
    # what was not delivered is counted: 3 s of 200 Hz = delivered + lost
    assert abs(len(samples) + imu.samples_lost - 3.0 * 200) <= 2
    assert t[-1] > 2.9  # samples resumed after the re-initialisation
    gaps = np.diff(t)
    assert gaps.max() < 0.7  # at most the check interval (+ start-up) without samples


def test_mpu_start_discards_what_piled_up_during_set_up() -> None:
    r = rig()
    imu = make_imu(r)
    r.clock.advance(2.0)  # other set-up: the FIFO overflowed meanwhile
    imu.flush()
    samples = run_imu(r, imu, 1.0)
    assert imu.fifo_overflows == 0 and imu.samples_lost == 0 and abs(len(samples) - 200) <= 1


def test_mpu_check_config_passes_on_a_healthy_chip() -> None:
    r = rig()
    imu = make_imu(r)
    assert imu.check_config() is True and imu.reinits == 0


def test_mpu_transient_bus_errors_are_retried_and_counted() -> None:
    r = rig(i2c_faults=I2cFaults(error_rate=0.05))
    imu = make_imu(r, retries=4)
    samples = run_imu(r, imu, 2.0)
    assert imu.bus_errors > 0
    assert abs(len(samples) - 400) <= 2


def test_mpu_persistent_bus_error_raises_device_error_naming_bus_and_address() -> None:
    r = rig()
    imu = make_imu(r)
    r.bus.attach(0x69, SimMPU6050(r.world, r.clock, address=0x69, rng=np.random.default_rng(1)),
                 faults=I2cFaults(error_rate=1.0))  # fmt: skip
    with pytest.raises(DeviceError, match=r"MPU-6050 at 0x69 on /dev/i2c-1: bus error"):
        MPU6050(r.bus, 0x69, clock=r.clock.now, sleep=r.clock.sleep, bus_name="/dev/i2c-1").start()
    assert imu.read() is not None


def test_mpu_absent_is_not_found_with_advice() -> None:
    r = rig()
    with pytest.raises(DeviceNotFound, match=r"MPU-6050 at 0x69 on /dev/i2c-1: not found \(I2C NACK\)"):
        MPU6050(r.bus, 0x69, clock=r.clock.now, sleep=r.clock.sleep, bus_name="/dev/i2c-1").start()


@pytest.mark.parametrize(
    ("who", "match"),
    [(0x71, r"WHO_AM_I reads 0x71, expected 0x68: an MPU-9250"), (0x00, "returns no data"), (0xFF, "SDA stuck")],
)
def test_mpu_wrong_chip_named(who: int, match: str) -> None:
    class OtherChipBus:
        def read_byte_data(self, addr: int, reg: int, force: object = None) -> int:
            assert reg == REG_WHO_AM_I
            return who

    with pytest.raises(DeviceError, match=match):
        MPU6050(OtherChipBus()).start()  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sample_rate_hz": 400.0}, r"not reachable .* nearest: 333.333, 500"),
        ({"dlpf_cfg": 7}, "reserved"),
        ({"accel_range_g": 3}, "accel_range_g"),
        ({"gyro_range_dps": 300}, "gyro_range_dps"),
    ],
)
def test_mpu_bad_configuration_refused(kw: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_imu(rig(), **kw)


# --- MS5611 ---------------------------------------------------------------------------------------
def test_baro_prom_and_crc_from_the_simulator() -> None:
    r = rig()
    baro = make_baro(r)
    assert baro.prom.coeffs == (40127, 36924, 23317, 23282, 33464, 28312)
    assert baro.prom.crc_computed == baro.prom.crc_stored == 3


def test_baro_bad_prom_crc_refused_unless_skipped() -> None:
    r = rig(baro_faults=BaroFaults(prom_crc_bad=True))
    with pytest.raises(DeviceError, match="MS5611 at 0x77 on /dev/i2c-1: PROM CRC-4 mismatch"):
        make_baro(r)
    assert make_baro(r, check_crc=False).prom.crc_stored != make_baro(r, check_crc=False).prom.crc_computed


@pytest.mark.parametrize("osr", sorted(OSR_TABLE))
def test_baro_blocking_read_each_osr(osr: int) -> None:
    r = rig()
    baro = make_baro(r, osr=osr)
    for _ in range(5):
        s = baro.read()
        true_p = float(isa_pressure_pa(r.world.altitude_m(s.t_s)))
        assert s.pressure_pa == pytest.approx(true_p, abs=2.0)
        assert s.alt_m == pytest.approx(pressure_altitude_m(s.pressure_pa))
        assert s.alt_m == pytest.approx(r.world.altitude_m(s.t_s), abs=0.2)
    assert r.baro is not None
    assert r.baro.stats["early_read"] == 0 and r.baro.stats["read_without_conversion"] == 0
    assert r.baro.stats["convert_during_conversion"] == 0 and baro.failed_conversions == 0


@pytest.mark.parametrize("osr", [256, 1024, 4096])
def test_baro_poll_schedule_on_the_worker_cadence(osr: int) -> None:
    r = rig(profile="vertical1d")
    baro = make_baro(r, osr=osr)
    samples = []
    t_end = r.clock.now() + 2.0
    while r.clock.now() < t_end:
        r.clock.advance(0.001)  # the worker thread's 1 kHz tick
        s = baro.poll(r.clock.now())
        if s is not None:
            samples.append(s)
    assert r.baro is not None
    assert r.baro.stats["early_read"] == 0 and r.baro.stats["convert_during_conversion"] == 0
    # each conversion ends on the first 1 ms tick after its maximum conversion time
    cycle_s = (baro.d1_per_d2 + 1) * math.ceil(baro.conversion_time_s / 0.001 - 1e-9) * 0.001
    expected = 2.0 * baro.d1_per_d2 / cycle_s
    assert abs(len(samples) - expected) <= baro.d1_per_d2 + 1
    err = [s.alt_m - r.world.altitude_m(s.t_s) for s in samples]
    assert max(abs(e) for e in err) < 0.3  # t_s (mid-conversion) is the instant the value belongs to


def test_baro_adc_faults_are_discarded_and_counted() -> None:
    r = rig(baro_faults=BaroFaults(adc_zero_rate=0.1, adc_saturate_rate=0.05))
    baro = make_baro(r, osr=1024)
    samples = []
    for _ in range(3000):
        r.clock.advance(0.001)
        if (s := baro.poll()) is not None:
            samples.append(s)
    assert r.baro is not None
    injected = r.baro.injected["adc_zero"] + r.baro.injected["adc_saturate"]
    assert injected > 20 and baro.failed_conversions == injected
    assert all(abs(s.alt_m - r.world.altitude_m(s.t_s)) < 0.3 for s in samples)


def test_baro_absent_not_found() -> None:
    r = rig()
    with pytest.raises(DeviceNotFound, match=r"MS5611 at 0x76 on /dev/i2c-1: not found"):
        MS5611(r.bus, 0x76, clock=r.clock.now, sleep=r.clock.sleep, bus_name="/dev/i2c-1").start()


# --- GPS ------------------------------------------------------------------------------------------
QUIET_GPS = GpsErrors(alt_noise_m=0.0, alt_bias_m=0.0, vel_noise_mps=0.0, vel_bias_mps=0.0, horiz_noise_m=0.0,
                      horiz_bias_m=0.0)  # fmt: skip


def gps_rig(
    protocol: str = "nmea", baud: int = 115200, t0: float = 0.0, **kw: object
) -> tuple[VirtualClock, TruthWorld, SimGps]:
    clock = VirtualClock(t0)
    world = TruthWorld(profile="default3d", seed=0)
    gps = SimGps(world, clock, rng=np.random.default_rng(5), protocol=protocol, baud=baud,  # type: ignore[arg-type]
                 errors=QUIET_GPS, **kw)  # type: ignore[arg-type]  # fmt: skip
    return clock, world, gps


def run_gps(clock: VirtualClock, gps: SimGps, rx: GpsReceiver, seconds: float, step_s: float = 0.05) -> list:  # type: ignore[type-arg]
    fixes = []
    for _ in range(round(seconds / step_s)):
        clock.advance(step_s)
        gps.pump()
        fixes.extend(rx.read_available())
    return fixes


def test_gps_nmea_epochs_against_the_simulator() -> None:
    clock, _world, gps = gps_rig(t0=60.0)  # into the manoeuvres of the default profile
    with gps, GpsReceiver(gps.port_path, baudrate=115200, clock=clock.now) as rx:
        fixes = run_gps(clock, gps, rx, 3.0)
        assert len(fixes) == gps.stats["epochs"] == 31  # 10 Hz, epochs at 60.0 .. 63.0
        assert rx.checksum_errors == rx.malformed == rx.bytes_garbage == 0
        last = fixes[-1]
        e = gps.last_epoch
        assert e is not None and last.fix_type == 3 and last.valid
        assert last.alt_msl_m == pytest.approx(e.alt_msl_m, abs=0.051)  # GGA: 0.1 m
        assert (last.vn_mps, last.ve_mps) == pytest.approx((e.vn_mps, e.ve_mps), abs=0.06)  # 0.1 kn, 0.1 deg
        assert last.lat_deg == pytest.approx(e.lat_deg, abs=1e-6) and last.lon_deg == pytest.approx(e.lon_deg, abs=1e-6)
        assert (last.num_sv, last.hdop, last.vdop) == (10, 0.9, 1.2)
        assert math.isnan(last.vz_down_mps)
        assert abs(last.t_s - e.t_s) <= 0.05 + 1e-9  # received in the read after the epoch


@pytest.mark.parametrize("protocol", ["ubx", "both"])
def test_gps_ubx_nav_pvt_against_the_simulator(protocol: str) -> None:
    clock, _world, gps = gps_rig(protocol=protocol)
    with gps, GpsReceiver(gps.port_path, baudrate=115200, protocol="auto", clock=clock.now) as rx:
        fixes = run_gps(clock, gps, rx, 2.0)
        assert len(fixes) == gps.stats["epochs"] == 21  # one fix per epoch even when NMEA comes as well
        e = gps.last_epoch
        last = fixes[-1]
        assert e is not None and last.vz_down_mps == pytest.approx(e.vz_down_mps, abs=1e-3)
        assert last.alt_msl_m == pytest.approx(e.alt_msl_m, abs=1e-3)
        assert math.isfinite(last.alt_std_m) and math.isfinite(last.vz_std_mps)


def test_gps_line_faults_are_counted_and_never_produce_a_bad_fix() -> None:
    faults = GpsFaults(garbage_rate=0.2, bad_checksum_rate=0.05, truncate_rate=0.05, merge_rate=0.05, nan_rate=0.1)
    clock, world, gps = gps_rig(faults=faults)
    with gps, GpsReceiver(gps.port_path, baudrate=115200, clock=clock.now) as rx:
        fixes = run_gps(clock, gps, rx, 20.0)
        inj = gps.injected
        assert inj["garbage"] > 10 and inj["bad_checksum"] > 10 and inj["truncate"] > 10 and inj["merge"] > 5
        assert rx.bytes_garbage > 0 and rx.checksum_errors >= inj["bad_checksum"] and rx.malformed >= inj["nan"]
        assert len(fixes) > 100
        for f in fixes:
            truth_alt = world.altitude_m(round(f.t_s * 10) / 10 - 0.1)
            later_alt = world.altitude_m(round(f.t_s * 10) / 10)
            assert min(abs(f.alt_msl_m - truth_alt), abs(f.alt_msl_m - later_alt)) < 0.5


def test_gps_disconnect_and_reconnect_against_the_simulator(tmp_path: Path) -> None:
    clock = VirtualClock(0.0)
    world = TruthWorld(profile="static", seed=0)
    gps = SimGps(world, clock, rng=np.random.default_rng(5), baud=115200, errors=QUIET_GPS,
                 link_path=tmp_path / "ttyGPS", faults=GpsFaults(disconnect_windows=((2.0, 1.0),)))  # fmt: skip
    with gps, GpsReceiver(gps.port_path, baudrate=115200, clock=clock.now) as rx:
        before = run_gps(clock, gps, rx, 2.0)
        during = run_gps(clock, gps, rx, 1.0)
        after = run_gps(clock, gps, rx, 4.0)
        assert len(before) >= 18 and len(during) <= 1
        assert rx.port_errors >= 1 and rx.reopens >= 1
        assert len(after) >= 25  # back within the reopen back-off


def test_gps_wrong_baud_is_garbage_not_fixes() -> None:
    clock, _world, gps = gps_rig(baud=9600)
    with gps, GpsReceiver(gps.port_path, baudrate=115200, clock=clock.now) as rx:
        fixes = run_gps(clock, gps, rx, 2.0)
        assert fixes == [] and rx.sentences_ok == 0
        assert rx.bytes_garbage + rx.malformed + rx.checksum_errors > 0


def test_gps_mtk_setup_against_the_simulator() -> None:
    """9600 Bd power-on default -> PMTK251 115200, reopen, PMTK314, PMTK220 10 Hz; the simulator
    checks the host's line speed, so a driver that forgot to reopen at the new rate would see noise."""
    clock = ScaledClock(speed=1.0)
    world = TruthWorld(profile="static", seed=0)
    gps = SimGps(world, clock, rng=np.random.default_rng(5), rate_hz=1.0, baud=9600, errors=QUIET_GPS)
    gps.start_thread()
    try:
        rx = GpsReceiver(gps.port_path, baudrate=9600, mtk_setup=True, target_baud=115200, rate_hz=10.0,
                         ack_timeout_s=1.0, clock=clock.now)  # fmt: skip
        with rx:
            assert rx.setup_problems == []
            assert gps.baud == 115200 and gps.period_s == pytest.approx(0.1)
            assert [c.split(",")[0] for c in gps.commands] == ["PMTK251", "PMTK314", "PMTK220"]
            fix = rx.read_fix(1.0)
            fix = rx.read_fix(1.0)
            assert fix is not None and fix.valid and math.isfinite(fix.vdop)  # GGA + GSA merged
    finally:
        gps.close()
