"""Studies split into parallel units: each scenario's runs cut into parts, the parts run on an engine
(:mod:`hilnav.parallel`) and put back side by side, bit for bit the result of the whole batch.

Why a part is the whole batch's slice: run j's draws are the j-th child of the seed and its row of the
one Latin hypercube of the study (hilnav.study.draws), and a batch element's arithmetic in the
VerticalChannel batch and the optimum filter is its own. One exception is kept out by construction: a
part of a single run makes the optimum filter's ``w @ accel_err`` a matrix–vector product, which BLAS
sums in another order (a difference of one ulp), so a part holds at least two runs
(:data:`MIN_PART_RUNS`) unless the study has one. tests/study/test_study_parts.py checks the identity
for several cuttings.

How many parts: enough to keep every local worker busy (the points of a sweep first, then their runs)
with parts of at least :data:`SPLIT_MIN_RUNS` runs (a smaller one costs more than it saves), and none
over :data:`MAX_PART_RUNS` runs, which bounds a worker's memory and lets a cluster balance the load.
The number of parts changes nothing in the result.

The stratified design (its eigenvectors) is computed here, once per scenario, and handed to the
parts: LAPACK's result depends in the last bit on the BLAS threads of the process (a Dask worker runs
with one), and the draws are built from it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np

from hilnav.parallel import Engine, Outcome, run_units
from hilnav.study.runner import StudyResult, run_study, study_design
from hilnav.study.scenario import Scenario
from hilnav.study.strata import Design

#: the fewest runs in a part (a one-run part changes the optimum's arithmetic: module docstring)
MIN_PART_RUNS = 2
#: the most runs in a part: its arrays are (rows, runs, times), ~1.3 MB per run with the default table
MAX_PART_RUNS = 1000
#: a study is cut for more workers only into parts of at least this many runs: a part costs a fixed
#: ~3.5 s of one core here (the 60 000 steps' Python work, whatever its runs) beside ~0.02-0.04 s per
#: run, so a smaller part spends more on that than it saves (100 runs in 2 parts: 1.5x the CPU; on a
#: loaded 2-core host 10.3 s against 5.4 s in one process, hilnav bench --what parallel)
SPLIT_MIN_RUNS = 200


def cut(runs: int, parts: int) -> list[tuple[int, int]]:
    """``runs`` cut into ``parts`` contiguous (lo, hi) ranges as equal as can be, each of at least
    MIN_PART_RUNS runs (fewer parts when there are not enough runs)."""
    parts = max(1, min(parts, runs // MIN_PART_RUNS))
    edges = [round(k * runs / parts) for k in range(parts + 1)]
    return list(itertools.pairwise(edges))


def parts_per_study(runs: int, studies: int, engine: Engine, split_min_runs: int = SPLIT_MIN_RUNS) -> int:
    """How many parts each of ``studies`` scenarios of ``runs`` runs is cut into on ``engine``: enough
    for every worker to have a unit, in parts of at least ``split_min_runs`` runs, of at most
    MAX_PART_RUNS."""
    busy = math.ceil(engine.workers / studies) if engine.workers else 1
    return max(min(busy, runs // split_min_runs), math.ceil(runs / MAX_PART_RUNS), 1)


def _unit(item: tuple[Scenario, tuple[int, int], Design | None]) -> StudyResult:
    scen, part, design = item
    return run_study(scen, part=part, design=design)


def merge(scen: Scenario, parts: Sequence[StudyResult]) -> StudyResult:
    """The parts of one scenario (in run order) as one result: the per-run arrays side by side, the
    counters summed, run 0's records and the exact covariances of the first part."""
    first = parts[0]

    def runs_axis(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts], axis=1)

    counters = {row: {key: sum(p.counters[row][key] for p in parts) for key in c} for row, c in first.counters.items()}
    return dataclasses.replace(
        first, scenario=scen, err_alt_m=runs_axis("err_alt_m"), err_vz_mps=runs_axis("err_vz_mps"),
        alt_std_m=runs_axis("alt_std_m"), vz_std_mps=runs_axis("vz_std_mps"), counters=counters,
        wall_s=sum(p.wall_s for p in parts))


def run_studies(scens: Sequence[Scenario], engine: Engine, progress: Callable[[float], None] | None = None,
                split_min_runs: int = SPLIT_MIN_RUNS) -> list[Outcome]:
    """Every scenario's study, its runs cut into parts run on ``engine``; one outcome per scenario, in
    order, its value the StudyResult. A part that fails fails its scenario (a study with runs missing
    would be another study): the outcome's error names the part and why; the other scenarios go on."""
    items: list[tuple[Scenario, tuple[int, int], Design | None]] = []
    owner: list[int] = []
    for s, scen in enumerate(scens):
        design = study_design(scen)  # here, once: the same for every part wherever it runs
        for part in cut(scen.runs, parts_per_study(scen.runs, len(scens), engine, split_min_runs)):
            items.append((scen, part, design))
            owner.append(s)
    done = [0]

    def step(_: str) -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0] / len(items))

    labels = [f"study {s + 1}/{len(scens)}: runs {lo}..{hi - 1}"
              for s, (_, (lo, hi), _) in zip(owner, items, strict=True)]
    outcomes = run_units(_unit, items, engine, step, labels)
    out = []
    for s, scen in enumerate(scens):
        mine = [(label, o) for label, o, k in zip(labels, outcomes, owner, strict=True) if k == s]
        bad = [f"{label}: {o.error}" for label, o in mine if not o.ok]
        out.append(Outcome(error="; ".join(bad)) if bad else Outcome(merge(scen, [o.value for _, o in mine])))
    return out


__all__ = ["MAX_PART_RUNS", "MIN_PART_RUNS", "SPLIT_MIN_RUNS", "cut", "merge", "parts_per_study", "run_studies"]
