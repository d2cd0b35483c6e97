"""The I2C source: the MPU-6050 and the MS5611 on one bus, read by one worker thread.

Everything here is owned by the worker thread (after :meth:`I2cSource.open`, which runs before the
worker starts): the chips' supervisors, the bus handle, the IMU accounting. It hands sample batches to
the fusion step through ``inlet.offer``; that is the only thing it shares.

One pass of the schedule (:meth:`I2cSource.cycle`): drain the FIFO (at the pass of each output
instant, :meth:`I2cSource.next_wait_s`), poll the baro conversion state machine, count and recover from
faults. A bus error that outlives the drivers' retries costs this pass
only: the FIFO keeps the IMU samples for the next one (73 packets, 365 ms at 200 Hz) and the MS5611
conversion is simply read later. ``service.bus_error_storm`` consecutive failures reopen the bus and move
every chip to the new handle (:class:`~hilnav.service.devices.BusSupervisor`); a chip that still does
not answer is retried with back-off, alone, so the other one keeps working meanwhile. Every exception
stops at a chip's barrier (:class:`~hilnav.service.devices.ChipSupervisor`), and the pass as a whole
has one more: the worker outlives any fault.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from drivers.i2c import DeviceError, SMBusLike
from drivers.mpu6050 import MPU6050
from drivers.ms5611 import MS5611
from hilnav.atmosphere import G0_MPS2
from hilnav.config import HilnavConfig
from hilnav.samples import BaroSample, ImuSample
from hilnav.service.devices import BusSupervisor, ChipSupervisor, StartupError, make_baro, make_imu
from hilnav.service.protocols import Clock
from hilnav.service.sources import Inlet, Scheduler, worth_logging

log = logging.getLogger("hilnav")

#: how long after an IMU sample instant the I2C pass reads the FIFO (the sample is there by then)
I2C_PHASE_MARGIN_S = 0.0004
#: an IMU that delivers nothing for this long has its configuration read back at once (a silent reset
#: stops the sample clock); 10 sample periods at 200 Hz, well inside the 0.5 s sensor timeout
IMU_QUIET_S = 0.05
#: the longest the FIFO is left unread between output instants (146 ms of its 365 ms at 200 Hz)
IMU_READ_MAX_S = 0.1


@dataclass
class I2cStats:
    """Counted by the worker thread (read by the others only for reports)."""

    i2c_loops: int = 0
    i2c_errors: int = 0
    imu_quiet_checks: int = 0  # configuration read back because the IMU went quiet
    imu_gaps: int = 0  # breaks in the IMU sample times ...
    imu_samples_missing: int = 0  # ... and the samples they lost
    imu_saturated: int = 0  # samples with an axis at full scale, dropped
    worker_faults: int = 0  # exceptions that reached the pass's own barrier


class I2cSource:
    """MPU-6050 + MS5611 on one I2C bus, as a :class:`~hilnav.service.sources.Source`."""

    name = "i2c"
    sensors = ("imu", "baro")

    def __init__(self, cfg: HilnavConfig, opener: Callable[[], SMBusLike], *, bus_name: str, clock: Clock) -> None:
        self.cfg = cfg
        self.clock = clock
        self.bus = BusSupervisor(opener, bus_name, cfg.service.bus_error_storm)
        self.stats = I2cStats()
        self.imu: ChipSupervisor | None = None
        self.baro: ChipSupervisor | None = None
        self._inlet: Inlet | None = None
        self._imu_data_s = 0.0
        self._imu_read_s = -math.inf
        self._imu_quick_check_s = 0.0
        self._imu_last_t_s: float | None = None
        self._gap = False
        self._a_max = self._w_max = math.inf

    # --- Source -------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the bus and bring both chips up; StartupError names the device and what to check."""
        handle = self.bus.open()
        d, clk, name = self.cfg.devices, self.clock, self.bus.bus_name
        mpu = make_imu(handle, d, bus_name=name, clock=clk.now, sleep=clk.sleep)
        baro = make_baro(handle, d, bus_name=name, clock=clk.now, sleep=clk.sleep)
        try:
            mpu.start()
            baro.start()
        except DeviceError as exc:
            raise StartupError(str(exc)) from None
        self.imu = ChipSupervisor("imu", mpu, clk.now)
        self.baro = ChipSupervisor("baro", baro, clk.now)
        self.bus.chips = [self.imu, self.baro]
        # a clipped reading (a shock, an electrical spike: RM 4.17/4.19 registers are int16) says only
        # "at least this much": it is dropped and counted
        self._a_max = 0.998 * mpu.accel_range_g * G0_MPS2
        self._w_max = 0.998 * math.radians(mpu.gyro_range_dps)

    def attach(self, sched: Scheduler, inlet: Inlet) -> None:
        self._inlet = inlet
        assert self.imu is not None
        # empty the FIFO right before the reading loop (what piled up during the set-up is nobody's loss)
        self.imu.run(self.mpu.flush)
        self._imu_data_s = self.clock.now()
        sched.start_worker("hilnav-i2c", self.step)

    @property
    def mpu(self) -> MPU6050:
        assert self.imu is not None
        return self.imu.driver  # type: ignore[return-value]

    @property
    def ms5611(self) -> MS5611:
        assert self.baro is not None
        return self.baro.driver  # type: ignore[return-value]

    def counters(self) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        if self.imu is not None:
            m = self.mpu
            out["mpu6050"] = {"samples": m.samples, "fifo_overflows": m.fifo_overflows, "samples_lost": m.samples_lost,
                              "fifo_misaligned": m.fifo_misaligned, "reinits": m.reinits, "bus_errors": m.bus_errors}
        if self.baro is not None:
            b = self.ms5611
            out["ms5611"] = {"samples": b.samples, "failed_conversions": b.failed_conversions,
                             "implausible_samples": b.implausible_samples, "bus_errors": b.bus_errors}
        chips = [c for c in (self.imu, self.baro) if c is not None]
        out["i2c"] = {**vars(self.stats), "bus_reopens": self.bus.reopens,
                      "bus_reopen_failures": self.bus.reopen_failures,
                      "reinits": sum(c.reinits for c in chips),
                      "reinit_failures": sum(c.reinit_failures for c in chips),
                      "chip_faults": sum(c.faults for c in chips)}
        return out

    def error_count(self, sensor: str) -> int:
        if sensor == "imu" and self.imu is not None:
            m = self.mpu
            return m.bus_errors + m.fifo_overflows + m.reinits + self.imu.faults
        if sensor == "baro" and self.baro is not None:
            b = self.ms5611
            return b.bus_errors + b.failed_conversions + b.implausible_samples + self.baro.faults
        return 0

    def close(self) -> None:
        self.bus.close()

    # --- the worker -----------------------------------------------------------------------------
    def step(self) -> float:
        """One pass and the hand-off; the service seconds until the next. Never raises an Exception."""
        try:
            out = self.cycle()
            if out and self._inlet is not None:
                gap, self._gap = self._gap, False
                self._inlet.offer(out, gap)
            return self.next_wait_s()
        except Exception:  # the chips have their own barriers: this is a bug in the pass itself
            self.stats.worker_faults += 1
            if worth_logging(self.stats.worker_faults):
                log.exception("I2C worker pass failed (%d so far); the worker goes on", self.stats.worker_faults)
            return self.cfg.service.i2c_period_s

    def cycle(self) -> list[ImuSample | BaroSample]:
        now = self.clock.now()
        out: list[ImuSample | BaroSample] = []
        errors = 0
        imu, baro = self.imu, self.baro
        assert imu is not None and baro is not None
        if not imu.failed and self._imu_due(now) and not imu.run(self._poll_imu, now, out):
            errors += 1
        if not baro.failed and not baro.run(self._poll_baro, now, out):
            errors += 1
        self.stats.i2c_loops += 1
        self.stats.i2c_errors += errors
        self.bus.note_pass(errors)
        for chip in (imu, baro):
            if chip.retry_due(self.clock.now()) and self.bus.ensure_open():
                if chip.failed:  # ensure_open may have re-initialised it already
                    chip.reinitialise(self.bus.handle)  # always on the supervisor's handle
                if chip is imu and not chip.failed:
                    self._imu_data_s = self.clock.now()
        return out

    def _imu_due(self, now: float) -> bool:
        """Whether this pass reads the FIFO: when the sample of the fusion step's next output instant is
        there, or IMU_READ_MAX_S after the last read. The passes between (the baro's) leave the samples
        in the FIFO: one read of ten packets costs far less than two of five (the read's own overhead,
        the simulator's), and nothing waits for them: the fusion step takes them at the instant."""
        inlet = self._inlet
        t_last = self.mpu.cadence.t_last_s
        if inlet is None or not t_last > 0.0 or now - self._imu_read_s >= IMU_READ_MAX_S:
            return True
        return now >= inlet.next_output_s(t_last)

    def _poll_imu(self, now: float, out: list[ImuSample | BaroSample]) -> None:
        self._imu_read_s = now
        m = self.mpu
        batch = m.read()
        if batch:
            self._account_imu(batch, m.sample_rate_hz)
            out.extend(self._unsaturated(batch))
            self._imu_data_s = now
        elif now - self._imu_data_s >= IMU_QUIET_S and now >= self._imu_quick_check_s:
            # a chip that reset itself has stopped sampling (SLEEP set, FIFO off): look at its
            # configuration now rather than at the driver's next 1 s check, and re-initialise it
            self._imu_quick_check_s = now + IMU_QUIET_S
            self.stats.imu_quiet_checks += 1
            m.check_config()

    def _poll_baro(self, now: float, out: list[ImuSample | BaroSample]) -> None:
        b = self.ms5611.poll(now)
        if b is not None:
            out.append(b)

    def _account_imu(self, batch: list[ImuSample], rate_hz: float) -> None:
        """Count the IMU samples that never arrived, from the gaps in the sample times (an overflow, a
        silent reset, a lost chip): what the estimator bridged is reported, not hidden."""
        last = self._imu_last_t_s
        if last is not None:
            gap_s = batch[0].t_s - last
            missed = round(gap_s * rate_hz) - 1
            if missed > 0:
                self.stats.imu_samples_missing += missed
                self.stats.imu_gaps += 1
                if gap_s > self.cfg.nav.max_imu_gap_s:
                    self._gap = True  # the fusion step withholds the solution until the aiding agrees
        self._imu_last_t_s = batch[-1].t_s

    def _unsaturated(self, batch: list[ImuSample]) -> list[ImuSample]:
        """The samples with no axis at full scale; the estimator integrates the neighbouring sample across
        the 5 ms of a dropped one instead."""
        a_max, w_max = self._a_max, self._w_max
        # chained comparisons, no calls: this runs for every sample (a NaN fails them as abs() did)
        na, nw = -a_max, -w_max
        out = [s for s in batch
               if na < s.ax_mps2 < a_max and na < s.ay_mps2 < a_max and na < s.az_mps2 < a_max
               and nw < s.gx_radps < w_max and nw < s.gy_radps < w_max and nw < s.gz_radps < w_max]
        if len(out) != len(batch):
            self.stats.imu_saturated += len(batch) - len(out)
        return out

    def next_wait_s(self) -> float:
        """Service seconds until the next pass: at most ``i2c_period_s``, phase-locked to the IMU so that
        the pass runs just after a sample has landed in the FIFO (the driver's cadence clock knows when
        that is), and never later than just after the sample of the fusion step's next output instant.
        The solution is taken at the newest sample of each burst, so this, not the period, sets the
        latency from sample time to MAVLink datagram; and a burst that holds one instant's sample, not
        two, is what keeps an instant from being published from an older sample (a burst over a whole
        output period is published at its first instant, fusion.Fusion.ingest)."""
        period = self.cfg.service.i2c_period_s
        imu = self.imu
        if imu is None or imu.failed:
            return period
        cad = self.mpu.cadence
        now = self.clock.now()
        t_last = cad.t_last_s
        if not t_last > 0.0:
            return period
        per = cad.period_s
        # a period's worth of samples after the newest one in the FIFO now (not after now itself: a
        # pass that ran late would push every later one back by a sample)
        newest = t_last + math.floor((now - t_last) / per) * per
        target = newest + max(1, round(period / per)) * per + I2C_PHASE_MARGIN_S
        shortest = 0.25 * period
        if self._inlet is not None:
            instant = self._inlet.next_output_s(t_last)
            if t_last < instant < target:  # the first sample at or after the instant
                target = t_last + math.ceil((instant - t_last) / per - 1e-6) * per + I2C_PHASE_MARGIN_S
                shortest = min(shortest, per)
        return min(max(target - now, shortest), 2.0 * period)


__all__ = ["I2cSource", "I2cStats"]
