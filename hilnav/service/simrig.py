"""Everything ``--sim`` adds, in one place, so that production code has no ``if sim``.

The rig builds the 3-D truth world, the simulated I2C bus carrying the register-level MPU-6050 and
MS5611 models, and the GPS model on a pseudo-terminal, all on one clock (a
:class:`~sim.clock.ScaledClock` at ``[sim] speed``, or the virtual clock of a test). The builder
(:mod:`hilnav.service.builder`) then builds the *same* sources as on a board from what the rig
provides — it is a :class:`~hilnav.service.protocols.Platform`, as :class:`hilnav.service.board.Board`
is: a bus opener (each call a new handle on the same simulated wires, so that a bus reopen takes the
board's path and a closed handle fails as smbus2's does), the port path and the devices config the
receiver is opened with.

The simulators advance themselves; nothing of the production path calls them (issue 26):

* behind the bus (pull): the chip models compute what a read returns when it is read; in a fast
  simulation every transfer is also the I2C worker's proof of progress, and the world never runs more
  than SIM_MAX_LEAD_S ahead of the last one (:meth:`~sim.clock.ScaledClock.checkpoint`);
* paced by the service's own samples: the receiver writes its due epochs from the event loop in the
  wake-up that fuses the samples of their time (:class:`_ReceiverPace`, a sink the platform adds);
* on the runtime, from ``attach``: a worker of the rig's own (``hilnav-sim``) tabulates the IMU truth
  ahead of the chip model, pumps the receiver while no samples come (the bus lost), and lifts the
  world's lead limit while no transfer comes (both chips failed and backing off: nothing to keep up
  with).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from hilnav.config import DevicesConfig, HilnavConfig, SimConfig
from hilnav.samples import NavSolution
from hilnav.service.devices import StartupError
from hilnav.service.protocols import Clock, Runtime, Sink
from hilnav.service.simtruth import TruthLink
from hilnav.service.sources import Sample
from hilnav.telemetry.health import Health
from sim.clock import ScaledClock
from sim.faults import injected_summary
from sim.gps import SimGps
from sim.i2c import NACK_ERRNO, SimBus
from sim.livetruth import LiveTruth
from sim.mpu6050 import AHEAD_SAMPLES, SimMPU6050
from sim.ms5611 import SimMS5611
from sim.truthcache import BatchedEpochTruth, TabulatedImuTruth
from sim.world import TruthWorld

# a fast simulation's world runs at most this far (simulated seconds) ahead of the I2C worker: half the
# MPU-6050 FIFO at 200 Hz (73 packets, 365 ms), so a worker held up by the host never sees it overflow
SIM_MAX_LEAD_S = 0.18
#: how far ahead of the clock the IMU truth is tabulated by the rig's worker (a chunk is 4 s; the
#: simulated MPU-6050 computes its samples up to 1 s ahead, sim.mpu6050.AHEAD_SAMPLES)
TRUTH_PREFETCH_S = 1.5
#: the rig's worker looks this often (service seconds)
SIM_WORKER_PERIOD_S = 0.25
#: the rig's worker pumps the receiver itself when an epoch is this overdue (no sample reached the fusion
#: step to pace it: the bus is lost); then at this pace until the samples come back
GPS_PUMP_MAX_S = 0.1
#: a fast simulation's lead limit is lifted after this long (real seconds) without a bus transfer: the
#: I2C worker reads at least every 0.1 s of service time while a chip answers, so that long means both
#: chips are failed and backing off (their retries are timed on the clock the limit would stop)
SIM_IDLE_BUS_S = 0.5
#: a built-in profile's motors start this long before its motion (armed on the ground)
MOTORS_START_S = 5.0
#: --sim-truth: how often the loop looks whether the external truth stopped (a tenth of its timeout)
TRUTH_CHECK_S = 0.025

log = logging.getLogger("hilnav")


def make_sim_world(s: SimConfig, profile: Any = None) -> tuple[TruthWorld, np.ndarray]:
    """The truth world of ``hilnav --sim`` and the seeds of each simulated device, from the sim seed
    (tests rebuild the same world to compare the streamed solution with the truth). ``profile`` (a
    sim.world.Profile) replaces the named ``s.profile`` (the soak run's hours-long trajectory)."""
    seeds = np.random.default_rng(s.seed).integers(0, 2**63 - 1, size=5)
    world = TruthWorld(profile=profile if profile is not None else s.profile, seed=int(seeds[0]),
                       lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt0_m=s.alt0_m)
    return world, seeds


class SimRig:
    """The simulated devices of ``cfg.sim`` (see the module docstring)."""

    def __init__(self, cfg: HilnavConfig, *, clock: Clock | None = None, profile: Any = None,
                 device_i2c_faults: dict[str, Any] | None = None, start_s: float = 0.0,
                 truth_link: Any = None) -> None:
        s = cfg.sim
        self.cfg = cfg
        self.speed = 1.0  # a virtual clock (tests) has no host to wait for
        if clock is None:
            self.speed = s.speed
            # a host stall longer than 30 ms, or than 0.1 s of simulated time, pauses the simulated world
            # (sim.clock.ScaledClock); at real time the FIFO (365 ms) rides such stalls out by itself,
            # and so does any hold-up of the I2C worker alone beyond SIM_MAX_LEAD_S (checkpoint)
            fast = s.speed > 1.0
            # ``start_s``: the world starts that far into its profile (a service restarted in flight)
            clock = ScaledClock(s.speed, max_step_s=min(0.03, 0.1 / s.speed) if fast else None,
                                max_lead_s=SIM_MAX_LEAD_S if fast else None, t0=start_s)
        self.clock = clock
        # a fast simulation's pacing (checkpoint): from attach on, every transfer; the real time of the last
        self._checkpoint: Callable[[bool], None] | None = getattr(clock, "checkpoint", None) \
            if getattr(clock, "max_lead_s", None) is not None else None
        self._pacing = False
        self.real_time: Callable[[], float] = time.monotonic  # the host's seconds (a test's fake)
        self._transfer_real_s = 0.0
        self.world, seeds = make_sim_world(s, profile)
        d = cfg.devices
        self.bus = SimBus(clock, d.i2c_bus, rng=np.random.default_rng(seeds[1]))
        self.live: LiveTruth | None = None  # --sim-truth: the external simulator's vehicle
        self.truth_link: TruthLink | None = None
        self.truth_lost_events = 0
        self._truth_lost = False
        self._attached_s = math.inf  # when the loop started reading the truth (attach)
        imu_truth: Any
        world: Any
        self.imu_truth: Any = None
        if s.truth.url:
            imu_truth = world = self.imu_truth = self.live = self._open_live_truth(cfg, truth_link)
        else:
            # 4 s chunks: one world evaluation (~1000 instants, its cost mostly per call) every 4 s
            imu_truth = self.imu_truth = _LockedTruth(TabulatedImuTruth(self.world, chunk_s=4.0))
            world = self.world
        self.mpu = SimMPU6050(imu_truth, clock, address=d.mpu_address,
                              rng=np.random.default_rng(seeds[2]), errors=s.errors.imu, faults=s.faults.mpu,
                              ahead_samples=1 if self.live is not None else AHEAD_SAMPLES, motors=self._motors)
        self.baro = SimMS5611(world, clock, address=d.baro_address, rng=np.random.default_rng(seeds[3]),
                              errors=s.errors.baro, faults=s.faults.baro)
        # bus faults of one device ("mpu" or "baro") in place of [sim.faults.i2c], which applies to both
        per_device = dict(device_i2c_faults or {})
        self.bus.attach(d.mpu_address, self._gated(self.mpu), faults=per_device.get("mpu", s.faults.i2c))
        self.bus.attach(d.baro_address, self._gated(self.baro), faults=per_device.get("baro", s.faults.i2c))
        self.bus.close()  # the wires: every handle the service uses comes from open_bus
        self.handles: list[SimBus] = []
        # the receiver is published behind a link that survives its disconnect fault (a new pty appears
        # at the same path, as a USB receiver comes back as the same /dev/serial/by-id name)
        self._tmp: tempfile.TemporaryDirectory[str] | None = tempfile.TemporaryDirectory(prefix="hilnav-sim-")
        gps_truth: Any = self.live or BatchedEpochTruth(self.world, 1.0 / s.gps_rate_hz)  # duck-typed TruthSource
        self.gps = SimGps(gps_truth, clock, rng=np.random.default_rng(seeds[4]), rate_hz=s.gps_rate_hz,
                          protocol=s.gps_protocol, errors=s.errors.gps, faults=s.faults.gps,
                          baud=self._baud(d), link_path=f"{self._tmp.name}/ttyGPS")
        self.gps_rate_hz = s.gps_rate_hz
        self._pace = _ReceiverPace(self)
        # the runtime's call_soon_threadsafe once attached (Parts.attach does so before any worker starts)
        self._call_soon: Callable[[Callable[[], None]], None] = lambda fn: fn()
        self._call_soon_here: Callable[[Callable[[], None]], None] = lambda fn: fn()  # from the loop itself
        self.bus_name = f"/dev/i2c-{d.i2c_bus} (simulated)"
        # a fast simulation reads long bursts: its solutions are taken at the output instants themselves
        self.fast = s.speed > 1.0

    # --- --sim-truth ------------------------------------------------------------------------------
    def _open_live_truth(self, cfg: HilnavConfig, truth_link: Any) -> LiveTruth:
        """The external simulator's truth (sim.livetruth) and its link (service.simtruth), waited for: the
        chips cannot be probed before the vehicle exists. ``truth_link`` replaces the link (tests)."""
        t = cfg.sim.truth
        live = LiveTruth(latency_s=t.latency_s, hold_s=t.hold_s, timeout_s=t.timeout_s)
        clock = self.clock
        link = truth_link if truth_link is not None else TruthLink(
            t.url, t.rate_hz, live.add_message, now=clock.now,
            system_id=cfg.mavlink.system_id, component_id=cfg.mavlink.component_id)
        self.truth_link = link
        if not link.wait_first(t.wait_s, lambda: live.started):
            link.close()
            raise StartupError(f"--sim-truth {t.url}: no SIM_STATE or HIL_STATE_QUATERNION within {t.wait_s:g} s "
                               f"(is the simulator running and sending there? {link.counters})")
        log.info("--sim-truth %s: %s received, the simulated chips follow that vehicle", t.url, live.kind)
        return live

    def _motors(self, t_s: np.ndarray) -> np.ndarray:
        """When the motors run (their vibration reaches the IMU): with --sim-truth while the autopilot
        reports itself armed (its HEARTBEAT); on a built-in profile from MOTORS_START_S before its motion
        starts (the vehicle is armed on the ground, then moves), so its static start aligns statically."""
        if self.truth_link is not None:
            return np.full(len(t_s), self.truth_link.armed)
        return np.asarray(t_s) >= self.world.profile.static_s - MOTORS_START_S

    def _gated(self, device: Any) -> Any:
        """The chip as the bus sees it: off the bus while a live truth is lost, and paced in a fast simulation."""
        gated = _TruthGate(device, self) if self.live is not None else device
        return _Paced(gated, self) if self._checkpoint is not None else gated

    def transferred(self) -> None:
        """A transfer to a chip (the I2C worker's): the world may run SIM_MAX_LEAD_S beyond now."""
        if self._pacing:
            self._transfer_real_s = self.real_time()
            self._checkpoint(True)  # type: ignore[misc]  # _pacing only with a checkpoint

    @property
    def truth_lost(self) -> bool:
        """The live truth stopped (set on the loop): the chips are off the bus, the receiver silent."""
        return self._truth_lost

    def _check_truth(self) -> None:
        live = self.live
        assert live is not None
        now = self.clock.now()
        # the loop reads the truth from attach() on: the start-up before it is no loss
        lost = live.lost(now) and now - self._attached_s > live.timeout_s
        if lost and not self._truth_lost and self.truth_link is not None:
            # a loop busy for longer than the timeout (the alignment's one-off designs) left them unread
            self.truth_link.read_pending(now)
            lost = live.lost(now)
        if lost and not self._truth_lost:
            self.truth_lost_events += 1
            log.error("--sim-truth: no truth for %.2f s: the simulated chips leave the bus until it returns",
                      now - live.last_arrival_s)
        elif not lost and self._truth_lost:
            log.warning("--sim-truth: the truth is back: the simulated chips are on the bus again")
        self._truth_lost = lost
        if lost:
            self.gps.skip_until(now)

    def counters(self) -> dict[str, int]:
        """--sim-truth's counts (the service's report), {} without it."""
        if self.live is None or self.truth_link is None:
            return {}
        out = {f"truth_{k}": int(v) for k, v in self.live.counts.items()}
        out.update(self.truth_link.counters)
        out["truth_lost_events"] = self.truth_lost_events
        return out

    def open_bus(self) -> SimBus:
        """A new handle on the simulated bus, as ``drivers.bus.open_bus`` opens /dev/i2c-N again."""
        h = self.bus.reopened()
        self.handles.append(h)
        return h

    def devices(self, d: DevicesConfig) -> DevicesConfig:
        """The devices config the service opens the simulated receiver with: its pty, and 115200 Bd
        unless the config asks for something else (at the MTK default of 9600 Bd only the GGA fits in a
        10 Hz epoch, drivers.md §3)."""
        return replace(d, gps_port=self.gps.port_path, gps_baud=self._baud(d))

    @staticmethod
    def _baud(d: DevicesConfig) -> int:
        return 115200 if d.gps_baud == 9600 and not d.gps_mtk_setup else d.gps_baud

    def attach(self, rt: Runtime) -> None:
        """The service's runtime: the receiver's epochs written from its loop (:meth:`sinks`); the rig's
        worker; with --sim-truth the truth read on the loop and checked for loss every TRUTH_CHECK_S."""
        self._call_soon = rt.call_soon_threadsafe
        self._call_soon_here = rt.call_soon
        rt.start_worker("hilnav-sim", self._sim_step)
        if self._checkpoint is not None:
            self._transfer_real_s = self.real_time()
            self._pacing = True
        if self.truth_link is not None:
            self._attached_s = self.clock.now()
            self.truth_link.attach(rt)
            rt.every("sim-truth-check", TRUTH_CHECK_S, self._check_truth)

    def sinks(self) -> list[Sink]:
        """The receiver's pace: :class:`_ReceiverPace`, fed the fusion step's samples."""
        return [self._pace]

    def component_opened(self, component: Any) -> None:
        """--sim-truth on one of the component's output links: read through it (service.simtruth)."""
        if self.truth_link is not None and component is not None:
            self.truth_link.share(component)

    def _pump(self) -> None:
        """On the loop: the receiver puts its due epochs on its pty."""
        if self._tmp is None:  # queued on the loop before the rig closed: the receiver is gone
            return
        if not self._truth_lost:  # no vehicle, no signal: its epochs are skipped (_check_truth)
            self.gps.pump()
        self._pace.next_s = self.gps.next_event_s()

    def _sim_step(self) -> float:
        """The rig's worker: the IMU truth tabulated ahead of the chip model, so that a pass of the I2C
        worker never computes a chunk; the receiver's epochs while no samples reach the fusion step (the
        bus is lost: nothing paces it); a fast simulation's lead limit lifted while no transfer comes."""
        now = self.clock.now()
        if isinstance(self.imu_truth, _LockedTruth):
            self.imu_truth.prefetch(now + TRUTH_PREFETCH_S)
        if self._pacing and self.real_time() - self._transfer_real_s > SIM_IDLE_BUS_S:
            self._checkpoint(False)  # type: ignore[misc]  # the next transfer sets it again
        if now > self._pace.next_s + GPS_PUMP_MAX_S:  # an epoch overdue: no sample came to pace it
            self._call_soon(self._pump)
            return GPS_PUMP_MAX_S  # at the receiver's pace until the samples come back
        return SIM_WORKER_PERIOD_S

    def injected(self) -> dict[str, int]:
        """Every fault the simulators injected so far, flat (sim.faults.injected_summary)."""
        return injected_summary(bus=self.bus, mpu=self.mpu, baro=self.baro, gps=self.gps)

    def close(self) -> None:
        if self._pacing:
            self._pacing = False
            self._checkpoint(False)  # type: ignore[misc]  # nobody keeps up with the world any more
        if self.truth_link is not None:
            with contextlib.suppress(Exception):
                self.truth_link.close()
        with contextlib.suppress(Exception):
            self.gps.close()
        if self._tmp is not None:
            with contextlib.suppress(Exception):
                self._tmp.cleanup()
            self._tmp = None


class _ReceiverPace:
    """The simulated receiver's epochs, paced by the service's own sample stream: fed every sample the
    fusion step takes (on the loop), it queues the receiver's pump behind the fusion step once an epoch is
    due, so that the epoch goes out in the loop's wake-up for the fusion step and is read in that same
    wake-up, after the solution was published (a timer of its own would wake the loop ten more times a
    second; a pump before the solution would delay it). A sink of the platform's: the fusion step does
    not know it is there."""

    name = "sim-gps"

    def __init__(self, rig: SimRig) -> None:
        self._rig = rig
        self.next_s = -math.inf  # the clock time of the receiver's next epoch (set by each pump)
        self._queued_for_s = math.nan

    def sample(self, s: Sample, now_s: float) -> None:
        if now_s >= self.next_s and self._queued_for_s != self.next_s:
            self._queued_for_s = self.next_s  # once per epoch (the pump moves next_s on)
            self._rig._call_soon_here(self._rig._pump)  # on the loop: no wake-up of its own

    @staticmethod
    def solution(sol: NavSolution, now_s: float) -> bool:
        return False

    def health(self, h: Health) -> None:
        pass

    def restarted(self) -> None:
        pass


class _LockedTruth:
    """The tabulated IMU truth shared by the chip model (the I2C worker) and the rig's worker, which
    computes its chunks ahead: one at a time (sim.truthcache keeps no lock of its own)."""

    def __init__(self, truth: TabulatedImuTruth) -> None:
        self._truth = truth
        self._lock = threading.Lock()

    def imu_truth(self, t_s: Any) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            return self._truth.imu_truth(t_s)

    def prefetch(self, t_s: float) -> None:
        with self._lock:
            self._truth.prefetch(t_s)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._truth, name)


class _Paced:
    """A chip whose every transfer moves a fast simulation's lead limit on (:meth:`SimRig.transferred`)."""

    def __init__(self, device: Any, rig: SimRig) -> None:
        self.device, self._rig = device, rig

    def write(self, data: bytes) -> None:
        self._rig.transferred()
        self.device.write(data)

    def read(self, n: int) -> bytes:
        self._rig.transferred()
        return bytes(self.device.read(n))

    def write_read(self, data: bytes, n: int) -> bytes:
        self._rig.transferred()
        combined = getattr(self.device, "write_read", None)  # as sim.i2c does for a model without one
        if combined is None:
            self.device.write(data)
            return bytes(self.device.read(n))
        return bytes(combined(data, n))


class _TruthGate:
    """A chip behind --sim-truth: it NACKs (absent, as sim.i2c does) while the truth is lost, so that the
    service sees its sensors disappear instead of a vehicle that froze."""

    def __init__(self, device: Any, rig: SimRig) -> None:
        self.device, self._rig = device, rig
        self.nacks = 0

    def _check(self) -> None:
        if self._rig.truth_lost:
            self.nacks += 1
            raise OSError(NACK_ERRNO, os.strerror(NACK_ERRNO))

    def write(self, data: bytes) -> None:
        self._check()
        self.device.write(data)

    def read(self, n: int) -> bytes:
        self._check()
        return bytes(self.device.read(n))

    def write_read(self, data: bytes, n: int) -> bytes:
        self._check()
        combined = getattr(self.device, "write_read", None)  # as sim.i2c does for a model without one
        if combined is None:
            self.device.write(data)
            return bytes(self.device.read(n))
        return bytes(combined(data, n))


__all__ = ["SIM_MAX_LEAD_S", "SimRig", "make_sim_world"]
