"""Benchmark of the study (called by ``hilnav bench``): the default SPEC §7 scenario, all rows, timed.

The budget (issue 3): 100 runs of the 600 s scenario for the default rows in at most 10 s of wall time
on a 2-core x86 machine, i.e. one VerticalChannel batch of 6 × 100 elements stepped 60 000 times, plus
the exact optimum row and the exact covariances of the linear rows (hilnav.study.exact).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from hilnav.study.runner import run_study
from hilnav.study.scenario import Scenario

BUDGET_S = 10.0


def run(runs: int = 100, duration_s: float | None = None) -> dict[str, Any]:
    """Time one study; returns the figures of the benchmark (wall time, batch size, steps per second)."""
    scen = Scenario(runs=runs)
    if duration_s is not None:
        profile = dataclasses.replace(scen.profile, duration_s=duration_s)
        outages = tuple(w for w in scen.outages if w[1] <= duration_s)
        scen = dataclasses.replace(scen, profile=profile, outages=outages, settle_s=min(scen.settle_s,
                                                                                          duration_s / 2))
    started = time.perf_counter()
    res = run_study(scen)
    wall_s = time.perf_counter() - started
    steps = round(scen.profile.duration_s * scen.rates.imu_hz)
    batch = len(scen.rows) * scen.runs
    budget_s = BUDGET_S * (runs / 100) * (scen.profile.duration_s / 600.0)
    return {
        "name": "montecarlo",
        "what": f"{scen.runs} runs x {len(scen.rows)} rows, {scen.profile.duration_s:g} s at "
                f"{scen.rates.imu_hz:g} Hz (one batch of {batch})",
        "runs": scen.runs,
        "rows": len(scen.rows),
        "batch_elements": batch,
        "imu_steps": steps,
        "wall_s": wall_s,
        "element_steps_per_s": batch * steps / wall_s,
        "budget_s": budget_s,
        "within_budget": wall_s <= budget_s,
        "outage_alt_rms_m": {n: m["outage"]["altitude_m"]["rms"] if m["outage"] else None
                             for n, m in res.summary().items()},
    }
