"""The speed figures of ``hilnav bench`` for the estimator and the whole service (benchmarks, not tests).

* the estimator's cost per IMU sample — attitude + vertical channel + the baro and GPS updates amortised
  over the IMU samples — at the service's default rates (IMU 200 Hz, baro 50 Hz, GPS 10 Hz), median over
  blocks of 1000 IMU samples (at least 100k samples), for each mode; and, in the same run, the same
  three-state vertical filter written with FilterPy's ``KalmanFilter`` (the yardstick a Python user would
  reach for; needs the ``bench`` extra): :func:`run_nav`;
* ``hilnav --sim`` in real time: CPU, wake-ups, latency, the SIGTERM stop; and on the virtual clock:
  :func:`run_service`.

The study's, replay's and the flood benchmarks are their packages' own (hilnav.study.bench,
hilnav.replay.bench, hilnav.telemetry.floodbench). :func:`verdicts` judges every target of the figures
against the floor or ceiling the same run measured beside it.
"""

from __future__ import annotations

import math
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from math import asin, atan2, sqrt
from typing import Any

import numpy as np

from hilnav import config as hconfig
from hilnav.atmosphere import normal_gravity_mps2
from hilnav.configload import read_toml
from hilnav.daemon import Service
from hilnav.nav import MODES, Estimator, NavConfig
from hilnav.nav.attitude import Tilt
from hilnav.samples import BUILDERS, BaroSample, GpsFix, ImuSample, NavSolution
from sim.clock import VirtualClock

BLOCK = 1000


def make_samples(seconds: float, imu_hz: float = 200.0, baro_hz: float = 50.0, gps_hz: float = 10.0,
                 seed: int = 1) -> list[ImuSample | BaroSample | GpsFix]:
    """A still-then-manoeuvring flight as a time-ordered sample list (built before timing starts): 15 s
    still at 100 m, then climbs and descents between 100 and 221 m (1.5 m/s² peak, a 40 s period, 9.5 m/s
    peak), always inside every sensor's range, so that the baro and GPS updates are fused all along (a GPS
    outage from 200 to 260 s) and the cost per sample is that of the aided filter."""
    rng = np.random.default_rng(seed)
    n = int(seconds * imu_hz)
    t = np.arange(n) / imu_hz
    w = 2 * np.pi / 40.0
    moving = t > 15
    # the acceleration's integrals in closed form: a zero-mean velocity, a bounded height
    a_up = 1.5 * np.cos(w * (t - 15)) * moving
    v = 1.5 / w * np.sin(w * (t - 15)) * moving
    h = 100.0 + 1.5 / w**2 * (1.0 - np.cos(w * (t - 15))) * moving
    g = normal_gravity_mps2(math.radians(45.0), 100.0)
    roll = np.radians(15.0) * np.sin(2 * np.pi * t / 25.0) * (t > 15)
    roll_rate = np.gradient(roll, t)
    f_d = -a_up - g
    noise = rng.normal(0.0, 0.03, (n, 6))
    fy = np.sin(roll) * f_d + noise[:, 1]
    fz = np.cos(roll) * f_d + noise[:, 2]
    # plain Python floats, as the drivers and importers deliver them (numpy scalars are ~10x slower)
    cols = [c.tolist() for c in (t, noise[:, 0], fy, fz, roll_rate + noise[:, 3] * 0.01, noise[:, 4] * 0.01,
                                 noise[:, 5] * 0.01, h, v)]
    tt, ax, ay, az, gx, gy, gz, hh, vv = cols
    out: list[ImuSample | BaroSample | GpsFix] = []
    b_every = round(imu_hz / baro_hz)
    g_every = round(imu_hz / gps_hz)
    for k in range(n):
        out.append(ImuSample(tt[k], ax[k], ay[k], az[k], gx[k], gy[k], gz[k]))
        if k % b_every == 0:
            out.append(BaroSample(tt[k], 100000.0, 20.0, hh[k] + float(rng.normal(0, 0.5))))
        if k % g_every == 0 and not 200.0 <= tt[k] < 260.0:
            out.append(GpsFix(tt[k], 3, 45.0, 10.0, hh[k] + float(rng.normal(0, 0.3)), 0.0, 0.0, -vv[k]))
    return out


def _blocks(samples: list[Any], start: int) -> list[tuple[int, int, int]]:
    """(first index, last index, IMU count) of consecutive blocks of BLOCK IMU samples."""
    blocks = []
    i0, n_imu = start, 0
    for i in range(start, len(samples)):
        if type(samples[i]) is ImuSample:
            n_imu += 1
            if n_imu == BLOCK:
                blocks.append((i0, i + 1, n_imu))
                i0, n_imu = i + 1, 0
    return blocks


def _estimator_after_alignment(mode: str, samples: list[Any]) -> tuple[Estimator, int]:
    est = Estimator(NavConfig(mode=mode))  # type: ignore[arg-type]
    i = 0
    while est.phase != "nav":
        est.update(samples[i])
        i += 1
    return est, i


def _runner_calling(fn: Callable[[Any], Any], samples: list[Any]) -> Callable[[int, int], None]:
    """Blocks of ``fn(sample)``: ``Estimator.update`` (the filter alone) or ``Estimator.step`` (a
    NavSolution after every IMU step)."""
    def run(a: int, b: int) -> None:
        for k in range(a, b):
            fn(samples[k])
    return run


def _runner_solution_50hz(est: Estimator, samples: list[Any]) -> Callable[[int, int], None]:
    """The service's case: every sample fused, a NavSolution at every fourth IMU step (50 Hz of 200 Hz)."""
    update, solution = est.update, est.solution
    n = [0]

    def run(a: int, b: int) -> None:
        m = n[0]
        for k in range(a, b):
            if update(samples[k]):
                m += 1
                if m == 4:
                    m = 0
                    solution()
        n[0] = m
    return run


def _runner_imu_alone(est: Estimator, samples: list[Any],
                      blocks: list[tuple[int, int, int]]) -> Callable[[int, int], None]:
    """The estimator fed each block's IMU samples alone (its baro samples and fixes left out): the IMU
    step's own cost, the per-sample work that no aiding rate changes (Tilt, the INS, the history, the
    input checks). Without aiding the channel coasts; the bench flight is too short for it to run away."""
    update = est.update
    imu = {(a, b): [s for s in samples[a:b] if type(s) is ImuSample] for a, b, _ in blocks}

    def run(a: int, b: int) -> None:
        for s in imu[(a, b)]:
            update(s)
    return run


def _imu_time_before(samples: list[Any], start: int) -> float:
    return next((s.t_s for s in reversed(samples[:start]) if type(s) is ImuSample), samples[0].t_s)


def _runner_filterpy(samples: list[Any], start: int) -> Callable[[int, int], None] | None:
    """The same 3-state vertical filter [h, v, accel bias] with FilterPy: predict with the measured
    up acceleration as control input each IMU sample, update with baro and GPS altitude."""
    try:
        from filterpy.kalman import KalmanFilter
    except ImportError:
        return None
    kf = KalmanFilter(dim_x=3, dim_z=1, dim_u=1)
    kf.x = np.array([[100.0], [0.0], [0.0]])
    kf.P = np.diag([1.0, 0.01, 1e-6])
    kf.H = np.array([[1.0, 0.0, 0.0]])
    kf.R = np.array([[0.25]])
    dt = 1.0 / 200.0
    kf.F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    kf.B = np.array([[0.5 * dt * dt], [dt], [0.0]])
    kf.Q = np.diag([1e-9, 2.5e-5 * dt, 1e-10 * dt])
    tilt = Tilt(10.0, 0.5)
    g = normal_gravity_mps2(math.radians(45.0), 100.0)
    u = np.zeros((1, 1))
    r_baro = np.array([[0.25]])
    r_gps = np.array([[0.09]])
    t_prev = [_imu_time_before(samples, start)]

    def run(a: int, b: int) -> None:
        for k in range(a, b):
            s = samples[k]
            kind = type(s)
            if kind is ImuSample:
                d = s.t_s - t_prev[0]
                t_prev[0] = s.t_s
                f_d = tilt.step(s.ax_mps2, s.ay_mps2, s.az_mps2, s.gx_radps, s.gy_radps, s.gz_radps, d)
                u[0, 0] = -f_d - g
                kf.predict(u=u)
            elif kind is BaroSample:
                kf.update(np.array([[s.alt_m]]), R=r_baro)
            elif s.valid:
                kf.update(np.array([[s.alt_msl_m]]), R=r_gps)
    return run


def runner_floor(samples: list[Any], start: int, st: list[float] | None = None) -> Callable[[int, int], None]:
    """The arithmetic floor: the estimator's own float operations with every value a local and nothing
    else. Per IMU sample the tilt's integration, accelerometer correction and normalisation and the
    vertical propagation; per baro sample and per GPS fix the covariance propagation (Φ P Φᵀ + Q on the
    10 entries of the 4-state P) and the scalar updates (P Hᵀ, S, K, the Joseph form's 10 entries, the
    state's correction: baro H = [1, 0, 0, -1], GPS altitude and velocity). No checks, no gating, no
    history, no objects: what CPython takes for the numbers alone, beside which a per-sample target
    can be judged on any host. (The propagation and the Joseph entries are VerticalChannel's, written again
    on locals on purpose: calling them would measure the calls the floor leaves out.) ``st``: a list that
    holds the state between blocks (tilt, h, v, â, b̂, the previous IMU time, then P's 10 entries), for a
    caller that wants to look at it."""
    g0 = normal_gravity_mps2(math.radians(45.0), 100.0)
    d = 1.0 / 50.0
    a00, a02, a10, a12, a22, a33 = 1.0 + 0.5e-6 * d * d, 0.5 * d * d, 1e-6 * d, d, 1.0, 0.9999
    q00, q01, q11, q22, q33 = 1e-9, 1e-8, 1e-6, 1e-9, 1e-6
    if st is None:
        st = []
    st[:] = [0.0, 0.0, 1.0, 100.0, 0.0, 0.0, 0.0, _imu_time_before(samples, start),
             1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 1e-6, 0.0, 1.0]

    def propagate(p: list[float]) -> list[float]:
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
        m00 = a00 * p00 + d * p01 + a02 * p02
        m01 = a00 * p01 + d * p11 + a02 * p12
        m02 = a00 * p02 + d * p12 + a02 * p22
        m10 = a10 * p00 + a00 * p01 + a12 * p02
        m11 = a10 * p01 + a00 * p11 + a12 * p12
        m12 = a10 * p02 + a00 * p12 + a12 * p22
        m03 = a00 * p03 + d * p13 + a02 * p23
        m13 = a10 * p03 + a00 * p13 + a12 * p23
        return [m00 * a00 + m01 * d + m02 * a02 + q00, m00 * a10 + m01 * a00 + m02 * a12 + q01, m02 * a22,
                m03 * a33, m10 * a10 + m11 * a00 + m12 * a12 + q11, m12 * a22, m13 * a33, p22 * a22 * a22 + q22,
                p23 * a22 * a33, p33 * a33 * a33 + q33]

    def joseph(p: list[float], c0: float, c1: float, c2: float, c3: float, s: float) -> list[float]:
        k0, k1, k2, k3 = c0 / s, c1 / s, c2 / s, c3 / s
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
        return [p00 - 2.0 * k0 * c0 + s * k0 * k0, p01 - k0 * c1 - c0 * k1 + s * k0 * k1,
                p02 - k0 * c2 - c0 * k2 + s * k0 * k2, p03 - k0 * c3 - c0 * k3 + s * k0 * k3,
                p11 - 2.0 * k1 * c1 + s * k1 * k1, p12 - k1 * c2 - c1 * k2 + s * k1 * k2,
                p13 - k1 * c3 - c1 * k3 + s * k1 * k3, p22 - 2.0 * k2 * c2 + s * k2 * k2,
                p23 - k2 * c3 - c2 * k3 + s * k2 * k3, p33 - 2.0 * k3 * c3 + s * k3 * k3, k0, k1, k2, k3]

    def run(a: int, b: int) -> None:
        dx, dy, dz, h, v, ab, bb, t_prev = st[:8]
        p = st[8:]
        for i in range(a, b):
            s = samples[i]
            kind = type(s)
            if kind is ImuSample:
                t = s.t_s
                dt = t - t_prev
                t_prev = t
                ax, ay, az = s.ax_mps2, s.ay_mps2, s.az_mps2
                wx, wy, wz = s.gx_radps, s.gy_radps, s.gz_radps
                ex = dx + (dy * wz - dz * wy) * dt
                ey = dy + (dz * wx - dx * wz) * dt
                ez = dz + (dx * wy - dy * wx) * dt
                k = 0.1 * dt
                inv = 1.0 / sqrt(ax * ax + ay * ay + az * az)
                ex += k * (-ax * inv - ex)
                ey += k * (-ay * inv - ey)
                ez += k * (-az * inv - ez)
                inv = 1.0 / sqrt(ex * ex + ey * ey + ez * ez)
                dx, dy, dz = ex * inv, ey * inv, ez * inv
                acc = -(dx * ax + dy * ay + dz * az) - g0 * (1.0 - 3.1e-7 * h + 7e-14 * h * h) - ab
                v_new = v + acc * dt
                h = h + 0.5 * (v + v_new) * dt
                v = v_new
            elif kind is BaroSample:
                nu = h - (s.alt_m - bb)
                p = propagate(p)
                p00, p01, p02, p03, _, _, p13, _, p23, p33 = p
                *p, k0, k1, k2, k3 = joseph(p, p00 - p03, p01 - p13, p02 - p23, p03 - p33, p00 - 2.0 * p03 + p33
                                            + 0.25)
                h, v, ab, bb = h - k0 * nu, v - k1 * nu, ab + k2 * nu, bb + k3 * nu
            elif s.valid:
                nu = h - s.alt_msl_m
                p = propagate(p)
                *p, k0, k1, k2, k3 = joseph(p, p[0], p[1], p[2], p[3], p[0] + 0.09)
                h, v, ab, bb = h - k0 * nu, v - k1 * nu, ab + k2 * nu, bb + k3 * nu
                nu = v + s.vz_down_mps
                *p, k0, k1, k2, k3 = joseph(p, p[1], p[4], p[5], p[6], p[4] + 0.01)
                h, v, ab, bb = h - k0 * nu, v - k1 * nu, ab + k2 * nu, bb + k3 * nu
        st[:] = [dx, dy, dz, h, v, ab, bb, t_prev, *p]
    return run


def runner_solutions(st: list[float], blocks: list[tuple[int, int, int]]) -> Callable[[int, int], None]:
    """What a NavSolution at every fourth IMU sample (the service's 50 Hz) adds to the floor at the least:
    per solution its two 1σ (square roots), roll and pitch (atan2, asin) and the object with its 22
    fields, built as :meth:`Estimator.solution` builds it, from the floor's state ``st`` (see
    :func:`runner_floor`). The floor with its solutions, block by block, is the floor of the service's
    case; timed apart from the floor, which stays the numbers alone."""
    new = BUILDERS[NavSolution]
    per_block = {(a, b): n // 4 for a, b, n in blocks}

    def run(a: int, b: int) -> None:
        dx, dy, dz, h, v, ab, bb, t = st[:8]
        p00, p11 = st[8], st[12]
        for _ in range(per_block[(a, b)]):
            new(t, h, -v, sqrt(p00), sqrt(p11), "tanh", "nav", True, ab, bb, h - bb, 45.0, 10.0, atan2(dy, dz),
                asin(-dx), 0.0, 0.0, 0.0, 0.0, 0, 0, False)
    return run


def run_nav(seconds: float = 600.0) -> dict[str, Any]:
    """Every contender over the same samples, block by block in turn: block j of FilterPy, of the floor and
    of each mode's three cases, then block j + 1, each block's order rotated by one place. This host's speed
    moves by half within minutes; taken in turn, a slow spell slows every contender alike, and the ratios
    are the medians of per-block ratios."""
    samples = make_samples(seconds)
    n_imu = sum(1 for s in samples if type(s) is ImuSample)
    runners: dict[tuple[str, str], Callable[[int, int], None]] = {}
    start = 0
    for mode in MODES:
        for case in ("update", "at_50hz", "every"):
            est, start = _estimator_after_alignment(mode, samples)
            runners[(mode, case)] = (_runner_solution_50hz(est, samples) if case == "at_50hz" else
                                     _runner_calling(est.update if case == "update" else est.step, samples))
    fp = _runner_filterpy(samples, start)
    if fp is not None:
        runners[("filterpy", "")] = fp
    floor_state: list[float] = []
    runners[("floor", "")] = runner_floor(samples, start, floor_state)
    blocks = _blocks(samples, start)
    runners[("solutions", "")] = runner_solutions(floor_state, blocks)
    est_imu, _ = _estimator_after_alignment(NavConfig().mode, samples)
    runners[("imu_step", "")] = _runner_imu_alone(est_imu, samples, blocks)
    per: dict[tuple[str, str], list[float]] = {key: [] for key in runners}
    clock = time.perf_counter_ns
    order = list(runners.items())
    for j, (a, b, n) in enumerate(blocks):
        # block j starts at contender j (mod their number): the first to run after another's block finds the
        # caches and the branch predictor the other left (0.1-0.2 µs per sample here, in the same order every
        # block it fell on the first mode alone); rotated, every contender takes every place equally often
        r = j % len(order)
        for key, run in order[r:] + order[:r]:
            t0 = clock()
            run(a, b)
            per[key].append((clock() - t0) / 1000.0 / n)

    def med(key: tuple[str, str]) -> float:
        return round(statistics.median(per[key]), 3)

    def ratio(num: tuple[str, str], den: tuple[str, str]) -> float:
        return round(statistics.median(x / y for x, y in zip(per[num], per[den], strict=True)), 2)

    res: dict[str, Any] = {"imu_samples": n_imu, "rates_hz": {"imu": 200, "baro": 50, "gps": 10},
                           "block_imu_samples": BLOCK, "blocks": len(blocks), "interleaved": True, "modes": {}}
    for mode in MODES:
        res["modes"][mode] = {
            "update_us_per_imu_sample": med((mode, "update")),
            "step_with_solution_us_per_imu_sample": med((mode, "every")),
            # the service builds a NavSolution at its output rate (≤ 50 Hz), not at every IMU sample
            "update_plus_solution_at_50hz_us": med((mode, "at_50hz")),
            "update_over_floor": ratio((mode, "update"), ("floor", "")),
        }
    res["floor_us_per_imu_sample"] = med(("floor", ""))
    # the floor of the service's case: the floor's block and its block of 50 Hz solutions, summed block by block
    res["floor_with_solution_at_50hz_us"] = round(statistics.median(
        x + y for x, y in zip(per[("floor", "")], per[("solutions", "")], strict=True)), 3)
    # what the aiding leaves to the rest: the IMU step alone against the floor's whole per-sample work
    res["imu_step_alone_us_per_imu_sample"] = med(("imu_step", ""))
    res["imu_step_alone_over_floor"] = ratio(("imu_step", ""), ("floor", ""))
    res["imu_step_alone_repairs"] = sum(est_imu.counters[k] for k in ("state_repairs", "cov_repairs", "exceptions"))
    res["filterpy_us_per_imu_sample"] = med(("filterpy", "")) if fp is not None else None
    if fp is not None:  # like for like: the filter's work per sample, no output object on either side
        res["speedup_vs_filterpy"] = {m: ratio(("filterpy", ""), (m, "update")) for m in MODES}
        res["floor_speedup_vs_filterpy"] = ratio(("filterpy", ""), ("floor", ""))
    # issue 27: the service's case (a NavSolution at 50 Hz) within 1.5 µs per IMU sample in every mode, and the
    # filter's own work at least 8 times quicker than FilterPy's in the same run
    res["targets"] = {"update_plus_solution_at_50hz_us": 1.5, "speedup_vs_filterpy": 8.0}
    return res


def _threads(pid: int) -> dict[str, tuple[float, int]]:
    """Each thread of a process: name -> (utime + stime in s, voluntary context switches = wake-ups)."""
    out: dict[str, tuple[float, int]] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir(f"/proc/{pid}/task"):
        base = f"/proc/{pid}/task/{tid}"
        try:
            with open(f"{base}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            with open(f"{base}/status") as fh:
                vcs = next(int(ln.split()[1]) for ln in fh if ln.startswith("voluntary_ctxt_switches"))
            with open(f"{base}/comm") as fh:
                name = "main" if tid == str(pid) else fh.read().strip()
        except (OSError, StopIteration):
            continue  # a thread that ended meanwhile
        out[name] = ((int(fields[11]) + int(fields[12])) / tick, vcs)
    return out


def virtual_cpu_percent(seconds: float = 60.0, config: str | None = None) -> float:
    """The same service and simulators on a virtual clock, back to back with no sleeping (the virtual
    harness the fault tests use): CPU per second of service time, in % of one core. What the code
    costs with warm caches; the difference to the real-time figure is the cost of waking up."""
    base = read_toml(config) if config else {}
    cfg = hconfig.from_dict({**base, "mavlink": {**base.get("mavlink", {}), "outputs": ["udpout:127.0.0.1:14599"]}},
                            config or "hilnav bench")
    svc = Service(cfg, sim=True)
    svc.open_virtual(VirtualClock())
    try:
        svc.advance_virtual(20.0)  # the alignment and the first fixes
        c0 = time.process_time()
        svc.advance_virtual(seconds)
        return round(100.0 * (time.process_time() - c0) / seconds, 2)
    finally:
        svc.close_virtual()


def run_service(seconds: float = 60.0, warmup_s: float = 15.0, config: str | None = None) -> dict[str, Any]:
    """``hilnav --sim`` at real time and default rates (IMU 200 Hz, baro ≈50 Hz, GPS 10 Hz, ALTITUDE
    20 Hz): CPU of the whole process, simulators included, over ``seconds`` after ``warmup_s`` (start-up
    imports and alignment excluded), per thread with its wake-ups per second; the service's own
    sample-time → MAVLink-datagram latency; and, over the same seconds, how late a bare 15 ms sleep in
    this process wakes up (the host's own scheduling floor under the latency figure). The run ends with
    SIGTERM, as systemd stops the service: how long that takes to exit is ``sigterm_stop_s``. ``config``:
    a configuration file for both runs (e.g. another ``[service] i2c_period_s``)."""
    # --duration only as a backstop: the measurement ends with SIGTERM
    cmd = [sys.executable, "-m", "hilnav", "--sim", "--duration", str(warmup_s + seconds + 60.0),
           "--mavlink", "udpout:127.0.0.1:14599", *(["--config", config] if config else [])]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    late_ms: list[float] = []
    probe_cpu_s: list[float] = []
    stop = threading.Event()

    def probe() -> None:
        c0 = time.thread_time()
        while not stop.is_set():
            t0 = time.monotonic()
            time.sleep(0.015)
            late_ms.append((time.monotonic() - t0 - 0.015) * 1000.0)
        probe_cpu_s.append(time.thread_time() - c0)

    try:
        time.sleep(warmup_s)
        a, w0 = _threads(p.pid), time.monotonic()
        prober = threading.Thread(target=probe, daemon=True)
        prober.start()
        time.sleep(seconds)
        b, w1 = _threads(p.pid), time.monotonic()
        stop.set()
        prober.join()
        t_term = time.monotonic()
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=60)
        stop_s = time.monotonic() - t_term
    finally:
        if p.poll() is None:
            p.kill()
    wall = w1 - w0
    threads = {name: {"cpu_percent": round(100.0 * (b[name][0] - a[name][0]) / wall, 2),
                      "wakeups_per_s": round((b[name][1] - a[name][1]) / wall, 1)}
               for name in b if name in a}
    m = re.search(r"latency sample→MAVLink: median ([\d.]+) ms, p99 ([\d.]+) ms \((\d+)\)", out)
    # the steady state: from 10 s after the first datagram (the start does its one-off work on the loop)
    ms = re.search(r"latency sample→MAVLink from [\d.]+ s after the first datagram: median ([\d.]+) ms, "
                   r"p99 ([\d.]+) ms, max ([\d.]+) ms \((\d+)\)", out)
    return {
        "seconds": seconds,
        "cpu_percent_of_one_core": round(sum(t["cpu_percent"] for t in threads.values()), 2),
        "threads": threads,
        "virtual_clock_cpu_percent": virtual_cpu_percent(config=config),
        "config": config,
        "latency_median_ms": float(ms.group(1)) if ms else None,
        "latency_p99_ms": float(ms.group(2)) if ms else None,
        "latency_max_ms": float(ms.group(3)) if ms else None,
        "latency_samples": int(ms.group(4)) if ms else 0,
        # the whole run, the start included
        "latency_whole_run_median_ms": float(m.group(1)) if m else None,
        "latency_whole_run_p99_ms": float(m.group(2)) if m else None,
        # SIGTERM to exit: workers joined, the last samples fused, recording closed, counters logged
        "sigterm_stop_s": round(stop_s, 3),
        "sigterm_exit_status": p.returncode,
        "host_sleep_15ms_late_p99_ms": round(float(np.percentile(late_ms, 99)), 2) if late_ms else None,
        # the same bare loop's own CPU: what ~65 wake-ups a second cost on this host, doing nothing else
        "host_sleep_15ms_loop_cpu_percent": round(100.0 * sum(probe_cpu_s) / wall, 2),
        "host_sleep_15ms_late_max_ms": round(max(late_ms, default=math.nan), 2),
        "targets": {"cpu_percent_of_one_core": 5.0, "latency_p99_ms": 5.0},
    }


#: a target's standing in one run: reached; not reached, with the floor measured beside it on the right side
#: of the target (work left); not reached, and the floor itself on the wrong side (out of reach of this
#: design on this host, whatever the code around the floor's work does)
MET, OPEN, BEYOND_FLOOR = "met", "open", "beyond the floor"


def _verdict(what: str, measured: Any, target: float, floor: Any, lower_is_better: bool,
             floor_is: str) -> dict[str, Any] | None:
    if measured is None:
        return None
    if lower_is_better:
        met = measured <= target
        beyond = floor is not None and floor > target
    else:
        met = measured >= target
        beyond = floor is not None and floor < target
    return {"what": what, "measured": measured, "target": target, "floor": floor, "floor_is": floor_is,
            "lower_is_better": lower_is_better, "status": MET if met else BEYOND_FLOOR if beyond else OPEN}


def verdicts(out: dict[str, Any]) -> list[dict[str, Any]]:
    """Every target of ``hilnav bench``'s figures (the sections present), each with the floor (a cost)
    or ceiling (a speed) the same run measured beside it and its status: :data:`MET`, :data:`OPEN`
    (the floor leaves room) or :data:`BEYOND_FLOOR` (the floor itself misses the target). The worst mode
    stands for the estimator; a floor is None where the run has none."""
    v: list[dict[str, Any] | None] = []
    nav = out.get("nav")
    if nav:
        t = nav["targets"]
        modes = nav["modes"].values()
        # a bench.json before the floor with its solutions has only the floor alone
        cost_floor = ((nav["floor_with_solution_at_50hz_us"], "the arithmetic floor with a NavSolution at 50 Hz")
                      if "floor_with_solution_at_50hz_us" in nav else
                      (nav.get("floor_us_per_imu_sample"), "the arithmetic floor, no NavSolution"))
        v.append(_verdict("nav: µs per IMU sample with a NavSolution at 50 Hz, worst mode",
                          max(m["update_plus_solution_at_50hz_us"] for m in modes),
                          t["update_plus_solution_at_50hz_us"], cost_floor[0], True, cost_floor[1]))
        if nav.get("speedup_vs_filterpy"):
            v.append(_verdict("nav: times faster than FilterPy, worst mode", min(nav["speedup_vs_filterpy"].values()),
                              t["speedup_vs_filterpy"], nav.get("floor_speedup_vs_filterpy"), False,
                              "the arithmetic floor against FilterPy"))
    st = out.get("study")
    if st:
        floors = [x for x in (st.get("floor_wall_s"), st.get("parallel_floor_s")) if x is not None]
        v.append(_verdict("study: wall s of montecarlo --runs 100 on every core", st["wall_s"], st["budget_s"],
                          max(floors) if floors else None, True,
                          "the larger of the study at 2 runs and its one-process time over the cores' speedup"))
    rp = out.get("replay")
    if rp:
        rec = rp.get("hilnav_recording")
        if rec:
            v.append(_verdict("replay: own recording, × real time", rec["replay_x"], rec["target_x"],
                              rec.get("replay_floor_x"), False, "the arithmetic floor over the same samples"))
            if "target_all_modes_x" in rec:
                v.append(_verdict("replay: own recording, all four modes, × real time", rec["replay_all_modes_x"],
                                  rec["target_all_modes_x"], rec.get("replay_all_modes_floor_x"), False,
                                  "four floors over the same worker processes"))
        for key, label, ceiling, floor_is in (("dataflash", "the DataFlash log", None, "none measured"),
                                              ("ulog", "the PX4 ULog", "library_parse_x", "pyulog's parse alone")):
            r = rp.get(key)
            if r:
                v.append(_verdict(f"replay: {label}, parsing included, × real time", r["replay_x"],
                                  r["target_x"], r.get(ceiling) if ceiling else None, False, floor_is))
    sv = out.get("service")
    if sv:
        t = sv["targets"]
        floor_cpu = (None if sv.get("virtual_clock_cpu_percent") is None else
                     sv["virtual_clock_cpu_percent"] + sv.get("host_sleep_15ms_loop_cpu_percent", 0.0))
        v.append(_verdict("service: % of one core at real time, simulators included",
                          sv["cpu_percent_of_one_core"], t["cpu_percent_of_one_core"], floor_cpu, True,
                          "the same work on a virtual clock plus a bare sleep loop's wake-ups"))
        v.append(_verdict("service: p99 latency sample to datagram, ms", sv["latency_p99_ms"], t["latency_p99_ms"],
                          sv.get("host_sleep_15ms_late_p99_ms"), True, "how late a bare sleep wakes, p99"))
    return [x for x in v if x is not None]
