"""Studies split into parallel units: each scenario's rows cut into groups and its runs into blocks, the
units run on an engine (:mod:`hilnav.parallel`), reduced where they ran (:mod:`hilnav.study.stats`) and
put back together, bit for bit the figures of the whole batch.

Why a unit is the whole batch's slice: run j's draws are the j-th child of the seed and its row of the
one Latin hypercube of the study (hilnav.study.draws), a batch element's arithmetic in the
VerticalChannel batch and the optimum filter is its own, and a row's elements are its own as well
(:func:`hilnav.study.runner.run_study`'s ``rows``). One exception is kept out by construction: a unit of
a single run makes the optimum filter's ``w @ accel_err`` a matrix–vector product, which BLAS sums in
another order (a difference of one ulp), so a block holds at least two runs
(:data:`~hilnav.study.stats.MIN_BLOCK_RUNS`). tests/study/test_study_parts.py checks the identity for
several cuttings.

How the work is cut: the runs into the study's blocks of :data:`~hilnav.study.stats.RUN_BLOCK` runs
(a function of the number of runs alone, which bounds a worker's memory and lets a cluster balance the
load), then, while workers would be idle, each block's rows into groups. Rows first, not runs: a unit's
cost is mostly fixed (the profile's 60 000 steps of Python, whatever the batch holds), and a group of
rows runs without the optimum filter or the exact recursion of the other group, which is what the
second core takes over. The exact recursion of every row with data-independent gains runs in the first
group (its fixed cost paid once, not by each group holding such a row): that group steps run 0 of each
such row it does not hold as one more batch element, for the gains (run_study's ``exact_rows``). The
groups are cut by work, not by number (:func:`balanced` of :func:`row_weights`: the exact recursion,
which runs with the first group, counts as :data:`EXACT_ROWS` rows more, and the optimum, which runs
with the last, as :data:`OPTIMUM_ROWS`): 100 runs of the default table on two workers are rows
constant..sinh + the exact recursion and kalman..sinh-paper-kf + optimum. The number of units
changes nothing in the result.

A caller that reduces each study as it comes takes them from :func:`iter_studies`, which merges a
study as soon as its units are in (in the fixed order) and drops them.

The stratified design (its eigenvectors) is computed here, once per scenario, and handed to the
units: LAPACK's result depends in the last bit on the BLAS threads of the process (a Dask worker runs
with one), and the draws are built from it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Sequence

from hilnav.parallel import Engine, Outcome, iter_units
from hilnav.study.exact import not_linear_gaussian
from hilnav.study.runner import linear_rows, run_study, study_design
from hilnav.study.scenario import Scenario
from hilnav.study.stats import RUN_BLOCK, StudyStats, merge_rows, merge_runs, run_blocks
from hilnav.study.strata import Design

#: the optimum row's share of a unit's work, in rows of the channel batch: its exact filter costs about
#: as much as two rows of 100 runs (run_study's process time, 100 runs: ~0.45 s against ~0.2 s a row),
#: so the rows are cut with it counted (:func:`balanced`), not in equal numbers
OPTIMUM_ROWS = 2.0
#: the exact covariance recursion's share (hilnav.study.exact.closed_loop_covariance, all the linear rows
#: at once), in the same rows: a fixed cost of about two rows' work, whatever the number of runs
EXACT_ROWS = 2.0
#: one unit: the scenario, its runs (lo, hi), its rows (lo, hi), the study's design, the rows whose exact
#: variances it computes (run_study's ``exact_rows``)
Unit = tuple[Scenario, tuple[int, int], tuple[int, int], Design | None, tuple[int, ...]]


def even(n: int, parts: int) -> list[tuple[int, int]]:
    """0 .. n-1 in ``parts`` contiguous (lo, hi) ranges as equal as can be (fewer when n is smaller)."""
    parts = max(1, min(parts, n))
    edges = [round(k * n / parts) for k in range(parts + 1)]
    return list(itertools.pairwise(edges))


def balanced(weights: Sequence[float], parts: int) -> list[tuple[int, int]]:
    """0 .. n-1 (n = len(weights)) in ``parts`` contiguous (lo, hi) ranges (fewer when n is smaller) whose
    heaviest range (the sum of its weights) is as light as can be: the min-max partition, by dynamic
    programming over the cut points (n is the number of a scenario's rows)."""
    n = len(weights)
    parts = max(1, min(parts, n))
    sums = [0.0, *itertools.accumulate(weights)]
    # best[g][i]: the heaviest range of the best cut of 0 .. i-1 into g ranges; cut[g][i]: its last cut
    best = [[math.inf] * (n + 1) for _ in range(parts + 1)]
    cut = [[0] * (n + 1) for _ in range(parts + 1)]
    best[0][0] = 0.0
    for g in range(1, parts + 1):
        for i in range(g, n + 1):
            for j in range(g - 1, i):
                w = max(best[g - 1][j], sums[i] - sums[j])
                if w < best[g][i]:
                    best[g][i], cut[g][i] = w, j
    edges = [n]
    for g in range(parts, 0, -1):
        edges.append(cut[g][edges[-1]])
    return list(itertools.pairwise(edges[::-1]))


def row_weights(scen: Scenario) -> list[float]:
    """Each row's share of a unit's work (one per row of the channel batch), the exact recursion's
    (:data:`EXACT_ROWS`) counted with the first row and the optimum row's (:data:`OPTIMUM_ROWS`) with the
    last, whose groups run them."""
    weights = [1.0] * len(scen.rows)
    if linear_rows(scen):
        weights[0] += EXACT_ROWS
    if scen.optimum_row and not not_linear_gaussian(scen.errors):
        weights[-1] += OPTIMUM_ROWS
    return weights


def row_groups(scen: Scenario, blocks: int, studies: int, engine: Engine) -> int:
    """How many groups each block's rows are cut into: enough for every local worker to have a unit
    (a remote cluster's size is unknown: one group)."""
    if not engine.workers:
        return 1
    busy = math.ceil(engine.workers / studies)
    return max(1, min(len(scen.rows), math.ceil(busy / blocks)))


def plan(scens: Sequence[Scenario], engine: Engine, block_runs: int = RUN_BLOCK) -> list[list[list[Unit]]]:
    """The units, per scenario, per block of runs, per group of rows."""
    out = []
    for scen in scens:
        design = study_design(scen)  # here, once: the same for every unit wherever it runs
        blocks = run_blocks(scen.runs, block_runs)
        groups = balanced(row_weights(scen), row_groups(scen, len(blocks), len(scens), engine))
        exact = linear_rows(scen)
        # the exact recursion with the first group of the first block (the one holding run 0 of row 0)
        out.append([[(scen, b, g, design, exact if b[0] == 0 and g[0] == 0 else ()) for g in groups] for b in blocks])
    return out


class UnitRunner:
    """What a worker runs on a unit: the study's slice, reduced (picklable: its settings are fields)."""

    def __init__(self, block_runs: int = RUN_BLOCK, curves: bool = True) -> None:
        self.block_runs = block_runs
        self.curves = curves

    def __call__(self, item: Unit) -> StudyStats:
        scen, runs, rows, design, exact = item
        return StudyStats.of(run_study(scen, part=runs, design=design, rows=rows, exact_rows=exact),
                             first_run=runs[0],
                             block_runs=self.block_runs, curves=self.curves)


def run_studies(scens: Sequence[Scenario], engine: Engine, progress: Callable[[float], None] | None = None,
                block_runs: int = RUN_BLOCK, curves: bool = True) -> list[Outcome]:
    """Every scenario's study, cut into units run on ``engine``; one outcome per scenario, in order, its
    value the :class:`StudyStats` (``curves``: with the per-instant sums of the rms figures). A unit
    that fails fails its scenario (a study with runs or rows missing would be another study): the
    outcome's error names the unit and why; the others go on."""
    out: list[Outcome] = [Outcome(error="not run")] * len(scens)
    for s, outcome in iter_studies(scens, engine, progress, block_runs, curves):
        out[s] = outcome
    return out


def iter_studies(scens: Sequence[Scenario], engine: Engine, progress: Callable[[float], None] | None = None,
                 block_runs: int = RUN_BLOCK, curves: bool = True) -> Iterator[tuple[int, Outcome]]:
    """:func:`run_studies` streamed: ``(scenario index, outcome)`` for each scenario as soon as all its
    units are in, put together in the fixed order (blocks in run order, groups in row order) whatever
    order they finished in, so the same bits as gathered; a scenario's units are dropped once merged.
    A caller that reduces each study as it comes (a sweep's summary per point) holds about one
    point's reductions at a time instead of every point's until the last unit (hilnav.study.report)."""
    grid = plan(scens, engine, block_runs)
    items: list[Unit] = []
    where: list[tuple[int, int, int]] = []  # per unit: its scenario, block and group
    labels = []
    for s, per_scen in enumerate(grid):
        for b, block in enumerate(per_scen):
            for g, unit in enumerate(block):
                scen, (lo, hi), (r_a, r_b), _, _ = unit
                items.append(unit)
                where.append((s, b, g))
                labels.append(f"study {s + 1}/{len(scens)}: runs {lo}..{hi - 1}, "
                              f"rows {scen.rows[r_a].name}..{scen.rows[r_b - 1].name}")
    missing = [sum(len(block) for block in per_scen) for per_scen in grid]
    got: list[dict[tuple[int, int], tuple[str, Outcome]]] = [{} for _ in scens]
    done = [0]

    def step(_: str) -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0] / len(items))

    for i, outcome in iter_units(UnitRunner(block_runs, curves), items, engine, step, labels):
        s, b, g = where[i]
        got[s][b, g] = (labels[i], outcome)
        missing[s] -= 1
        if missing[s]:
            continue
        mine = [[got[s][b, g] for g in range(len(block))] for b, block in enumerate(grid[s])]
        got[s] = {}
        bad = [f"{label}: {o.error}" for block in mine for label, o in block if not o.ok]
        if bad:
            yield s, Outcome(error="; ".join(bad))
            continue
        yield s, Outcome(merge_runs(scens[s], [merge_rows([o.value for _, o in block]) for block in mine]))


__all__ = ["EXACT_ROWS", "OPTIMUM_ROWS", "Unit", "UnitRunner", "balanced", "even", "iter_studies", "plan", "row_groups",
           "row_weights", "run_studies"]
