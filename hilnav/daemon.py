"""The composition root: config -> sources -> estimator -> sinks, under asyncio (ARCHITECTURE.md).

Shape:
* one worker **thread per I2C bus** runs the sensor schedule — drain the MPU-6050 FIFO, poll the MS5611
  conversion state machine, re-check the IMU's configuration — because smbus2 blocks and must never
  block the event loop; it hands sample batches to the loop with ``call_soon_threadsafe``;
* the **GPS reader** is an ``add_reader`` callback on the serial port's file descriptor (non-blocking
  reads; the port is re-registered when the driver reopens it);
* one **fusion task** owns the :class:`~hilnav.nav.Estimator`; it publishes NavSolutions to the sinks;
* **sinks** — the MAVLink component and the recorder — take solutions through bounded queues that drop
  the oldest and count what they drop; the MAVLink component is ticked by its own task;
* a **health** task (1 Hz) turns freshness, stuck values and driver error counts into sensor health,
  HEARTBEAT/SYS_STATUS, the estimator regime and log lines; the fusion task pets systemd's watchdog.

``Service(cfg, sim=True)`` builds the same graph on the simulators: a simulated I2C bus carrying the
register-level MPU-6050 and MS5611 models, the GPS model on a pseudo-terminal, all driven by the 3-D
truth world on a clock that runs ``speed`` times real time. The drivers cannot tell the difference.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilnav.config import HilnavConfig, SimConfig
from hilnav.nav import Estimator, NavConfig
from hilnav.samples import PHASE_NAV, BaroSample, ImuSample, NavSolution
from hilnav.sdnotify import Notifier
from hilnav.telemetry.component import MavlinkComponent, next_output_instant_s
from hilnav.telemetry.health import Health, SensorHealth
from hilnav.telemetry.params import Param

log = logging.getLogger("hilnav")

#: how long after an IMU sample instant the I2C pass reads the FIFO (the sample is there by then)
I2C_PHASE_MARGIN_S = 0.0004
# the longest the I2C worker holds samples back from the fusion step between output instants (see _hold)
HANDOFF_MAX_S = 0.1
# a fast simulation's world runs at most this far (simulated seconds) ahead of the I2C worker: half the
# MPU-6050 FIFO at 200 Hz (73 packets, 365 ms), so a worker held up by the host never sees it overflow
SIM_MAX_LEAD_S = 0.18

EX_UNAVAILABLE = 69  # sysexits.h: a device the service needs is absent or wrong
EX_SOFTWARE = 70

# an IMU that delivers nothing for this long has its configuration read back at once (a silent reset
# stops the sample clock); 10 sample periods at 200 Hz, well inside the 0.5 s sensor timeout
IMU_QUIET_S = 0.05
# the aiding is judged over at least this long after an IMU gap (5 GPS fixes at 10 Hz, 10 baro samples)
HOLD_JUDGE_S = 0.5
# ... and for this long after it agreed again: an estimator that bridged a gap in motion can carry a
# velocity or tilt error that shows only seconds later, as the measurements drift out of its gates
PROBATION_S = 60.0
IMU_GAP_REASON = ("IMU samples missing (bridged blind): no navigation solution is published until GPS/baro "
                  "agree with the estimate again")
# a chip that fails its re-initialisation is retried after this back-off, doubled up to the maximum
REINIT_BACKOFF_MIN_S = 0.25
REINIT_BACKOFF_MAX_S = 1.0


def _name_os_thread(name: str) -> None:
    """Give the calling thread its name in the kernel too (``top -H``, ``ps -L``, /proc/PID/task/*/comm):
    Python's thread names stay inside the interpreter. prctl(PR_SET_NAME), 15 bytes; Linux only."""
    import ctypes

    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(15, name.encode()[:15], 0, 0, 0)


class StartupError(RuntimeError):
    """A device or port that cannot be used at start-up; the message says what, where, what to check."""


class RealClock:
    """The service clock on a vehicle: monotonic seconds (sample times come from it)."""

    speed = 1.0

    @staticmethod
    def now() -> float:
        return time.monotonic()

    @staticmethod
    def sleep(dt: float) -> None:
        if dt > 0:
            time.sleep(dt)


@dataclass
class SensorState:
    """Freshness and 'changing' of one sensor (ArduPilot's healthy = fresh and changing)."""

    name: str
    present: bool = False
    last_t: float = -math.inf
    last_value: Any = None
    same_count: int = 0
    samples: int = 0
    errors: int = 0
    lost_events: int = 0
    healthy: bool = False

    def seen(self, t_now: float, value: Any) -> None:
        self.samples += 1
        self.last_t = t_now
        if value == self.last_value:
            self.same_count += 1
        else:
            self.same_count = 0
            self.last_value = value


@dataclass
class DeviceRecovery:
    """One I2C chip's fault state in the worker: its last error, and the back-off of a failed re-init."""

    name: str
    failed: bool = False
    retry_at_s: float = 0.0
    backoff_s: float = REINIT_BACKOFF_MIN_S
    attempts: int = 0
    errors: int = 0
    consecutive: int = 0  # failed passes since its last good one
    last_error: str = ""

    def note_error(self, exc: BaseException) -> None:
        self.errors += 1
        self.consecutive += 1
        self.last_error = str(exc)

    def failed_now(self, now_s: float, problem: str) -> None:
        if not self.failed:
            log.error("%s does not answer; retrying with back-off: %s", self.name.upper(), problem)
        self.failed = True
        self.attempts += 1
        self.last_error = problem
        self.retry_at_s = now_s + self.backoff_s
        self.backoff_s = min(REINIT_BACKOFF_MAX_S, 2.0 * self.backoff_s)

    def recovered(self) -> None:
        self.failed = False
        self.attempts = 0
        self.consecutive = 0
        self.backoff_s = REINIT_BACKOFF_MIN_S


class BoundedSink:
    """A queue in front of a sink that keeps the newest ``maxlen`` items and counts what it drops."""

    def __init__(self, name: str, maxlen: int, consume: Callable[[Any], None]) -> None:
        self.name = name
        self.queue: collections.deque[Any] = collections.deque(maxlen=maxlen)
        self.consume = consume
        self.dropped = 0
        self.errors = 0
        self.event = asyncio.Event()

    def put(self, item: Any) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(item)
        self.event.set()

    async def run(self) -> None:
        while True:
            await self.event.wait()
            self.event.clear()
            self.drain()

    def drain(self) -> None:
        while self.queue:
            item = self.queue.popleft()
            try:
                self.consume(item)
            except Exception:  # a sink failure is counted and logged once per kind, never fatal
                self.errors += 1
                if self.errors in (1, 10, 100, 1000):
                    log.exception("sink %s failed (%d failures so far)", self.name, self.errors)


@dataclass
class ServiceStats:
    started_monotonic: float = field(default_factory=time.monotonic)
    samples_in: int = 0
    solutions: int = 0
    solutions_withheld: int = 0
    i2c_loops: int = 0
    i2c_errors: int = 0
    bus_reopens: int = 0
    reinits: int = 0  # chips re-initialised by the worker after a storm or a failure
    reinit_failures: int = 0
    withheld_after_imu_loss: int = 0  # health periods the IMU was back but the aiding disagreed
    imu_quiet_checks: int = 0  # configuration read back because the IMU went quiet
    imu_gaps: int = 0  # breaks in the IMU sample times ...
    imu_samples_missing: int = 0  # ... and the samples they lost
    imu_saturated: int = 0  # samples with an axis at full scale, dropped
    gps_reader_registrations: int = 0
    latency_ms: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=20000))


class Service:
    """The navigation service. ``await Service(cfg, sim=...).run()`` returns the exit status."""

    def __init__(self, cfg: HilnavConfig, *, sim: bool = False, duration_s: float | None = None,
                 config_source: str = "<defaults>", device_i2c_faults: dict[str, Any] | None = None,
                 sim_profile: Any = None, hil_in: str | None = None, hil_out: str | None = None) -> None:
        self.cfg = cfg
        # issue 16: sensors from HIL_SENSOR/HIL_GPS on a link (hil_in), the simulated ones out (hil_out)
        self.hil_in_url = hil_in
        self.hil_out_url = hil_out
        self.hil_source: Any = None
        self.hil_out: Any = None
        self.hil_counters: dict[str, int] = {}
        self.sim_profile = sim_profile  # with sim: a sim.world.Profile in place of [sim] profile
        # with sim: bus faults of one simulated device ("mpu" or "baro", sim.faults.I2cFaults) in place of
        # [sim.faults.i2c], which applies to both (a test or the soak run loses one sensor at a time)
        self.device_i2c_faults = dict(device_i2c_faults or {})
        self._sim_tmp: Any = None
        self.sim = sim
        self.duration_s = duration_s
        self.config_source = config_source
        self.clock: Any = RealClock()
        self.stats = ServiceStats()
        self.notifier = Notifier()
        self.estimator = Estimator(cfg.nav)
        self.sensors = {n: SensorState(n) for n in ("imu", "baro", "gps")}
        self._stop = asyncio.Event()
        self._thread_stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready_sent = False
        self._last_pet = -math.inf
        self._gps_fd: int | None = None
        self._link_fds: set[int] = set()
        self._readers: dict[int, Callable[[], None]] = {}  # fd -> the callback the loop runs for it
        self._mav_wake: asyncio.Event | None = None
        self._nav_withheld_reason = ""
        self._last_health: Health | None = None
        self._phase_logged = ""
        self.exit_status = 0
        # the I2C worker's fault state (owned by the worker thread)
        self._recovery = {n: DeviceRecovery(n) for n in ("imu", "baro")}
        self._consecutive_errors = 0
        self._imu_data_s = 0.0
        self._imu_quick_check_s = 0.0
        self._imu_last_t_s: float | None = None
        self._next_health_s = 0.0
        self._imu_recovering = False  # the IMU came back; the solution waits for the aiding to agree
        self._gate_counts: dict[str, int] = {}
        self._gate_snap_t = -math.inf
        self._consistent = False
        self._imu_gap_pending = False
        # samples the I2C worker has read and the fusion step has not taken yet (see _hold)
        self._held: list[Any] = []
        self._held_lock = threading.Lock()
        self._held_since_s = 0.0
        self._handoff_queued = False
        # the output instants: multiples of this period in sample time, the grid the MAVLink component
        # paces its position streams on as well; it follows the rates (MAV_CMD_SET_MESSAGE_INTERVAL), see _emit
        from hilnav.telemetry.streams import default_rates_hz, grid_hz
        self._out_period_s = 1.0 / grid_hz([default_rates_hz(cfg.mavlink)[n] for n in
                                            ("altitude", "local_position_ned", "odometry", "vision_position_estimate",
                                             "global_position_int", "vfr_hud")])
        self._out_next_t_s = -math.inf
        # a fast simulation reads long bursts: its solutions are taken at the output instants themselves
        # (exact stream rates in simulated time); at real time, at the newest sample (lowest latency)
        self._fast_sim = bool(sim and cfg.sim.speed > 1.0)
        self._probation_until_s = -math.inf
        # filled by _build_*
        self.bus: Any = None
        self.mpu: Any = None
        self.baro: Any = None
        self.gps: Any = None
        self.sim_world: Any = None
        self.sim_gps: Any = None
        self.sim_devices: dict[str, Any] = {}
        self.component: MavlinkComponent | None = None
        self.recorder: Any = None
        self.sinks: list[BoundedSink] = []

    # ------------------------------------------------------------------ building
    def _build_sim(self, clock: Any = None) -> None:
        """The simulated devices on ``clock`` (default: a ScaledClock at the configured speed)."""
        import tempfile

        from sim.clock import ScaledClock
        from sim.gps import SimGps
        from sim.i2c import SimBus
        from sim.mpu6050 import SimMPU6050
        from sim.ms5611 import SimMS5611
        from sim.truthcache import BatchedEpochTruth, TabulatedImuTruth

        s = self.cfg.sim
        # a host stall longer than 30 ms, or than 0.1 s of simulated time, pauses the simulated world
        # (sim.clock.ScaledClock); at real time the FIFO (365 ms) rides such stalls out by itself
        # and so does any hold-up of the I2C worker alone beyond SIM_MAX_LEAD_S (ScaledClock.checkpoint)
        max_step = min(0.03, 0.1 / s.speed) if s.speed > 1.0 else None
        max_lead = SIM_MAX_LEAD_S if s.speed > 1.0 else None
        self.clock = clock if clock is not None else ScaledClock(s.speed, max_step_s=max_step,
                                                                 max_lead_s=max_lead)
        self.sim_world, seeds = make_sim_world(s, self.sim_profile)
        bus = SimBus(self.clock, self.cfg.devices.i2c_bus, rng=np.random.default_rng(seeds[1]))
        d = self.cfg.devices
        mpu = SimMPU6050(TabulatedImuTruth(self.sim_world), self.clock, address=d.mpu_address,
                         rng=np.random.default_rng(seeds[2]), errors=s.errors.imu, faults=s.faults.mpu)
        baro = SimMS5611(self.sim_world, self.clock, address=d.baro_address, rng=np.random.default_rng(seeds[3]),
                         errors=s.errors.baro, faults=s.faults.baro)
        per_device = self.device_i2c_faults
        bus.attach(d.mpu_address, mpu, faults=per_device.get("mpu", s.faults.i2c))
        bus.attach(d.baro_address, baro, faults=per_device.get("baro", s.faults.i2c))
        self.sim_devices = {"mpu": mpu, "baro": baro, "bus": bus}
        gps_truth: Any = BatchedEpochTruth(self.sim_world, 1.0 / s.gps_rate_hz)  # duck-typed TruthSource
        # the receiver is published behind a link that survives its disconnect fault (a new pty appears
        # at the same path, as a USB receiver comes back as the same /dev/serial/by-id name)
        self._sim_tmp = tempfile.TemporaryDirectory(prefix="hilnav-sim-")
        self.sim_gps = SimGps(gps_truth, self.clock, rng=np.random.default_rng(seeds[4]),
                              rate_hz=s.gps_rate_hz, protocol=s.gps_protocol, errors=s.errors.gps,
                              faults=s.faults.gps, baud=self._gps_baud(),
                              link_path=f"{self._sim_tmp.name}/ttyGPS")
        self.bus = bus

    def _gps_baud(self) -> int:
        # In simulation the receiver is set up at 115200 Bd unless the config asks for something else: at
        # the MTK default of 9600 Bd only the GGA fits in a 10 Hz epoch (drivers.md §3).
        d = self.cfg.devices
        if self.sim and d.gps_baud == 9600 and not d.gps_mtk_setup:
            return 115200
        return d.gps_baud

    def _open_real_bus(self) -> Any:
        from drivers.bus import open_bus

        return open_bus(self.cfg.devices.i2c_bus)

    def _build_drivers(self) -> None:
        from drivers.gps import GpsError, GpsReceiver
        from drivers.i2c import DeviceError
        from drivers.mpu6050 import MPU6050
        from drivers.ms5611 import MS5611

        d = self.cfg.devices
        clk = self.clock
        bus_name = self._bus_name()
        try:
            if self.bus is None:
                self.bus = self._open_real_bus()
            self.mpu = MPU6050(self.bus, d.mpu_address, sample_rate_hz=d.mpu_rate_hz, dlpf_cfg=d.mpu_dlpf_cfg,
                               accel_range_g=d.mpu_accel_range_g, gyro_range_dps=d.mpu_gyro_range_dps,
                               orientation=d.mpu_orientation, bus_name=bus_name, clock=clk.now, sleep=clk.sleep)
            self.sensors["imu"].present = True
            self._imu_data_s = clk.now()
            self.baro = MS5611(self.bus, d.baro_address, osr=d.baro_osr, check_crc=d.baro_check_crc,
                               d1_per_d2=d.baro_d1_per_d2, bus_name=bus_name, clock=clk.now, sleep=clk.sleep)
            self.sensors["baro"].present = True
            self.baro.start()
        except DeviceError as exc:
            raise StartupError(str(exc)) from None
        except OSError as exc:
            raise StartupError(f"cannot open I2C bus {bus_name}: {exc}. Check that I2C is enabled "
                               "(raspi-config → Interface Options → I2C) and the user is in the i2c group.") from None
        port = self.sim_gps.port_path if self.sim else d.gps_port
        try:
            self.gps = GpsReceiver(port, baudrate=self._gps_baud(), protocol=d.gps_protocol,
                                   mtk_setup=d.gps_mtk_setup, target_baud=d.gps_target_baud or None,
                                   rate_hz=d.gps_rate_hz or None, latency_s=d.gps_latency_s,
                                   clock=clk.now, sleep=clk.sleep)
            self.sensors["gps"].present = True
        except GpsError as exc:
            raise StartupError(str(exc)) from None

    def _build_sinks(self) -> None:
        mcfg = self.cfg.mavlink
        self.component = MavlinkComponent(mcfg, self._params(), self.clock.now)
        self.component.open()
        if self.hil_out_url is not None:
            from hilnav.telemetry.hil import HilOut

            # its own link id after the outputs': one signing state, distinct streams at the receiver
            self.hil_out = HilOut(self.hil_out_url, self.component.mav_factory(len(mcfg.outputs)), self.hil_counters)
            self.hil_out.open(self.clock.now())
        self.sinks.append(BoundedSink("mavlink", 64, self._publish_mavlink))
        if self.cfg.record.dir:
            from hilnav.replay.record import Recorder

            r = self.cfg.record
            self.recorder = Recorder(r.dir, max_file_bytes=int(r.max_file_mb * 1e6),
                                     flush_interval_s=r.flush_interval_s, fsync_interval_s=r.fsync_interval_s)
            self.sinks.append(BoundedSink("recorder", 100000, self.recorder.write))

    # ------------------------------------------------------------------ parameters (live tuning)
    def _params(self) -> list[Param]:
        """The estimator's tunables as MAVLink parameters (hilnav.telemetry.params.NAV_PARAMS, each with a hard
        range); a value that makes the loop unstable is refused by NavConfig, and PARAM_VALUE then echoes
        what is really held."""
        from hilnav.telemetry.params import nav_params

        return nav_params(lambda: self.estimator.cfg, self._reconfigure)

    def _reconfigure(self, **changes: Any) -> None:
        new = self.estimator.cfg.with_(**changes)  # NavConfig.__post_init__ refuses unstable gains
        self.estimator.reconfigure(new)
        log.info("estimator reconfigured by a ground station: %s", ", ".join(f"{k}={v}" for k, v in changes.items()))

    # ------------------------------------------------------------------ the I2C worker thread
    def _i2c_worker(self, loop: asyncio.AbstractEventLoop) -> None:
        _name_os_thread("hilnav-i2c")
        sim_gps = self.sim_gps if self.sim else None
        checkpoint = getattr(self.clock, "checkpoint", None) if self.sim else None
        while not self._thread_stop.is_set():
            if checkpoint is not None:
                checkpoint()
            out = self._i2c_cycle()
            if sim_gps is not None:
                # the simulated receiver writes its due epochs to its pty on this thread's wake-ups (at
                # most one I2C period late, 15 ms): a thread of its own would add ten wake-ups a
                # second, and the event loop often takes the epoch and the I2C samples in one wake-up
                sim_gps.pump()
            if out and self._hold(out):
                loop.call_soon_threadsafe(self._ingest_held)
            wait_s = self._next_i2c_wait_s()
            # in a fast simulation at least 2 ms of real time, so that the per-loop bus overhead does not
            # grow with the speed (the FIFO simply holds more samples)
            self._thread_stop.wait(max(wait_s / self.clock.speed, 0.002) if self.sim else wait_s)
        if checkpoint is not None:
            checkpoint(False)  # nobody keeps up with the world any more: let it run

    def _hold(self, out: list[ImuSample | BaroSample]) -> bool:
        """Add a pass's samples to those waiting for the fusion step; True when the event loop should take
        them now. That is when they reach the next output instant (so the latency from sample to
        datagram is the worker's, not this batching's), when the oldest has waited ``HANDOFF_MAX_S``,
        or when the worker saw an IMU gap. Otherwise they wait: each wake-up of the event loop costs
        far more CPU on a small board or a virtual machine than fusing a few more samples at once."""
        now = self.clock.now()
        with self._held_lock:
            if not self._held:
                self._held_since_s = now
            self._held.extend(out)
            if self._handoff_queued:
                return False
            go = (max(s.t_s for s in out) >= self._out_next_t_s or self._imu_gap_pending
                  or now - self._held_since_s >= HANDOFF_MAX_S)
            self._handoff_queued = go
            return go

    def _take_held(self) -> list[Any]:
        with self._held_lock:
            held, self._held = self._held, []
            self._handoff_queued = False
            return held

    def _ingest_held(self) -> None:
        held = self._take_held()
        if held:
            self._ingest(held)

    def _ingest_fixes(self, fixes: list[Any]) -> None:
        """GPS fixes after the IMU and baro samples the worker holds: the estimator sees them in order."""
        self._ingest([*self._take_held(), *fixes])

    def _next_i2c_wait_s(self) -> float:
        """Service seconds until the next pass: about ``i2c_period_s``, phase-locked to the IMU so that
        the pass runs just after a sample has landed in the FIFO (the driver's cadence clock knows when
        that is). The solution is taken at the newest sample of each burst, so this, not the period,
        sets the latency from sample time to MAVLink datagram."""
        period = self.cfg.service.i2c_period_s
        cad = getattr(self.mpu, "cadence", None)
        now = self.clock.now()
        if cad is None or not cad.t_last_s > 0.0 or self._recovery["imu"].failed:
            return period
        per = cad.period_s
        k = math.ceil((now + period - cad.t_last_s) / per)
        target = cad.t_last_s + k * per + I2C_PHASE_MARGIN_S
        return min(max(target - now, 0.25 * period), 2.0 * period)

    def _i2c_cycle(self) -> list[ImuSample | BaroSample]:
        """One pass of the sensor schedule: drain the FIFO, poll the baro, count and recover from faults.

        A bus error that outlives the drivers' retries costs this pass only: the FIFO keeps the IMU
        samples for the next one (73 packets, 365 ms at 200 Hz) and the MS5611 conversion is simply
        read later. ``bus_error_storm`` consecutive failures reopen the bus and re-initialise both
        chips; a chip that still does not answer is retried with back-off, alone, so the other one keeps
        working meanwhile. Never raises: the worker thread must outlive any fault.
        """
        from drivers.i2c import DeviceError

        now = self.clock.now()
        out: list[ImuSample | BaroSample] = []
        errors = 0
        imu = self._recovery["imu"]
        if self.mpu is not None and not imu.failed:
            try:
                batch = self.mpu.read()
                if batch:
                    self._account_imu(batch)
                    out.extend(self._unsaturated(batch))
                    self._imu_data_s = now
                elif now - self._imu_data_s >= IMU_QUIET_S and now >= self._imu_quick_check_s:
                    # a chip that reset itself has stopped sampling (SLEEP set, FIFO off): look at its
                    # configuration now rather than at the driver's next 1 s check, and re-initialise it
                    self._imu_quick_check_s = now + IMU_QUIET_S
                    self.stats.imu_quiet_checks += 1
                    self.mpu.check_config()
                imu.consecutive = 0
            except DeviceError as exc:
                errors += 1
                imu.note_error(exc)
        baro = self._recovery["baro"]
        if self.baro is not None and not baro.failed:
            try:
                b = self.baro.poll(now)
                if b is not None:
                    out.append(b)
                baro.consecutive = 0
            except DeviceError as exc:
                errors += 1
                baro.note_error(exc)
        self.stats.i2c_loops += 1
        if errors:
            self.stats.i2c_errors += errors
            self._consecutive_errors += errors
            if self._consecutive_errors >= self.cfg.service.bus_error_storm:
                self._consecutive_errors = 0
                self._recover_bus()
        else:
            self._consecutive_errors = 0
        for name in ("imu", "baro"):
            r = self._recovery[name]
            if r.failed and self.clock.now() >= r.retry_at_s:
                self._reinit(name)
        return out

    def _start_imu(self) -> None:
        """Empty the FIFO right before the reading loop (what piled up during the set-up is nobody's loss)."""
        from drivers.i2c import DeviceError

        try:
            self.mpu.start()
        except DeviceError as exc:  # the worker's first pass meets the same fault and deals with it
            self._recovery["imu"].note_error(exc)
        self._imu_data_s = self.clock.now()

    def _account_imu(self, batch: list[ImuSample]) -> None:
        """Count the IMU samples that never arrived, from the gaps in the sample times (an overflow, a
        silent reset, a lost chip): what the estimator bridged is reported, not hidden."""
        period = 1.0 / self.mpu.sample_rate_hz
        last = self._imu_last_t_s
        if last is not None:
            gap_s = batch[0].t_s - last
            missed = round(gap_s / period) - 1
            if missed > 0:
                self.stats.imu_samples_missing += missed
                self.stats.imu_gaps += 1
                if gap_s > self.cfg.nav.max_imu_gap_s:
                    self._imu_gap_pending = True  # read by _ingest before it fuses this batch
        self._imu_last_t_s = batch[-1].t_s

    def _unsaturated(self, batch: list[ImuSample]) -> list[ImuSample]:
        """The samples of ``batch`` with no axis at full scale. A clipped reading (a shock, an electrical
        spike: RM 4.17/4.19 registers are int16) says only "at least this much": it is dropped and
        counted, and the estimator integrates the neighbouring sample across the 5 ms instead."""
        from drivers.mpu6050 import G0_MPS2

        m = self.mpu
        a_max = 0.998 * m.accel_range_g * G0_MPS2
        w_max = 0.998 * math.radians(m.gyro_range_dps)
        out = [s for s in batch
               if abs(s.ax_mps2) < a_max and abs(s.ay_mps2) < a_max and abs(s.az_mps2) < a_max
               and abs(s.gx_radps) < w_max and abs(s.gy_radps) < w_max and abs(s.gz_radps) < w_max]
        if len(out) != len(batch):
            self.stats.imu_saturated += len(batch) - len(out)
        return out

    def _recover_bus(self) -> None:
        """After an error storm: reopen the bus (on a board) and re-initialise the chips that took part in
        it. A chip that kept answering is left running (a reopened /dev/i2c-N does not reset it; the IMU's
        configuration is read back all the same). A chip that fails is retried with back-off by
        :meth:`_i2c_cycle`."""
        self.stats.bus_reopens += 1
        if self.stats.bus_reopens in (1, 10, 100, 1000) or self.stats.bus_reopens % 10000 == 0:
            log.warning("I2C error storm on /dev/i2c-%d: reopening the bus and re-initialising the sensors "
                        "(%d times so far)", self.cfg.devices.i2c_bus, self.stats.bus_reopens)
        if not self.sim:
            with contextlib.suppress(Exception):
                self.bus.close()
            try:
                self.bus = self._open_real_bus()
            except OSError as exc:
                self.stats.reinit_failures += 1
                for r in self._recovery.values():
                    r.failed_now(self.clock.now(), f"bus reopen failed: {exc}")
                return
        from drivers.i2c import DeviceError

        for name in ("imu", "baro"):
            r = self._recovery[name]
            if r.consecutive > 0:
                self._reinit(name)
            elif name == "imu" and self.mpu is not None:
                try:
                    self.mpu.check_config()
                except DeviceError as exc:
                    r.note_error(exc)

    def _reinit(self, name: str) -> bool:
        """A fresh driver for the IMU or the baro (probe, reset, configure); lifetime counters carried."""
        from drivers.i2c import DeviceError
        from drivers.mpu6050 import MPU6050
        from drivers.ms5611 import MS5611

        d = self.cfg.devices
        clk = self.clock
        r = self._recovery[name]
        try:
            if name == "imu":
                old_mpu = self.mpu
                new_mpu = MPU6050(self.bus, d.mpu_address, sample_rate_hz=d.mpu_rate_hz, dlpf_cfg=d.mpu_dlpf_cfg,
                                  accel_range_g=d.mpu_accel_range_g, gyro_range_dps=d.mpu_gyro_range_dps,
                                  orientation=d.mpu_orientation, bus_name=self._bus_name(),
                                  clock=clk.now, sleep=clk.sleep)
                self._carry_counts(old_mpu, new_mpu)
                self.mpu = new_mpu
                self._imu_data_s = clk.now()
            else:
                old_baro = self.baro
                new_baro = MS5611(self.bus, d.baro_address, osr=d.baro_osr, check_crc=d.baro_check_crc,
                                  d1_per_d2=d.baro_d1_per_d2, bus_name=self._bus_name(),
                                  clock=clk.now, sleep=clk.sleep)
                new_baro.start()
                self._carry_counts(old_baro, new_baro)
                self.baro = new_baro
        except DeviceError as exc:
            self.stats.reinit_failures += 1
            r.failed_now(clk.now(), str(exc))
            return False
        if r.failed:
            log.info("%s answers again: re-initialised after %d failed attempts", name.upper(), r.attempts)
        r.recovered()
        self.stats.reinits += 1
        return True

    def _bus_name(self) -> str:
        return f"/dev/i2c-{self.cfg.devices.i2c_bus}" + (" (simulated)" if self.sim else "")

    @staticmethod
    def _carry_counts(old: Any, new: Any) -> None:
        """Keep a driver's lifetime counters across a re-initialisation (nothing is lost from the report)."""
        if old is None:
            return
        for name in ("samples", "fifo_overflows", "samples_lost", "fifo_misaligned", "reinits", "failed_conversions"):
            if hasattr(old, name) and hasattr(new, name):
                setattr(new, name, getattr(new, name) + getattr(old, name))
        new._hilnav_prev_bus_errors = getattr(old, "_hilnav_prev_bus_errors", 0) + old.bus_errors

    # ------------------------------------------------------------------ GPS reader
    def _watch(self, fd: int, callback: Callable[[], None]) -> None:
        assert self._loop is not None
        self._loop.add_reader(fd, callback)
        self._readers[fd] = callback

    def _unwatch(self, fd: int, callback: Callable[[], None]) -> None:
        """Stop watching ``fd`` for ``callback`` only: a closed descriptor's number may already belong to
        another port (a GPS reopened while a MAVLink link was down), whose reader must stay."""
        if self._loop is not None and self._readers.get(fd) is callback:
            del self._readers[fd]
            with contextlib.suppress(Exception):
                self._loop.remove_reader(fd)

    def _register_gps(self, loop: asyncio.AbstractEventLoop) -> None:
        fd = self.gps.fileno() if self.gps.is_open else None
        if fd == self._gps_fd:
            return
        if self._gps_fd is not None:
            self._unwatch(self._gps_fd, self._on_gps_readable)
        self._gps_fd = None
        if fd is not None and fd >= 0:
            self._watch(fd, self._on_gps_readable)
            self._gps_fd = fd
            self.stats.gps_reader_registrations += 1

    def _register_links(self) -> None:
        """Readers on the MAVLink links (a ground station talks back); a reopened link has a new fd."""
        if self.component is None or self._loop is None:
            return
        fds = set(self.component.filenos())
        for fd in self._link_fds - fds:
            self._unwatch(fd, self._on_link_readable)
        for fd in fds - self._link_fds:
            self._watch(fd, self._on_link_readable)
        self._link_fds = fds

    def _on_link_readable(self) -> None:
        assert self.component is not None
        self.component.poll(self.clock.now())
        if self._mav_wake is not None:  # a PARAM_REQUEST_LIST queues values: the MAVLink task sends them
            self._mav_wake.set()

    def _on_gps_readable(self) -> None:
        fixes = self.gps.read_available()
        if fixes:
            self._ingest_fixes(fixes)
        if self._loop is not None and (not self.gps.is_open or self.gps.fileno() != self._gps_fd):
            self._register_gps(self._loop)

    # ------------------------------------------------------------------ fusion
    def _ingest(self, samples: list[Any]) -> None:
        """The fusion step: every sample into the estimator and the recorder, then the newest solution
        to the sinks. Runs on the event loop only, so the estimator has exactly one owner."""
        est = self.estimator
        now = self.clock.now()
        if self._imu_gap_pending:
            self._imu_gap_pending = False
            self._hold_until_consistent(now)
        elif now < self._probation_until_s and now - self._gate_snap_t >= HOLD_JUDGE_S:
            # after an IMU gap the IMU delivers again (this is its data): judge the aiding without waiting
            # for the health tick, to publish again as soon as it agrees and to stop as soon as it does not
            agree = self._aiding_consistent()
            if self._nav_withheld_reason is IMU_GAP_REASON and agree:
                self._imu_recovering = False
                self._nav_withheld_reason = ""
                self._probation_until_s = now + PROBATION_S
                log.info("IMU gap: the estimate agrees with GPS/baro again; navigation solution published again")
            elif not agree and not self._nav_withheld_reason:
                self._hold_until_consistent(now)
        pending = False  # an IMU step whose solution has not been taken yet
        sol: NavSolution | None = None
        rec = self.recorder is not None
        sinks = self.sinks
        t_end_s = max(s.t_s for s in samples)
        for s in samples:
            kind = type(s)
            if pending and kind is not ImuSample:
                # the solution of an IMU step is the state right after it, before a later baro or GPS
                # update: exactly what a replay of the recording computes at that step
                sol = est.solution()
                pending = False
            if kind is ImuSample:
                self.sensors["imu"].seen(now, (s.ax_mps2, s.ay_mps2, s.az_mps2, s.gx_radps))
            elif kind is BaroSample:
                self.sensors["baro"].seen(now, s.pressure_pa)
            else:
                if s.valid:
                    self.sensors["gps"].seen(now, (s.alt_msl_m, s.t_s))
            if rec:
                sinks[1].put(s)
            if self.hil_out is not None:
                self.hil_out.put(s, now)
            if self.component is not None and kind is not ImuSample:
                self.component.publish_raw(s)
            if est.update(s):
                pending = True
                if s.t_s >= self._out_next_t_s and (self._fast_sim or t_end_s >= s.t_s + self._out_period_s):
                    # an output instant inside a burst that reaches the next one too, or in a fast
                    # simulation (which reads ~100 ms of samples at once): publish it now, so the streams
                    # keep their rate in service time. At real time the last instant of a burst is
                    # published at its end, from the newest sample: that is the latency the ground
                    # station sees.
                    self._emit(est.solution(), now)
                    pending = False
                    sol = None
        self.stats.samples_in += len(samples)
        if pending:
            sol = est.solution()
        if sol is not None:
            self._emit(sol, now)
        self._pet_watchdog(now)

    def _emit(self, sol: NavSolution, now: float) -> None:
        """One solution to the sinks (or withheld, and counted), and the streams that are due."""
        if self.component is not None:
            self._out_period_s = self.component.output_period_s()  # follows SET_MESSAGE_INTERVAL
        if sol.t_s >= self._out_next_t_s:  # the next instant of the grid, whatever this one's lag
            self._out_next_t_s = next_output_instant_s(sol.t_s, self._out_period_s)
        if self._nav_withheld_reason:
            self.stats.solutions_withheld += 1
            return
        self.stats.solutions += 1
        sinks = self.sinks
        for sink in sinks:
            sink.put(sol)
        sinks[0].drain()  # the MAVLink sink is latest-wins and cheap: no queueing delay
        self._send_due(now, sol)

    def _send_due(self, now: float, sol: NavSolution) -> None:
        if self.component is None:
            return
        before = self.component.counters.get("sent", 0)
        self.component.tick(now)
        if self.component.counters.get("sent", 0) > before:
            self.stats.latency_ms.append((self.clock.now() - sol.t_s) * 1000.0)

    def _publish_mavlink(self, item: Any) -> None:
        if type(item) is NavSolution and self.component is not None:
            self.component.publish(item)

    def _pet_watchdog(self, now: float) -> None:
        iv = self.notifier.watchdog_interval_s
        if iv is not None and time.monotonic() - self._last_pet >= iv:
            self._last_pet = time.monotonic()
            self.notifier.notify("WATCHDOG=1")

    # ------------------------------------------------------------------ health
    def _driver_errors(self, name: str) -> int:
        if name == "imu" and self.mpu is not None:
            m = self.mpu
            return m.bus_errors + getattr(m, "_hilnav_prev_bus_errors", 0) + m.fifo_overflows + m.reinits
        if name == "baro" and self.baro is not None:
            b = self.baro
            return b.bus_errors + getattr(b, "_hilnav_prev_bus_errors", 0) + b.failed_conversions
        if name == "gps" and self.gps is not None:
            c = self.gps.counters()
            return c["checksum_errors"] + c["malformed"] + c["port_errors"]
        return 0

    def update_health(self) -> Health:
        now = self.clock.now()
        timeout = self.cfg.service.sensor_timeout_s
        speed = getattr(self.clock, "speed", 1.0)  # a virtual clock (tests) has no host to wait for
        if self.sim and speed > 1.0:
            # faster than real time, the host's scheduling jitter (tens of ms of real time) is multiplied by
            # the speed: allow for 50 ms of it, or a busy host would read as a lost sensor
            timeout += 0.05 * speed
        gps_timeout = max(timeout, 3.0 / max(self.cfg.sim.gps_rate_hz if self.sim else 1.0, 1.0))
        out: dict[str, SensorHealth] = {}
        for name, st in self.sensors.items():
            fresh = (now - st.last_t) <= (gps_timeout if name == "gps" else timeout)
            changing = st.same_count < self.cfg.service.stale_samples
            healthy = st.present and fresh and changing
            if st.healthy and not healthy and st.samples:
                st.lost_events += 1
                log.warning("%s lost: %s", name.upper(), "no fresh samples" if not fresh else "values stuck")
            elif healthy and not st.healthy and st.samples and st.lost_events:
                log.info("%s back", name.upper())
            st.healthy = healthy
            st.errors = self._driver_errors(name)
            out[name] = SensorHealth(present=st.present, enabled=st.present, healthy=healthy, error_count=st.errors)
        navigating = self.estimator.phase == PHASE_NAV
        reason = ""
        consistent = self._aiding_consistent()
        if self.sensors["imu"].present and not out["imu"].healthy and navigating:
            reason = "IMU lost: no navigation solution is published until it returns"
            self._imu_recovering = True
        elif self._imu_recovering and navigating:
            # the estimator bridged the outage blind: publish again only once GPS (or the baro, without
            # GPS) agrees with it, i.e. a health period of measurements passed the innovation gates
            if consistent:
                self._imu_recovering = False
                self._probation_until_s = now + PROBATION_S
            else:
                self.stats.withheld_after_imu_loss += 1
                reason = IMU_GAP_REASON
        if reason != self._nav_withheld_reason:
            (log.error if reason else log.info)(reason or "IMU back: navigation solution published again")
            self._nav_withheld_reason = reason
        h = Health(imu=out["imu"], baro=out["baro"], gps=out["gps"], navigating=navigating and not reason,
                   booting=not navigating, nav_lost_reason=reason)
        if self.component is not None:
            self.component.set_health(h)
        if navigating and not self._ready_sent:
            self._ready_sent = True
            e = self.estimator
            log.info("aligned: navigating in %s mode (baro datum %+.2f m%s); GPS %s", e.cfg.mode, e.datum_m,
                     "" if e.datum_known else ", to be learnt at the first fix", "valid" if e.gps_valid else "invalid")
            self.notifier.notify("READY=1", f"STATUS=navigating ({e.cfg.mode})")
        self._last_health = h
        return h

    def injected(self) -> dict[str, int]:
        """With --sim: every fault the simulators injected so far, flat (sim.faults.injected_summary)."""
        if not self.sim_devices:
            return {}
        from sim.faults import injected_summary

        d = self.sim_devices
        return injected_summary(bus=d["bus"], mpu=d["mpu"], baro=d["baro"], gps=self.sim_gps)

    def _hold_until_consistent(self, now: float) -> None:
        """An IMU gap the estimator bridged blind (longer than nav.max_imu_gap_s): in motion its velocity
        can be off by metres per second. Withhold the solution from now until a whole health period of
        GPS (or baro) measurements has passed the gates (judged by :meth:`update_health`)."""
        if self.estimator.phase != PHASE_NAV:
            return
        self._imu_recovering = True
        self._consistent = False
        self._probation_until_s = math.inf  # judged until it agrees, then for PROBATION_S more
        c = self.estimator.all_counters()
        self._gate_counts = {k: c.get(k, 0) for k in self._gate_counts or c}
        self._gate_snap_t = now
        if not self._nav_withheld_reason:
            self._nav_withheld_reason = IMU_GAP_REASON
            log.warning("%s", IMU_GAP_REASON)

    def _aiding_consistent(self) -> bool:
        """Since the previous verdict (>= HOLD_JUDGE_S ago; a sooner call returns it again): the aiding
        measurements were fused, at most a third of them gated out and none forced in by a gate reset;
        GPS when it is valid, else the baro."""
        t = self.clock.now()
        if t - self._gate_snap_t < HOLD_JUDGE_S:
            return self._consistent
        c = self.estimator.all_counters()
        keys = ("gps_updates", "gps_rejected", "baro_updates", "baro_rejected", "gate_resets")
        now = {k: c.get(k, 0) for k in keys}
        d = {k: now[k] - self._gate_counts.get(k, 0) for k in keys}
        self._gate_counts = now
        self._gate_snap_t = t
        # most of them accepted, not all: a late-stamped fix or a spike is gated in normal operation too;
        # an estimate that has really left the measurements has them all rejected until a gate reset
        if d["gate_resets"]:
            self._consistent = False
        elif self.estimator.gps_valid:
            self._consistent = d["gps_updates"] > 0 and 2 * d["gps_rejected"] <= d["gps_updates"]
        else:
            self._consistent = d["baro_updates"] > 0 and 2 * d["baro_rejected"] <= d["baro_updates"]
        return self._consistent

    def counters(self) -> dict[str, Any]:
        """Everything counted, by source (logged at exit, and by the status line)."""
        out: dict[str, Any] = {"service": {k: v for k, v in vars(self.stats).items() if k != "latency_ms"},
                               "estimator": self.estimator.all_counters()}
        if self.mpu is not None:  # lifetime counts: carried across re-initialisations (_carry_counts)
            out["mpu6050"] = {k: getattr(self.mpu, k) for k in ("samples", "fifo_overflows", "samples_lost",
                                                                "fifo_misaligned", "reinits")}
            out["mpu6050"]["bus_errors"] = self.mpu.bus_errors + getattr(self.mpu, "_hilnav_prev_bus_errors", 0)
        if self.baro is not None:
            out["ms5611"] = {k: getattr(self.baro, k) for k in ("samples", "failed_conversions")}
            out["ms5611"]["bus_errors"] = self.baro.bus_errors + getattr(self.baro, "_hilnav_prev_bus_errors", 0)
        if self.gps is not None:
            out["gps"] = self.gps.counters()
        if self.component is not None:
            out["mavlink"] = dict(self.component.counters)
        if self.recorder is not None:
            out["recorder"] = dict(getattr(self.recorder, "counters", {}))
        if self.hil_counters:
            out["hil"] = dict(self.hil_counters)
        out["sinks_dropped"] = {s.name: s.dropped for s in self.sinks}
        out["sensors_lost_events"] = {n: s.lost_events for n, s in self.sensors.items()}
        return out

    def status_line(self) -> str:
        e = self.estimator
        if e.phase != PHASE_NAV or e.vc is None:
            return f"aligning ({e.counters['align_restarts']} restarts)"
        s = e.solution()
        h = self._last_health
        sens = " ".join(f"{n}:{'ok' if getattr(h, n).healthy else 'LOST'}" for n in ("imu", "baro", "gps")) if h else ""
        return (f"alt {s.alt_m:8.2f} m ±{s.alt_std_m:.2f}  vz_down {s.vz_down_mps:+6.2f} m/s ±{s.vz_std_mps:.2f}  "
                f"GPS {'valid' if s.gps_valid else 'INVALID'}  {sens}")

    # ------------------------------------------------------------------ tasks
    async def _health_task(self) -> None:
        next_status = 0.0
        while True:
            self.update_health()
            now = self.clock.now()
            if now >= next_status:
                log.info("%s", self.status_line())
                next_status = now + 10.0
            if self.gps is not None and self._loop is not None:
                self._register_gps(self._loop)
                if self._gps_fd is None:  # port gone: let the driver retry its reopen
                    fixes = self.gps.read_available()
                    if fixes:
                        self._ingest_fixes(fixes)
            await self._sleep(1.0)

    async def _mavlink_task(self) -> None:
        """Ticks the component when the clock says something is due (heartbeat, status streams, queued
        parameters, a link to reopen) or a link delivered input, and sleeps in between: the position
        streams go out from the fusion step, at each published solution. A thread that polls at
        100 Hz costs 1-3 % of a core on a virtual machine in wake-ups alone."""
        loop = asyncio.get_running_loop()
        self._mav_wake = wake = asyncio.Event()
        comp = self.component
        while True:
            now = self.clock.now()
            if comp is not None:
                comp.tick(now)
                self._register_links()
                delay_s = min(comp.next_due_s(now) - now, 1.0)
            else:
                delay_s = 1.0
            # at least 1 ms of service time, so that a stream due now but not sendable cannot spin
            delay_s = max(delay_s, 0.001) / self.clock.speed if self.sim else max(delay_s, 0.001)
            wake.clear()
            timer = loop.call_later(delay_s, wake.set)
            try:
                await wake.wait()
            finally:
                timer.cancel()

    async def _sleep(self, service_s: float) -> None:
        await asyncio.sleep(service_s / self.clock.speed if self.sim else service_s)

    async def _duration_task(self) -> None:
        assert self.duration_s is not None
        t_end = self.clock.now() + self.duration_s
        while (left_s := t_end - self.clock.now()) > 0.0:
            # a scaled clock may pause through host stalls: sleep for what is left, then look again
            await asyncio.sleep(max(0.001, left_s / self.clock.speed))
        log.info("--duration %g s reached", self.duration_s)
        self._stop.set()

    # ------------------------------------------------------------------ run
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        self._loop = loop
        # The I2C worker must get the GIL promptly after its bus transfers, or the FIFO (73 packets, 365 ms
        # at 200 Hz) overflows while the event loop holds the interpreter; 5 ms is CPython's default.
        sys.setswitchinterval(0.001)
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self._on_signal, sig)
        if self.hil_in_url is not None:
            return await self._run_hil_in(loop)
        try:
            if self.sim:
                self._build_sim()
            self._build_drivers()
        except StartupError as exc:
            log.error("%s", exc)
            self._close_devices()
            return EX_UNAVAILABLE
        self._build_sinks()
        outputs = ", ".join(self.cfg.mavlink.outputs)
        log.info("hilnav %s: %s; MAVLink %s (sysid %d, compid %d, %s); config %s",
                 "simulation" if self.sim else "service",
                 f"{self.clock.speed:g}× real time" if self.sim else "real sensors", outputs,
                 self.cfg.mavlink.system_id, self.component.component_id if self.component else 0,
                 self.cfg.mavlink.identity, self.config_source)
        log.info("initialisation: hold still for the %g s static alignment", self.cfg.nav.align_s)
        self._register_gps(loop)
        self._start_imu()
        # Everything built so far lives as long as the service: take it out of the garbage collector's
        # view, so that a full collection (which stops every thread) stays short and the I2C worker is
        # never held up longer than the FIFO can hold (365 ms at 200 Hz; much less in a fast simulation)
        gc.collect()
        gc.freeze()
        self._thread = threading.Thread(target=self._i2c_worker, args=(loop,), name="hilnav-i2c", daemon=True)
        self._thread.start()
        tasks = [asyncio.create_task(c) for c in (self._health_task(), self._mavlink_task())]
        tasks += [asyncio.create_task(s.run()) for s in self.sinks]
        if self.duration_s is not None:
            tasks.append(asyncio.create_task(self._duration_task()))
        try:
            await self._stop.wait()
        finally:
            await self._shutdown(tasks)
        return self.exit_status

    # ------------------------------------------------------------------ HIL in (issue 16)
    async def _run_hil_in(self, loop: asyncio.AbstractEventLoop) -> int:
        """The service on sensors from HIL_SENSOR / HIL_GPS (hilnav.telemetry.hil.HilSource): no I2C worker,
        no GPS port; the link's reader feeds the fusion step, everything else runs as usual."""
        from drivers.ms5611 import pressure_altitude_m
        from hilnav.telemetry.hil import HilSource

        self._build_sinks()
        assert self.component is not None
        self.hil_source = HilSource(self.hil_in_url or "", self.component.mav_factory(len(self.cfg.mavlink.outputs)),
                                    self.hil_counters, pressure_altitude_m)
        if not self.hil_source.open(self.clock.now()):
            log.error("HIL input %s cannot be opened: %s", self.hil_in_url, self.hil_source.link.last_error)
            self._close_sinks_and_devices()
            return EX_UNAVAILABLE
        for st in self.sensors.values():
            st.present = True
        fd = self.hil_source.fileno()
        if fd is not None:
            self._watch(fd, self._on_hil_readable)
        log.info("hilnav service: sensors from HIL_SENSOR/HIL_GPS on %s; MAVLink %s (sysid %d, compid %d)",
                 self.hil_in_url, ", ".join(self.cfg.mavlink.outputs), self.cfg.mavlink.system_id,
                 self.component.component_id)
        tasks = [asyncio.create_task(c) for c in (self._health_task(), self._mavlink_task())]
        tasks += [asyncio.create_task(s.run()) for s in self.sinks]
        if self.duration_s is not None:
            tasks.append(asyncio.create_task(self._duration_task()))
        try:
            await self._stop.wait()
        finally:
            await self._shutdown(tasks)
            self.hil_source.close()
        return self.exit_status

    def _on_hil_readable(self) -> None:
        from hilnav.telemetry.hil import HilReset

        batch: list[Any] = []
        for s in self.hil_source.read(self.clock.now()):
            if isinstance(s, HilReset):  # the simulator restarted its world: so does the estimator
                if batch:
                    self._ingest(batch)
                batch = []
                self.estimator = Estimator(self.estimator.cfg)
                if self.component is not None:
                    self.component.rezero()
                log.info("HIL reset at t = %.3f s: estimator restarted (re-aligning)", s.t_s)
                continue
            batch.append(s)
        if batch:
            self._ingest(batch)

    # ------------------------------------------------------------------ virtual-clock harness
    def open_virtual(self, clock: Any) -> None:
        """Build the simulated service on ``clock`` (a :class:`sim.clock.VirtualClock`) without an event
        loop or threads. :meth:`advance_virtual` then runs the same worker cycle, fusion step, GPS read and
        health update as :meth:`run`, interleaved in one thread, deterministically and as fast as the CPU
        allows (tests, ``hilnav soak``). Raises :class:`StartupError` like :meth:`run` reports it."""
        self.sim = True
        try:
            self._build_sim(clock)
            self._build_drivers()
        except StartupError:
            self._close_devices()
            raise
        self._build_sinks()
        self._start_imu()
        self._next_health_s = clock.now()

    def advance_virtual(self, duration_s: float) -> None:
        """Run the virtual service for ``duration_s`` of its clock, one I2C period per step."""
        clock = self.clock
        period = self.cfg.service.i2c_period_s
        t_end = clock.now() + duration_s
        while clock.now() < t_end - 1e-9:
            clock.advance(period)
            self._virtual_step()

    def _virtual_step(self) -> None:
        out = self._i2c_cycle()
        if out:
            self._ingest(out)
        self.sim_gps.pump()
        fixes = self.gps.read_available()  # reopens the port with back-off after a disconnect
        if fixes:
            self._ingest(fixes)
        now = self.clock.now()
        if now >= self._next_health_s:
            self.update_health()
            self._next_health_s = now + 1.0
        for s in self.sinks:
            s.drain()
        if self.component is not None:
            self.component.tick(now)

    def close_virtual(self) -> None:
        """Flush and close what :meth:`open_virtual` opened."""
        self._close_sinks_and_devices()

    def _close_sinks_and_devices(self) -> None:
        for s in self.sinks:
            s.drain()
        if self.recorder is not None:
            self.recorder.close()
        if self.component is not None:
            self.component.close()
        if self.hil_out is not None:
            self.hil_out.close()
        self._close_devices()

    def _on_signal(self, sig: int) -> None:
        log.info("%s: stopping", signal.Signals(sig).name)
        self._stop.set()

    async def _shutdown(self, tasks: list[asyncio.Task[Any]]) -> None:
        self.notifier.notify("STOPPING=1")
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        self._thread_stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._ingest_held()  # what the worker read last goes into the recording too
        for fd, callback in list(self._readers.items()):
            self._unwatch(fd, callback)
        self._close_sinks_and_devices()
        self.notifier.close()
        lat = sorted(self.stats.latency_ms)
        if lat:
            log.info("latency sample→MAVLink: median %.2f ms, p99 %.2f ms (%d)", lat[len(lat) // 2],
                     lat[int(0.99 * (len(lat) - 1))], len(lat))
        log.info("counters: %s", self.counters())

    def _close_devices(self) -> None:
        if self.gps is not None:
            with contextlib.suppress(Exception):
                self.gps.close()
        if self.sim_gps is not None:
            with contextlib.suppress(Exception):
                self.sim_gps.close()
        if self._sim_tmp is not None:
            with contextlib.suppress(Exception):
                self._sim_tmp.cleanup()
            self._sim_tmp = None
        if self.bus is not None and not self.sim:
            with contextlib.suppress(Exception):
                self.bus.close()


def make_sim_world(s: SimConfig, profile: Any = None) -> tuple[Any, np.ndarray]:
    """The truth world of ``hilnav --sim`` and the seeds of each simulated device, from the sim seed
    (tests rebuild the same world to compare the streamed solution with the truth). ``profile`` (a
    sim.world.Profile) replaces the named ``s.profile`` (the soak run's hours-long trajectory)."""
    from sim.world import TruthWorld

    seeds = np.random.default_rng(s.seed).integers(0, 2**63 - 1, size=5)
    world = TruthWorld(profile=profile if profile is not None else s.profile, seed=int(seeds[0]),
                       lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt0_m=s.alt0_m)
    return world, seeds


def setup_logging(level: str = "info") -> None:
    """Log lines to stderr; under systemd (JOURNAL_STREAM set) without our own timestamp, since the
    journal adds one."""
    import os

    fmt = "%(levelname)s %(message)s" if os.environ.get("JOURNAL_STREAM") else "%(asctime)s %(levelname)s %(message)s"
    logging.basicConfig(level=getattr(logging, level.upper()), format=fmt, stream=sys.stderr, force=True)


def run_service(cfg: HilnavConfig, *, sim: bool, duration_s: float | None, config_source: str,
                hil_in: str | None = None, hil_out: str | None = None) -> int:
    setup_logging(cfg.service.log_level)
    svc = Service(cfg, sim=sim, duration_s=duration_s, config_source=config_source, hil_in=hil_in, hil_out=hil_out)
    return asyncio.run(svc.run())


__all__ = ["EX_UNAVAILABLE", "NavConfig", "Service", "run_service"]
