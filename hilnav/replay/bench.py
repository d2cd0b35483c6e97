"""Replay speed: ``hilnav replay --bench`` and :func:`run` for ``hilnav bench``.

Figures (times real time: log duration over the best of three runs' CPU time on this machine, but
for the figure over worker processes, whose CPU time is theirs: wall time there):

- ``hilnav_recording``: a 200 Hz IMU / 20 Hz baro / 10 Hz GPS run of ``duration_s`` with the
  service's solutions, recorded with :class:`Recorder`; ``read_x`` is reading it back, ``replay_x``
  reading + the estimator in one mode (the service's), ``replay_all_modes_x`` all four modes with
  ``replay_all_modes_jobs`` worker processes (``hilnav replay --mode all``'s default, the cores
  available; wall time), ``replay_all_modes_jobs1_x`` all four in this process (``--jobs 1``),
  ``replay_output_20hz_x`` one mode keeping solutions at 20 Hz (``--output-hz 20``). Given the
  arithmetic floor (``floor``: :func:`hilnav.bench.runner_floor`, the estimator's float operations on
  locals and nothing else), the same run also gives what these figures would be if the estimator cost
  only that: ``replay_floor_x`` (reading + the floor over the recording's samples, best CPU of three)
  and ``replay_all_modes_floor_x`` (reading + four floors over the same worker processes, wall time,
  pool start included): the ceilings a per-sample Python estimator can reach on this host, to judge
  ``target_x`` and ``target_all_modes_x`` by.
- ``dataflash`` / ``ulog``: the shared logs when present (``$HILNAV_DATA``, else ``../shared/data``),
  import (parsing) + one mode, and import alone; for the ULog also pyulog's parse of the topics alone
  (``library_parse_x``), the part of the import no code of hilnav's can shorten: the ceiling of its
  ``replay_x`` on this host. These take the best CPU time of five rounds, each round one call of each
  in turn, so that a figure and its ceiling come from the same spells of the host.

:func:`synthetic_samples` is the short simulated run of the round-trip test as well.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.atmosphere import isa_pressure_pa, normal_gravity_mps2
from hilnav.logdata import Sample, merge
from hilnav.nav import Estimator, NavConfig
from hilnav.nav.config import MODES
from hilnav.parallel import Engine, default_jobs, run_units
from hilnav.replay.detect import load_log
from hilnav.replay.record import Recorder
from hilnav.replay.run import ReplaySettings, replay
from hilnav.replay.ulog import parse_ulog
from hilnav.samples import FIX_3D, BaroSample, GpsFix, ImuSample, NavSolution

# the shared flight logs: $HILNAV_DATA, else ../shared/data beside a source checkout
SHARED_DATA = Path(os.environ.get("HILNAV_DATA", str(Path(__file__).resolve().parents[3] / "shared" / "data")))


def synthetic_samples(
    duration_s: float = 60.0,
    imu_hz: float = 200.0,
    baro_hz: float = 20.0,
    gps_hz: float = 10.0,
    seed: int = 1,
    alt0_m: float = 500.0,
    lat_deg: float = 45.0,
) -> list[Sample]:
    """A still start (alignment) then a climb and a descent, with seeded sensor noise.

    Vertical profile: 15 s still, +1 m/s² for 2 s, 10 s at 2 m/s up, -1 m/s² for 2 s, hover,
    then the same downwards; level attitude. IMU noise 0.05 m/s² / 1e-3 rad/s, baro 0.3 m, GPS
    0.3 m / 0.05 m/s (with vertical velocity, as UBX NAV-PVT gives it).
    """
    rng = np.random.default_rng(seed)
    n = round(duration_s * imu_hz)
    dt = 1.0 / imu_hz
    t = np.arange(n) * dt
    a_up = np.zeros(n)
    for start, length, pulse in ((15.0, 2.0, 1.0), (27.0, 2.0, -1.0), (35.0, 2.0, -1.0), (47.0, 2.0, 1.0)):
        a_up[(t >= start) & (t < start + length)] = pulse
    v_up = np.concatenate(([0.0], np.cumsum(a_up[:-1]) * dt))
    h = alt0_m + np.concatenate(([0.0], np.cumsum(v_up[:-1]) * dt))
    lat = math.radians(lat_deg)
    g = np.array([normal_gravity_mps2(lat, float(x)) for x in h[:: max(1, int(imu_hz))]])
    g = np.repeat(g, max(1, int(imu_hz)))[:n]
    acc = rng.normal(0.0, 0.05, (n, 3))
    acc[:, 2] += -(g + a_up)  # FRD, level: f_D = a_D - g = -(a_up + g)
    gyr = rng.normal(0.0, 1e-3, (n, 3))
    rows = np.column_stack([t, acc, gyr]).tolist()
    imu = [ImuSample(r[0], r[1], r[2], r[3], r[4], r[5], r[6], 30.0) for r in rows]
    baro: list[Sample] = []
    step = round(imu_hz / baro_hz)
    for i in range(0, n, step):
        alt = float(h[i] + rng.normal(0.0, 0.3))
        p = isa_pressure_pa(alt)
        baro.append(BaroSample(float(t[i]) + 0.001, p, 25.0, alt))
    gps: list[Sample] = []
    step = round(imu_hz / gps_hz)
    # the baro's datum is ISA and the GPS's AMSL: offset them as on a real vehicle (learned in flight)
    for i in range(0, n, step):
        gps.append(
            GpsFix(
                float(t[i]) + 0.002, FIX_3D, lat_deg, 10.0, float(h[i] + 35.0 + rng.normal(0.0, 0.3)),
                0.0, 0.0, float(-v_up[i] + rng.normal(0.0, 0.05)), 12, 0.8, 1.2, 0.3, 0.05,
            )
        )
    return merge(imu, baro, gps)


def record_run(
    directory: str | Path, samples: list[Sample], cfg: NavConfig, batch_s: float = 0.1, **recorder_kw: Any
) -> int:
    """Feed samples to an Estimator as the service does and record samples and solutions.

    Like the service, samples come in batches (``batch_s`` of sample time, as one I2C loop hands
    them over); after each batch the newest solution is recorded, taken right after its IMU step
    (before a later baro or GPS sample of the batch is fused). ``batch_s = 0`` records one after
    every IMU sample. The recorder's clock is the sample time (a virtual clock). Returns the
    number of solutions recorded.
    """
    clock_t = [samples[0].t_s if samples else 0.0]
    est = Estimator(cfg)
    n = 0
    batch_end = -math.inf
    pending = False  # an IMU step whose solution has not been taken yet
    sol: NavSolution | None = None
    with Recorder(directory, clock=lambda: clock_t[0], meta={"nav_mode": cfg.mode}, **recorder_kw) as rec:
        for s in samples:
            if s.t_s >= batch_end:
                if pending:
                    sol = est.solution()
                    pending = False
                if sol is not None:
                    rec.write(sol)
                    n += 1
                    sol = None
                batch_end = s.t_s + batch_s
            clock_t[0] = s.t_s
            rec.write(s)
            if pending and type(s) is not ImuSample:
                sol = est.solution()
                pending = False
            if est.update(s):
                pending = True
                if batch_s <= 0:
                    rec.write(est.solution())
                    n += 1
                    pending = False
        if pending:
            sol = est.solution()
        if sol is not None:
            rec.write(sol)
            n += 1
    return n


def _time(fn: Any, repeat: int = 3) -> tuple[float, Any]:
    """Best CPU time of this process over ``repeat`` calls, and the last call's result.

    CPU rather than wall time: on a shared machine the wall clock also counts the other processes'
    turns; a replay is single-threaded and never waits for I/O beyond reading one file.
    """
    return _time_in_turn([fn], rounds=repeat)[0]


def _time_in_turn(fns: Sequence[Callable[[], Any]], rounds: int = 5) -> list[tuple[float, Any]]:
    """Each of ``fns`` called once per round, in turn: each one's best CPU time over the rounds (CPU time:
    :func:`_time` says why) and its last result, every figure taken in the same spells of the host."""
    best = [math.inf] * len(fns)
    outs: list[Any] = [None] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            start = time.process_time()
            outs[i] = fn()
            best[i] = min(best[i], time.process_time() - start)
    return list(zip(best, outs, strict=True))


def _import_and_replay(path: Path, cfg: NavConfig, t_to_s: float | None) -> Any:
    """A log's import and its replay in one mode up to ``t_to_s``: what ``hilnav replay LOG`` does."""
    return replay(load_log(path), ReplaySettings(nav=cfg, t_to_s=t_to_s))


def _wall(fn: Any, repeat: int = 3) -> float:
    """Best wall time over ``repeat`` calls (for work done in other processes)."""
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


#: ``runner(samples, start)`` → ``run(a, b)``: :func:`hilnav.bench.runner_floor`'s signature
FloorRunner = Callable[[list[Any], int], Callable[[int, int], None]]
# the floor and the samples of the floor units running now: a forked worker inherits them (pickling
# 70 000 samples would cost more than the unit); a spawned worker finds none and its unit fails
_FLOOR: list[Any] = []


def _floor_unit(_: int) -> float:
    """One mode's worth of the arithmetic floor over the inherited samples: its CPU seconds."""
    if not _FLOOR:
        raise RuntimeError("the floor's samples are not in this worker (it was not forked from the bench)")
    floor, samples = _FLOOR
    start = time.process_time()
    floor(samples, 0)(0, len(samples))
    return time.process_time() - start


def floor_figures(floor: FloorRunner, samples: list[Any], duration_s: float, read_s: float, jobs: int,
                  modes: int) -> dict[str, Any]:
    """The replay figures' ceilings on this host: reading + the floor for one mode (best CPU of three),
    and reading + ``modes`` floors run as ``modes`` units over ``jobs`` processes (best wall of three,
    the pool's start included, as ``replay --mode all`` pays it). None for the latter where the workers
    are not forked (they would not have the samples)."""
    one_s, _ = _time(lambda: floor(samples, 0)(0, len(samples)))
    out: dict[str, Any] = {"floor_s": one_s, "replay_floor_x": duration_s / (read_s + one_s),
                           "all_modes_floor_s": None, "replay_all_modes_floor_x": None}
    _FLOOR[:] = [floor, samples]
    try:
        outcomes: list[Any] = []

        def every_mode() -> None:
            outcomes[:] = run_units(_floor_unit, list(range(modes)), Engine(jobs=jobs))

        all_s = _wall(every_mode)
    finally:
        _FLOOR.clear()
    if all(o.ok for o in outcomes):
        out["all_modes_floor_s"] = all_s
        out["replay_all_modes_floor_x"] = duration_s / (read_s + all_s)
    return out


def run(duration_s: float = 300.0, data_dir: str | Path | None = None, jobs: int | None = None,
        floor: FloorRunner | None = None) -> dict[str, Any]:
    """The speed figures described in the module docstring, as a dict; ``jobs`` worker processes for
    the modes of the all-modes figure (default: the cores available); ``floor``: the arithmetic floor,
    for the ceilings beside the figures (none without it)."""
    out: dict[str, Any] = {}
    cfg = NavConfig()
    jobs = jobs or default_jobs()
    samples = synthetic_samples(duration_s=duration_s)
    every_mode = ReplaySettings(nav=cfg, modes=tuple(MODES))
    with tempfile.TemporaryDirectory(prefix="hilnav-bench-") as tmp:
        record_run(tmp, samples, cfg)
        size = sum(p.stat().st_size for p in Path(tmp).iterdir())
        read_s, log = _time(lambda: load_log(tmp))
        one_s, _ = _time(lambda: replay(load_log(tmp), ReplaySettings(nav=cfg)))
        all_s = _wall(lambda: replay(load_log(tmp), every_mode, Engine(jobs=jobs)))
        all1_s, _ = _time(lambda: replay(load_log(tmp), every_mode, Engine(jobs=1)))
        dec_s, _ = _time(lambda: replay(load_log(tmp), ReplaySettings(nav=cfg, output_hz=20.0)))
        out["hilnav_recording"] = {
            "duration_s": duration_s,
            "imu_hz": 200.0,
            "bytes": size,
            "samples": len(log.samples),
            "read_s": read_s,
            "read_x": duration_s / read_s,
            "replay_s": one_s,
            "replay_x": duration_s / one_s,
            "replay_all_modes_x": duration_s / all_s,
            "replay_all_modes_jobs": jobs,
            "replay_all_modes_jobs1_x": duration_s / all1_s,
            "replay_output_20hz_x": duration_s / dec_s,
            "target_x": 2000.0,  # issue 27
            "target_all_modes_x": 1000.0,
        }
        if floor is not None:
            out["hilnav_recording"].update(
                floor_figures(floor, list(log.samples), duration_s, read_s, jobs, len(MODES)))
    base = Path(data_dir) if data_dir is not None else SHARED_DATA
    for key, name, to_s in (("dataflash", "log171.bin", 215.0), ("ulog", "sample_px4_events.ulg", None)):
        path = base / name
        if not path.exists():
            out[key] = None
            continue
        # the import, the replay and (ULog) pyulog's parse alone in turn, round by round: this host's speed
        # moves by half within seconds, and figures taken one after the other would compare unlike spells
        timed: list[Callable[[], Any]] = [partial(load_log, path), partial(_import_and_replay, path, cfg, to_s)]
        if key == "ulog":
            timed.append(partial(parse_ulog, path))
        (parse_s, _), (total_s, res), *lib = _time_in_turn(timed)
        out[key] = {
            "file": str(path),
            "duration_s": res.duration_s,
            "parse_s": parse_s,
            "parse_x": res.duration_s / parse_s,
            "replay_s": total_s,
            "replay_x": res.duration_s / total_s,
            "target_x": 300.0,  # issue 27: parsing included
        }
        if lib:
            # pyulog's own parse of the topics alone: the ceiling of replay_x whatever hilnav's code does
            lib_s = lib[0][0]
            out[key].update(library_parse_s=lib_s, library_parse_x=res.duration_s / lib_s)
    return out


__all__ = ["record_run", "run", "synthetic_samples"]
