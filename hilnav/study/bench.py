"""Benchmark of the study (called by ``hilnav bench``): the default SPEC §7 scenario, all rows, timed
as ``hilnav montecarlo`` runs it: on every local core (hilnav.study.parts), and in one process beside it.

The target (issue 27): 100 runs of the 600 s scenario for the default rows (VerticalChannel batches of
6 × 100 elements stepped 60 000 times, plus the exact optimum row and the exact covariances of the
linear rows, hilnav.study.exact) in at most 2.5 s of wall time on a 2-core x86 machine using both cores.

Beside it, the same study at :data:`FLOOR_RUNS` runs (the fewest a study takes), cut and run the same way
on the same cores (``floor_wall_s``): the study's fixed cost, the event schedule's numpy calls and the
Python around them on batches of a few elements. Every unit steps the whole profile whatever its batch
holds, so no number of runs takes less: this batch design's floor on this host, measured in the same
run as the figure it bounds (a target under it needs fewer calls per event, not less work per run).

And beside both, what this host's cores give at once (``cores``, measured by the caller's yardstick,
hilnav.parallelbench.core_speedup, just before and after the timed studies): no cut of the study into
units takes less wall time than its work in one process over that speedup (``parallel_floor_s``). Two
virtual cores that share one physical core give about 1.2, not 2, and this host's give 1.06 to 2.0
within minutes: the budget is judged against the floor measured in the same run.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from typing import Any

from hilnav.parallel import Engine, default_jobs
from hilnav.study.parts import run_studies
from hilnav.study.scenario import Scenario

BUDGET_S = 2.5
#: the runs of the fixed-cost measurement: Scenario's least (a confidence interval needs two)
FLOOR_RUNS = 2


def _scenario(runs: int, duration_s: float | None) -> Scenario:
    scen = Scenario(runs=runs)
    if duration_s is None:
        return scen
    profile = dataclasses.replace(scen.profile, duration_s=duration_s)
    outages = tuple(w for w in scen.outages if w[1] <= duration_s)
    return dataclasses.replace(scen, profile=profile, outages=outages, settle_s=min(scen.settle_s, duration_s / 2))


def _timed(scen: Scenario, jobs: int) -> tuple[Any, float]:
    """The study's StudyStats on ``jobs`` local processes (pool start included) and its wall time."""
    started = time.perf_counter()
    (out,) = run_studies([scen], Engine(jobs=jobs))
    wall_s = time.perf_counter() - started
    if not out.ok:
        raise RuntimeError(f"the study of {scen.runs} runs failed on {jobs} processes: {out.error}")
    return out.value, wall_s


def _cores_floor(one_s: float, budget_s: float, before: dict[str, Any] | None,
                 after: dict[str, Any] | None) -> dict[str, Any]:
    """The cores' yardstick before and after the timed studies, their mean speedup, the wall time under
    which no cut of the one-process study's work goes on them, and whether the budget is under it."""
    if before is None or after is None:
        return {}
    speedup = statistics.mean([before["speedup"], after["speedup"]])
    floor_s = one_s / speedup
    return {"cores_before_after": [before, after], "core_speedup": speedup, "parallel_floor_s": floor_s,
            "budget_under_parallel_floor": budget_s < floor_s}


def run(runs: int = 100, duration_s: float | None = None,
        cores: Callable[[int], dict[str, Any]] | None = None) -> dict[str, Any]:
    """Time one study; returns the figures of the benchmark (wall time, batch size, steps per second,
    the fixed cost's floor and, with ``cores`` (a function of the number of jobs returning a dict with
    ``speedup``), the cores' floor)."""
    scen = _scenario(runs, duration_s)
    jobs = default_jobs()
    before = cores(jobs) if cores is not None else None
    one, one_s = _timed(scen, 1)
    res, wall_s = _timed(scen, jobs)
    after = cores(jobs) if cores is not None else None
    _, floor_s = _timed(_scenario(FLOOR_RUNS, duration_s), jobs)
    steps = round(scen.profile.duration_s * scen.rates.imu_hz)
    batch = len(scen.rows) * scen.runs
    budget_s = BUDGET_S * (runs / 100) * (scen.profile.duration_s / 600.0)
    return {
        "name": "montecarlo",
        "what": f"{scen.runs} runs x {len(scen.rows)} rows, {scen.profile.duration_s:g} s at "
                f"{scen.rates.imu_hz:g} Hz ({batch} batch elements) on {jobs} cores",
        "runs": scen.runs,
        "rows": len(scen.rows),
        "batch_elements": batch,
        "imu_steps": steps,
        "jobs": jobs,
        "wall_s": wall_s,
        "one_process_s": one_s,
        "bit_identical": one.summary() == res.summary(),
        "element_steps_per_s": batch * steps / wall_s,
        "budget_s": budget_s,
        "within_budget": wall_s <= budget_s,
        "floor_runs": FLOOR_RUNS,
        "floor_wall_s": floor_s,
        **_cores_floor(one_s, budget_s, before, after),
        "outage_alt_rms_m": {n: m["outage"]["altitude_m"]["rms"] if m["outage"] else None
                             for n, m in res.summary().items()},
    }
