"""The soak harness of ``hilnav soak``: the service on the simulators for hours of simulated time, with faults.

The service runs on a virtual clock (:meth:`hilnav.daemon.Service.open_virtual`): the same drivers,
worker cycle, fusion step, GPS reader, health and MAVLink component as ``hilnav --sim``, stepped in one
thread as fast as the CPU allows (or at most ``--speed`` times real time). The vehicle flies an
hours-long trajectory: the default 3-D profile repeated every 600 s, the vertical pulses of every
other repetition reversed so the altitude does not run away. ``--faults all`` injects every fault the
simulators know, at rates and times spread over the run (:func:`fault_plan`).

At the end (and every ``--report-every`` simulated seconds) it prints: simulated hours and the speed
reached, the faults injected by kind, the faults the service detected and counted by kind, the
samples lost, RSS memory at the start, after the warm-up and at the end, and the worst altitude and
vertical-velocity errors against the truth while a solution was published. The exit status is 0 when
every check holds (no exception, no unaccounted injected fault kind, errors and memory growth within
the bounds), 1 otherwise. A ground station's hostile traffic (garbage datagrams, PARAM_SET with bad
ids and NaN values) is sent to the component throughout (``--hostile-gcs``, on by default).
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common

from hilnav import config as hconfig
from hilnav.configload import from_mapping, to_mapping
from hilnav.daemon import Service
from hilnav.samples import PHASE_NAV
from sim.clock import VirtualClock
from sim.faults import I2cFaults
from sim.world import PROFILES, Profile

CYCLE_S = 600.0  # one repetition of the default 3-D profile
WARMUP_S = 600.0  # memory is compared from the end of the first repetition (caches filled)

# which counters of the service detect which injected fault (injected key suffix -> detected keys).
# A kind is accounted for when some injected fault of it shows in at least one of its counters.
DETECTED_BY: dict[str, tuple[str, ...]] = {
    "eio": ("mpu6050.bus_errors", "ms5611.bus_errors"),
    "nack": ("mpu6050.bus_errors", "ms5611.bus_errors"),
    "burst": ("mpu6050.bus_errors", "ms5611.bus_errors", "service.bus_reopens"),
    "absent": ("service.reinit_failures", "sensors_lost_events.imu", "sensors_lost_events.baro"),
    "mpu.silent_reset": ("mpu6050.reinits",),
    "mpu.fifo_flood": ("mpu6050.fifo_overflows", "mpu6050.fifo_misaligned"),
    "mpu.spike": ("service.imu_saturated",),
    "baro.adc_zero": ("ms5611.failed_conversions",),
    "baro.adc_saturate": ("ms5611.failed_conversions",),
    "baro.spike": ("estimator.baro_rejected",),
    "baro.prom_crc": ("startup",),
    "gps.garbage": ("gps.bytes_garbage", "gps.malformed", "gps.checksum_errors"),
    "gps.bad_checksum": ("gps.checksum_errors",),
    "gps.truncate": ("gps.malformed", "gps.checksum_errors"),
    "gps.merge": ("gps.malformed", "gps.checksum_errors"),
    "gps.nan": ("gps.malformed", "estimator.gps_nofix"),
    "gps.jump": ("estimator.gps_rejected",),
    "gps.no_fix": ("estimator.gps_nofix",),
    "gps.silent": ("sensors_lost_events.gps",),
    "gps.disconnect": ("gps.port_errors",),
}


def _windows(hours: float, first_s: float, every_s: float, length_s: float) -> list[list[float]]:
    """Windows [start, length] at first_s + k * every_s within the run."""
    end_s = hours * 3600.0
    return [[first_s + k * every_s, length_s] for k in range(int(max(0.0, end_s - first_s) // every_s) + 1)
            if first_s + k * every_s < end_s]


def fault_plan(hours: float, period_s: float = 1800.0) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--faults all``: the ``[sim.faults]`` tables (TOML-shaped) and the per-device bus faults
    (``{"mpu": I2cFaults, "baro": I2cFaults}``) of a run of ``hours``.

    Rates are high enough that every kind happens many times an hour, low enough that the sensors are
    mostly healthy. Losses are staggered so that one sensor at a time is gone: the IMU for 3 s, the
    baro for 8 s, the GPS silent for 15 s, without a fix for 20 s and unplugged for 6 s, every
    ``period_s`` (30 min; the CI test compresses the plan to a few minutes). The periodic events
    (bursts, resets, floods, jumps) are spread over the period in the same proportions.
    """
    k = period_s / 1800.0
    gps = {
        "garbage_rate": 0.01, "bad_checksum_rate": 0.005, "truncate_rate": 0.005, "merge_rate": 0.002,
        "nan_rate": 0.002, "jump_every_s": 487.0 * k, "jump_len_s": 2.0, "jump_m": 30.0,
        "no_fix_windows": _windows(hours, 900.0 * k, period_s, 20.0),
        "silent_windows": _windows(hours, 1500.0 * k, period_s, 15.0),
        "disconnect_windows": _windows(hours, 300.0 * k, period_s, 6.0),
    }
    faults = {
        "gps": gps,
        "mpu": {"silent_reset_every_s": 701.0 * k, "fifo_flood_every_s": 953.0 * k, "spike_rate": 1e-5},
        "baro": {"adc_zero_rate": 1e-3, "adc_saturate_rate": 5e-4, "spike_rate": 2e-3, "spike_m": 20.0},
    }
    bus = {"error_rate": 2e-3, "nack_rate": 1e-3, "burst_every_s": 397.0 * k, "burst_len_s": 0.3}
    per_device = {
        "mpu": {**bus, "absent_windows": _windows(hours, 600.0 * k, period_s, 3.0)},
        "baro": {**bus, "absent_windows": _windows(hours, 1200.0 * k, period_s, 8.0)},
    }
    return faults, {name: from_mapping(I2cFaults, m, f"soak fault plan ({name})") for name, m in per_device.items()}


def soak_profile(hours: float) -> Any:
    """The default 3-D trajectory repeated for ``hours``; every other repetition climbs where the one
    before dived (the vertical pulses negated), so the altitude stays within a few hundred metres."""
    base = PROFILES["default3d"]
    n = max(1, math.ceil(hours * 3600.0 / CYCLE_S))

    def repeat(pulses: tuple[tuple[float, float, float], ...], alternate: bool) -> tuple[Any, ...]:
        return tuple((k * CYCLE_S + t, d, -v if alternate and k % 2 else v) for k in range(n) for t, d, v in pulses)

    return Profile(duration_s=n * CYCLE_S, vertical_pulses=repeat(base.vertical_pulses, True),
                   speed_pulses=repeat(base.speed_pulses, False), turn_pulses=repeat(base.turn_pulses, False),
                   smoothing_s=base.smoothing_s, pitch_ref_speed_mps=base.pitch_ref_speed_mps,
                   tilt_std_deg=base.tilt_std_deg, random_heading=base.random_heading)


def rss_mb() -> float:
    """Resident set size of this process (Linux /proc), MB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


class HostileGcs:
    """A ground station that answers the component's stream with garbage and bad requests (untrusted
    network input, end to end). It listens where the component's ``udpout`` sends and replies there."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.rng = rng
        self.peer: tuple[str, int] | None = None
        self.mav = common.MAVLink(None, srcSystem=255, srcComponent=190)
        self.sent: dict[str, int] = {"garbage": 0, "param_set_bad_id": 0, "param_set_nan": 0,
                                     "param_set_unstable": 0, "truncated": 0}

    def _packet(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.mav))

    def step(self) -> None:
        while True:  # drain what the component sent; learn its address
            try:
                _, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            self.peer = addr
        if self.peer is None:
            return
        r = self.rng
        real = common.MAV_PARAM_TYPE_REAL32
        choices: list[tuple[str, bytes]] = [
            ("garbage", r.bytes(int(r.integers(1, 280)))),
            ("param_set_bad_id", self._packet(common.MAVLink_param_set_message(1, 191, b"NO_SUCH_PARAM", 1.0, real))),
            ("param_set_nan", self._packet(common.MAVLink_param_set_message(1, 191, b"NAV_C1", math.nan, real))),
            ("param_set_unstable", self._packet(common.MAVLink_param_set_message(1, 191, b"NAV_C1", -5.0, real))),
        ]
        good = self._packet(common.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        choices.append(("truncated", good[: int(r.integers(1, len(good)))]))
        kind, data = choices[int(r.integers(0, len(choices)))]
        try:
            self.sock.sendto(data, self.peer)
            self.sent[kind] += 1
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()


@dataclass
class SoakResult:
    sim_hours: float = 0.0
    real_s: float = 0.0
    injected: dict[str, int] = field(default_factory=dict)
    detected: dict[str, int] = field(default_factory=dict)
    unaccounted: list[str] = field(default_factory=list)
    samples_lost: dict[str, int] = field(default_factory=dict)
    rss_mb: dict[str, float] = field(default_factory=dict)
    worst_alt_err_m: float = 0.0
    worst_alt_err_t_s: float = 0.0
    worst_vz_err_mps: float = 0.0
    worst_vz_err_t_s: float = 0.0
    rms_alt_err_m: float = 0.0
    rms_vz_err_mps: float = 0.0
    solutions_checked: int = 0
    nav_withheld_s: float = 0.0
    hostile_sent: dict[str, int] = field(default_factory=dict)
    counters: dict[str, Any] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures


def _flat(counters: dict[str, Any], prefix: str = "") -> dict[str, int]:
    out: dict[str, int] = {}
    for k, v in counters.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        elif isinstance(v, int | float) and not isinstance(v, bool) and key != "service.started_monotonic":
            out[key] = int(v)
    return out


def _detected(flat: dict[str, int]) -> dict[str, int]:
    """The fault counters of the service (non-zero ones), flat."""
    names = {k for keys in DETECTED_BY.values() for k in keys if k != "startup"}
    names |= {"service.i2c_errors", "service.reinits", "service.withheld_after_imu_loss", "service.imu_saturated",
              "service.imu_gaps", "service.imu_samples_missing",
              "service.solutions_withheld", "estimator.gate_resets", "estimator.baro_bad", "estimator.imu_gaps",
              "gps.reopens", "mpu6050.samples_lost", "mavlink.malformed", "mavlink.bad_crc",
              "mavlink.param_set_rejected", "mavlink.unknown_messages", "sensors_lost_events.gps",
              "mavlink.unsigned_rejected", "mavlink.bad_signature", "sinks_dropped.mavlink", "sinks_dropped.recorder"}
    return {k: flat[k] for k in sorted(names) if flat.get(k)}


def _unaccounted(injected: dict[str, int], flat: dict[str, int]) -> list[str]:
    missing = []
    for key, n in injected.items():
        if not n:
            continue
        kind = key.rsplit(".", 1)[-1] if key.startswith("bus.") else key
        detectors = DETECTED_BY.get(kind)
        if detectors is None or not any(flat.get(d, 0) > 0 for d in detectors):
            missing.append(key)
    return missing


class Soak:
    """One soak run; :meth:`run` returns a :class:`SoakResult`. Checks are bounds, see :meth:`_judge`."""

    def __init__(self, cfg: hconfig.HilnavConfig, hours: float, *, faults: str = "all", speed: float = 0.0,
                 fault_period_s: float = 1800.0,
                 hostile_gcs: bool = True, report_every_s: float = 600.0, out: Any = sys.stdout,
                 max_alt_err_m: float = 15.0, max_vz_err_mps: float = 3.0, max_rss_growth_mb: float = 30.0) -> None:
        self.hours = hours
        self.speed = speed
        self.report_every_s = report_every_s
        self.out = out
        self.max_alt_err_m = max_alt_err_m
        self.max_vz_err_mps = max_vz_err_mps
        self.max_rss_growth_mb = max_rss_growth_mb
        self.gcs = HostileGcs(np.random.default_rng(cfg.sim.seed + 7)) if hostile_gcs else None
        mapping = to_mapping(cfg)
        per_device: dict[str, Any] = {}
        if faults == "all":
            sim_faults, per_device = fault_plan(hours, fault_period_s)
            mapping["sim"]["faults"].update({k: {**mapping["sim"]["faults"][k], **v} for k, v in sim_faults.items()})
        if self.gcs is not None:
            mapping["mavlink"]["outputs"] = [f"udpout:127.0.0.1:{self.gcs.port}"]
        self.cfg = from_mapping(hconfig.HilnavConfig, mapping, "soak")
        self.per_device = per_device

    def _print(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def run(self) -> SoakResult:
        res = SoakResult()
        res.rss_mb["start"] = rss_mb()
        svc = Service(self.cfg, sim=True, config_source="soak", device_i2c_faults=self.per_device,
                      sim_profile=soak_profile(self.hours))
        clock = VirtualClock()
        svc.open_virtual(clock)
        world = svc.sim_world
        t_end = self.hours * 3600.0
        real0 = time.monotonic()
        next_report = self.report_every_s
        sq_sum = sq_sum_vz = 0.0
        step_s = 1.0
        try:
            while clock.now() < t_end:
                svc.advance_virtual(min(step_s, t_end - clock.now()))
                if self.gcs is not None:
                    self.gcs.step()
                e = svc.estimator
                if e.phase == PHASE_NAV and e.vc is not None:
                    if svc.fusion.gate.reason:
                        res.nav_withheld_s += step_s
                    else:
                        sol = e.solution()
                        truth = world.state(sol.t_s)
                        alt_err = sol.alt_m - truth.alt_msl_m
                        vz_err = sol.vz_down_mps - truth.vz_down_mps
                        if not (math.isfinite(alt_err) and math.isfinite(vz_err)):
                            res.failures.append(f"non-finite solution at t={sol.t_s:.1f} s")
                            alt_err = vz_err = math.inf
                        res.solutions_checked += 1
                        sq_sum += alt_err * alt_err
                        sq_sum_vz += vz_err * vz_err
                        if abs(alt_err) > res.worst_alt_err_m:
                            res.worst_alt_err_m, res.worst_alt_err_t_s = abs(alt_err), sol.t_s
                        if abs(vz_err) > res.worst_vz_err_mps:
                            res.worst_vz_err_mps, res.worst_vz_err_t_s = abs(vz_err), sol.t_s
                if "warmup" not in res.rss_mb and clock.now() >= min(WARMUP_S, t_end):
                    res.rss_mb["warmup"] = rss_mb()
                if clock.now() >= next_report:
                    next_report += self.report_every_s
                    self._progress(svc, clock.now(), time.monotonic() - real0, res)
                if self.speed > 0:  # at most `speed` times real time
                    ahead = clock.now() / self.speed - (time.monotonic() - real0)
                    if ahead > 0:
                        time.sleep(ahead)
        except Exception as exc:  # the run's verdict: an exception anywhere is a failure, reported
            res.failures.append(f"exception at t={clock.now():.2f} s: {type(exc).__name__}: {exc}")
            traceback.print_exc(file=sys.stderr)
        res.real_s = time.monotonic() - real0
        res.sim_hours = clock.now() / 3600.0
        res.rss_mb["end"] = rss_mb()
        res.rms_alt_err_m = math.sqrt(sq_sum / res.solutions_checked) if res.solutions_checked else math.nan
        res.rms_vz_err_mps = math.sqrt(sq_sum_vz / res.solutions_checked) if res.solutions_checked else math.nan
        res.injected = svc.injected()
        counters = svc.counters()
        svc.close_virtual()
        if self.gcs is not None:
            res.hostile_sent = dict(self.gcs.sent)
            self.gcs.close()
        counters.get("service", {}).pop("started_monotonic", None)
        res.counters = counters
        flat = _flat(counters)
        res.detected = _detected(flat)
        res.unaccounted = _unaccounted(res.injected, flat)
        res.samples_lost = {"imu_from_time_gaps": flat.get("service.imu_samples_missing", 0),
                            "imu_fifo_overflow_estimate": flat.get("mpu6050.samples_lost", 0),
                            "estimator_imu_gaps": flat.get("estimator.imu_gaps", 0),
                            "sink_mavlink_dropped": flat.get("sinks_dropped.mavlink", 0),
                            "sink_recorder_dropped": flat.get("sinks_dropped.recorder", 0),
                            "recorder_dropped": flat.get("recorder.dropped", 0)}
        self._judge(res)
        return res

    def _progress(self, svc: Any, now: float, real_s: float, res: SoakResult) -> None:
        c = svc.counters()
        inj = sum(svc.injected().values())
        self._print(f"[soak] t={now:.0f} s ({now / 3600:.2f} h) simulated in {real_s:.1f} s "
                    f"({now / max(real_s, 1e-9):.1f}x)  "
                    f"faults injected {inj}  i2c_errors {c['service']['i2c_errors']}  "
                    f"gps_rejected {c['estimator'].get('gps_rejected', 0)}  worst |dh| {res.worst_alt_err_m:.2f} m  "
                    f"RSS {rss_mb():.1f} MB")

    def _judge(self, res: SoakResult) -> None:
        if res.unaccounted:
            res.failures.append("injected faults that no counter shows: " + ", ".join(res.unaccounted))
        if res.worst_alt_err_m > self.max_alt_err_m:
            res.failures.append(f"worst altitude error {res.worst_alt_err_m:.2f} m > {self.max_alt_err_m} m")
        if res.worst_vz_err_mps > self.max_vz_err_mps:
            res.failures.append(f"worst vertical velocity error {res.worst_vz_err_mps:.2f} m/s "
                                f"> {self.max_vz_err_mps} m/s")
        base = res.rss_mb.get("warmup", res.rss_mb["start"])
        if res.rss_mb["end"] - base > self.max_rss_growth_mb:
            res.failures.append(f"RSS grew {res.rss_mb['end'] - base:.1f} MB after the warm-up "
                                f"(> {self.max_rss_growth_mb} MB)")
        if res.solutions_checked == 0:
            res.failures.append("no navigation solution was published")


def format_report(res: SoakResult) -> str:
    lines = [f"simulated hours      {res.sim_hours:.3f} in {res.real_s:.1f} s real "
             f"({res.sim_hours * 3600 / max(res.real_s, 1e-9):.1f}x real time)"]
    lines.append("faults injected by kind:")
    lines += [f"  {k:32s} {v}" for k, v in sorted(res.injected.items())] or ["  (none)"]
    lines.append("faults detected / counted by kind:")
    lines += [f"  {k:32s} {v}" for k, v in res.detected.items()] or ["  (none)"]
    if res.hostile_sent:
        lines.append("hostile ground-station traffic sent: "
                     + ", ".join(f"{k} {v}" for k, v in sorted(res.hostile_sent.items())))
    lines.append("samples lost: " + ", ".join(f"{k} {v}" for k, v in res.samples_lost.items()))
    lines.append("RSS memory MB: " + ", ".join(f"{k} {v:.1f}" for k, v in res.rss_mb.items()))
    lines.append(f"worst altitude error {res.worst_alt_err_m:.3f} m (t={res.worst_alt_err_t_s:.1f} s), "
                 f"RMS {res.rms_alt_err_m:.3f} m; worst vertical velocity error {res.worst_vz_err_mps:.3f} m/s "
                 f"(t={res.worst_vz_err_t_s:.1f} s), RMS {res.rms_vz_err_mps:.3f} m/s; "
                 f"{res.solutions_checked} solutions checked at 1 Hz, "
                 f"{res.nav_withheld_s:.0f} s withheld (IMU lost)")
    lines.append("verdict: " + ("PASS" if res.ok else "FAIL: " + "; ".join(res.failures)))
    return "\n".join(lines)
