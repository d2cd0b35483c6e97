"""The throughput of the parallel units (``hilnav bench --what parallel``): Monte Carlo runs and
evaluated logs per second of wall time on an engine (hilnav.parallel), beside one process.

* ``montecarlo``: the default scenario (every row of the table), 400 runs — in one process (one
  batch) and on the engine (its rows cut in groups, hilnav.study.parts); units are runs.
* ``evaluate``: ``hilnav evaluate`` of the shared corpus (``$HILNAV_DATA``, else ../shared/data:
  flights/*.BIN and log171.bin) on the engine, a unit per log; absent without the corpus.
* ``cores``: what the host's cores give at once (:func:`core_speedup`): the yardstick the speedups are
  judged by, since a virtual machine's cores may share a physical core (two processes each at about
  half speed) and no cut of the work into units goes faster than they do.

Wall time, not CPU: what is measured is the use of several cores, so the figure depends on what else
the machine runs (the load average before and after is beside it).
"""

from __future__ import annotations

import os
import statistics
import time
from functools import partial
from typing import Any

import numpy as np

from hilnav.parallel import Engine, run_units
from hilnav.replay.bench import SHARED_DATA
from hilnav.replay.evaluate import EvalSettings
from hilnav.replay.vehicle import evaluate_source
from hilnav.study.parts import run_studies
from hilnav.study.scenario import Scenario


def corpus() -> list[str]:
    """The shared corpus's logs, sorted (empty when it is not here)."""
    flights = sorted(str(p) for p in (SHARED_DATA / "flights").glob("*.BIN"))
    extra = SHARED_DATA / "log171.bin"
    return flights + ([str(extra)] if extra.exists() else [])


def _load() -> float:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return float("nan")


#: iterations of the yardstick's loop: about 0.1-0.2 s of one core here, long beside a fork (milliseconds)
SPIN_N = 1_500_000


def _spin(n: int) -> tuple[float, float]:
    """A unit of pure-Python arithmetic (what the estimator and the study's event loop are made of):
    its start and end on the system-wide monotonic clock, so that units in other processes compare."""
    t0 = time.perf_counter()
    x = 0.0
    for i in range(n):
        x += i * 0.5
    return t0, time.perf_counter()


def core_speedup(jobs: int, rounds: int = 5, n: int = SPIN_N) -> dict[str, Any]:
    """How many times one process's work ``jobs`` local processes do at once on this host: per round, the
    loop alone in this process, then ``jobs`` copies at once on ``Engine(jobs)`` (timed inside the units,
    from the first start to the last end: the pool's start is not counted); the speedup is ``jobs`` × the
    time alone over the time together, the median of the rounds' (the host's speed moves within seconds,
    so each round compares two measurements a fraction of a second apart). ``jobs`` whole cores give
    ``jobs``; two virtual cores on one physical core give about 1.2. ``speedup`` is 1.0 for one job."""
    if jobs <= 1:
        return {"jobs": 1, "speedup": 1.0, "rounds": 0, "alone_s": None, "together_s": None}
    alone, together, ratios = [], [], []
    for _ in range(rounds):
        t0, t1 = _spin(n)
        outs = run_units(_spin, [n] * jobs, Engine(jobs=jobs))
        if not all(o.ok for o in outs):
            raise RuntimeError(f"the cores' yardstick failed in a worker: {[o.error for o in outs if not o.ok]}")
        span = max(o.value[1] for o in outs) - min(o.value[0] for o in outs)
        alone.append(t1 - t0)
        together.append(span)
        ratios.append(jobs * (t1 - t0) / span)
    return {"jobs": jobs, "speedup": round(statistics.median(ratios), 3), "rounds": rounds,
            "alone_s": round(statistics.median(alone), 4), "together_s": round(statistics.median(together), 4)}


def run(engine: Engine, runs: int = 400, logs: list[str] | None = None) -> dict[str, Any]:
    """The figures: ``jobs``, ``units_per_s`` (Monte Carlo runs per second on the engine) and the detail."""
    load_before = _load()
    scen = Scenario(runs=runs)
    t0 = time.perf_counter()
    (one,) = run_studies([scen], Engine(jobs=1))
    one_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    (par,) = run_studies([scen], engine)
    par_s = time.perf_counter() - t0
    same = one.ok and par.ok and one.value.summary() == par.value.summary() and all(
        np.array_equal(a, b) for a, b in zip(one.value.rms_over_runs(), par.value.rms_over_runs(), strict=True))
    out: dict[str, Any] = {
        "jobs": engine.jobs,
        "dask": engine.dask,
        "units_per_s": runs / par_s,
        "montecarlo": {"runs": runs, "rows": len(scen.rows), "one_process_s": one_s, "engine_s": par_s,
                       "runs_per_s_one_process": runs / one_s, "runs_per_s": runs / par_s,
                       "speedup": one_s / par_s, "bit_identical": bool(same)},
    }
    paths = corpus() if logs is None else logs
    if paths:
        t0 = time.perf_counter()
        done = run_units(partial(evaluate_source, settings=EvalSettings()), paths, engine)
        ev_s = time.perf_counter() - t0
        out["evaluate"] = {"logs": len(paths), "failed": sum(not o.ok for o in done), "engine_s": ev_s,
                           "logs_per_s": len(paths) / ev_s}
    if engine.dask is None:
        out["cores"] = core_speedup(engine.jobs)
    out["load_average_before_after"] = [load_before, _load()]
    return out


__all__ = ["SPIN_N", "core_speedup", "corpus", "run"]
