"""Benchmark of the study (called by ``hilnav bench``): the default SPEC §7 scenario, all rows, timed
as ``hilnav montecarlo`` runs it: on every local core (hilnav.study.parts), and in one process beside it.

The target (issue 27): 100 runs of the 600 s scenario for the default rows (VerticalChannel batches of
6 × 100 elements stepped 60 000 times, plus the exact optimum row and the exact covariances of the
linear rows, hilnav.study.exact) in at most 2.5 s of wall time on a 2-core x86 machine using both cores.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from hilnav.parallel import Engine, default_jobs
from hilnav.study.parts import run_studies
from hilnav.study.scenario import Scenario

BUDGET_S = 2.5


def run(runs: int = 100, duration_s: float | None = None) -> dict[str, Any]:
    """Time one study; returns the figures of the benchmark (wall time, batch size, steps per second)."""
    scen = Scenario(runs=runs)
    if duration_s is not None:
        profile = dataclasses.replace(scen.profile, duration_s=duration_s)
        outages = tuple(w for w in scen.outages if w[1] <= duration_s)
        scen = dataclasses.replace(scen, profile=profile, outages=outages, settle_s=min(scen.settle_s,
                                                                                          duration_s / 2))
    jobs = default_jobs()
    started = time.perf_counter()
    (one,) = run_studies([scen], Engine(jobs=1))
    one_s = time.perf_counter() - started
    started = time.perf_counter()
    (out,) = run_studies([scen], Engine(jobs=jobs))
    wall_s = time.perf_counter() - started
    if not (one.ok and out.ok):
        raise RuntimeError(f"the study failed: {one.error or out.error}")
    res = out.value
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
        "bit_identical": one.value.summary() == res.summary(),
        "element_steps_per_s": batch * steps / wall_s,
        "budget_s": budget_s,
        "within_budget": wall_s <= budget_s,
        "outage_alt_rms_m": {n: m["outage"]["altitude_m"]["rms"] if m["outage"] else None
                             for n, m in res.summary().items()},
    }
