"""hilnav.study.parts: a study cut into blocks of runs and groups of rows, reduced where each unit ran
and put back together, has the figures of the whole batch bit for bit, whatever the cutting and the
workers; ``hilnav montecarlo`` gives the same JSON with --jobs 1 and --jobs 2."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.parallel import Engine
from hilnav.study import report
from hilnav.study.parts import (
    EXACT_ROWS,
    OPTIMUM_ROWS,
    balanced,
    even,
    iter_studies,
    plan,
    row_groups,
    row_weights,
    run_studies,
)
from hilnav.study.runner import linear_rows, run_study, study_design
from hilnav.study.scenario import Profile, Scenario
from hilnav.study.stats import MIN_BLOCK_RUNS, RUN_BLOCK, STAT_WINDOWS, StudyStats, merge_rows, merge_runs, run_blocks

BLOCK = 4  # runs per block in these small studies (RUN_BLOCK in use)


def small(**kw) -> Scenario:  # type: ignore[no-untyped-def]
    base = Scenario(runs=9, seed=3, profile=Profile(duration_s=80.0), outages=((40.0, 60.0),))
    return dataclasses.replace(base, **kw)


def _same(a: StudyStats, b: StudyStats) -> None:
    assert a.names == b.names and a.runs == b.runs and a.counters == b.counters
    for w in STAT_WINDOWS:
        wa, wb = a.windows[w], b.windows[w]
        assert (wa is None) == (wb is None), w
        if wa is not None and wb is not None:
            for f in dataclasses.fields(wa):
                assert np.array_equal(getattr(wa, f.name), getattr(wb, f.name), equal_nan=True), (w, f.name)
    assert len(a.sq_blocks) == len(b.sq_blocks)
    assert all(np.array_equal(x, y) for x, y in zip(a.sq_blocks, b.sq_blocks, strict=True))
    for name in ("loop_run0", "baro_err_run0_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert set(a.exact_var) == set(b.exact_var) and a.exact_var
    for k, (h, v) in a.exact_var.items():
        assert np.array_equal(h, b.exact_var[k][0]) and np.array_equal(v, b.exact_var[k][1]), k
    assert a.summary() == b.summary() and a.exact_summary() == b.exact_summary() and a.nees() == b.nees()
    assert all(np.array_equal(x, y) for x, y in zip(a.rms_over_runs(), b.rms_over_runs(), strict=True))


@pytest.mark.parametrize("sampling", ["stratified", "iid"])
def test_blocks_and_row_groups_put_together_are_the_whole_batch(sampling: str) -> None:
    scen = small(sampling=sampling)
    design = study_design(scen)
    whole = StudyStats.of(run_study(scen, design=design), block_runs=BLOCK)
    blocks = run_blocks(scen.runs, BLOCK)
    assert blocks == [(0, 4), (4, 9)]
    for groups in ([(0, 6)], [(0, 3), (3, 6)], [(0, 1), (1, 4), (4, 6)]):
        per_block = [merge_rows([StudyStats.of(run_study(scen, part=b, design=design, rows=g), first_run=b[0],
                                               block_runs=BLOCK) for g in groups]) for b in blocks]
        _same(merge_runs(scen, per_block), whole)
    # ...and the check can fail: other runs are other numbers
    other = StudyStats.of(run_study(dataclasses.replace(scen, seed=4), design=design), block_runs=BLOCK)
    assert other.summary() != whole.summary()


def test_a_unit_must_be_whole_blocks() -> None:
    scen = small()
    with pytest.raises(ValueError, match="not whole blocks of 4 runs"):
        StudyStats.of(run_study(scen, part=(2, 9)), first_run=2, block_runs=BLOCK)
    with pytest.raises(ValueError, match=r"rows 5\.\.6: the scenario has rows 0\.\.5"):
        run_study(scen, rows=(5, 7))


def test_the_blocks() -> None:
    assert run_blocks(9, 4) == [(0, 4), (4, 9)]  # a last block of one run joins the one before
    assert run_blocks(8, 4) == [(0, 4), (4, 8)]
    assert run_blocks(3, 4) == [(0, 3)] and run_blocks(1, 4) == [(0, 1)]
    assert run_blocks(100) == [(0, 100)] and len(run_blocks(100_000)) == 100_000 // RUN_BLOCK
    for runs in range(1, 40):
        b = run_blocks(runs, 5)
        assert b[0][0] == 0 and b[-1][1] == runs and all(x[1] == y[0] for x, y in itertools.pairwise(b))
        assert len(b) == 1 or min(hi - lo for lo, hi in b) >= MIN_BLOCK_RUNS


def test_how_the_work_is_cut() -> None:
    scen = Scenario(runs=100)  # six rows
    assert row_groups(scen, 1, 1, Engine(jobs=2)) == 2  # the second core takes half the rows
    assert row_groups(scen, 1, 2, Engine(jobs=2)) == 1  # two studies: one each
    assert row_groups(scen, 1, 1, Engine(jobs=16)) == 6  # never more groups than rows
    assert row_groups(scen, 20, 1, Engine(jobs=8)) == 1  # blocks enough for every worker
    assert row_groups(scen, 1, 1, Engine(jobs=1)) == 1
    assert row_groups(scen, 1, 1, Engine(jobs=2, dask="tcp://h:8786")) == 1  # a cluster's size is its own
    assert even(6, 2) == [(0, 3), (3, 6)] and even(6, 4) == [(0, 2), (2, 3), (3, 4), (4, 6)]
    assert even(2, 5) == [(0, 1), (1, 2)]
    (grid,) = plan([dataclasses.replace(scen, runs=1200)], Engine(jobs=2))
    assert [[(u[1], u[2]) for u in block] for block in grid] == [[((0, 500), (0, 6))], [((500, 1000), (0, 6))],
                                                                     [((1000, 1200), (0, 6))]]


def test_run_studies_is_the_same_on_one_and_two_workers() -> None:
    scens = [small(), small(seed=4, runs=5)]
    one = run_studies(scens, Engine(jobs=1), block_runs=BLOCK)
    two = run_studies(scens, Engine(jobs=2), block_runs=BLOCK)
    for a, b, scen in zip(one, two, scens, strict=True):
        assert a.ok and b.ok
        _same(a.value, b.value)
        _same(a.value, StudyStats.of(run_study(scen), block_runs=BLOCK))


def test_a_failing_unit_fails_its_study_only(monkeypatch: pytest.MonkeyPatch) -> None:
    import hilnav.study.parts as parts

    real = parts.run_study

    def failing(scen, part, design, rows, exact_rows):  # type: ignore[no-untyped-def]
        if scen.seed == 3 and rows[0] > 0:
            raise RuntimeError("row group down")
        return real(scen, part=part, design=design, rows=rows, exact_rows=exact_rows)

    monkeypatch.setattr(parts, "run_study", failing)  # inherited by the forked workers
    bad, good = run_studies([small(runs=4), small(seed=5, runs=4)], Engine(jobs=4), block_runs=BLOCK)
    # the rows are cut with the exact recursion's work counted with the first group and the optimum's
    # with the last (parts.row_weights)
    assert not bad.ok and "runs 0..3, rows kalman..sinh-paper-kf" in bad.error
    assert "row group down" in bad.error
    assert good.ok and good.value.names[-1] == "optimum"


SMALL = ["montecarlo", "--runs", "6", "--duration-s", "60", "--outages", "30:45", "--seed", "1", "--no-progress"]


@pytest.mark.parametrize("what", [[], ["--sweep-outage", "5:15:5"], ["--check-exact", "1:3"]])
def test_montecarlo_json_does_not_depend_on_the_jobs(what: list[str], tmp_path) -> None:  # type: ignore[no-untyped-def]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([*SMALL, *what, "--jobs", "1", "--json", str(a)]) == 0
    assert main([*SMALL, *what, "--jobs", "2", "--json", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


def test_the_rows_are_cut_with_the_exact_recursion_and_the_optimum_counted() -> None:
    """The exact recursion runs with the first group of rows and the optimum row with the last: the cut
    balances the work, not the number of rows."""
    scen = Scenario(runs=100)  # six rows, three of them linear, and the optimum
    assert linear_rows(scen) == (0, 3, 4)
    assert row_weights(scen) == [1.0 + EXACT_ROWS] + [1.0] * 4 + [1.0 + OPTIMUM_ROWS]
    assert row_weights(dataclasses.replace(scen, optimum_row=False, exact=False)) == [1.0] * 6
    assert linear_rows(dataclasses.replace(scen, exact=False)) == ()
    assert balanced(row_weights(scen), 2) == [(0, 3), (3, 6)]
    assert balanced([1.0] * 6, 2) == even(6, 2) and balanced([1.0] * 6, 3) == even(6, 3)
    assert balanced([1.0] * 2, 5) == [(0, 1), (1, 2)] and balanced([5.0], 3) == [(0, 1)]
    assert max(sum([1.0, 9.0, 1.0, 1.0][a:b]) for a, b in balanced([1.0, 9.0, 1.0, 1.0], 2)) == 10.0
    for weights in ([1.0] * 7, [3.0, 1.0, 1.0, 1.0, 2.0], [1.0, 1.0, 1.0, 1.0, 1.0, 3.0]):
        for parts in range(1, 5):
            cut = balanced(weights, parts)
            heaviest = max(sum(weights[a:b]) for a, b in cut)
            assert cut[0][0] == 0 and cut[-1][1] == len(weights) and len(cut) == min(parts, len(weights))
            # no other cut into as many contiguous ranges is lighter
            for edges in itertools.combinations(range(1, len(weights)), len(cut) - 1):
                ranges = list(itertools.pairwise((0, *edges, len(weights))))
                assert max(sum(weights[a:b]) for a, b in ranges) >= heaviest
    (grid,) = plan([scen], Engine(jobs=2))
    assert [u[2] for u in grid[0]] == [(0, 3), (3, 6)]
    assert [u[4] for u in grid[0]] == [(0, 3, 4), ()]  # the first group computes every exact variance
    (grid,) = plan([dataclasses.replace(scen, runs=1200)], Engine(jobs=2))
    assert [[u[4] for u in block] for block in grid] == [[(0, 3, 4)], [()], [()]]


def test_a_group_computes_the_exact_variances_of_rows_it_does_not_hold() -> None:
    """A linear row outside the group is stepped as run 0's extra batch element, for its gains: its exact
    variances are bit for bit those its own group computes, and the group's own rows are untouched."""
    scen = small()
    design = study_design(scen)
    lin = linear_rows(scen)
    assert lin == (0, 3, 4)
    first = run_study(scen, design=design, rows=(0, 2), exact_rows=lin)
    own = run_study(scen, design=design, rows=(0, 2))
    rest = run_study(scen, design=design, rows=(2, 6))
    assert set(first.exact_var) == {"constant", "kalman", "constant-designed"} and set(own.exact_var) == {"constant"}
    for name, got in first.exact_var.items():
        want = (own if name == "constant" else rest).exact_var[name]
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]), name
    for name in ("err_alt_m", "err_vz_mps", "alt_std_m", "loop_run0"):
        assert np.array_equal(getattr(first, name), getattr(own, name)), name
    assert first.counters == own.counters and first.names == own.names == ("constant", "tanh")
    # and a group told to compute none has the optimum's own alone
    assert set(run_study(scen, design=design, rows=(2, 6), exact_rows=()).exact_var) == {"optimum"}


def test_studies_are_streamed_as_they_finish_bit_for_bit_the_gathered() -> None:
    """iter_studies hands each study over once its units are in, before the later units run; merged in
    the fixed order, each is the gathered study bit for bit (one worker and two), and a sweep's
    summaries, reduced point by point as they come, are those of the gathered studies."""
    scens = [small(), small(seed=4, runs=5), small(seed=5)]
    gathered = run_studies(scens, Engine(jobs=1), block_runs=BLOCK)
    ticks: list[float] = []
    at_yield = []
    for i, got in iter_studies(scens, Engine(jobs=1), ticks.append, block_runs=BLOCK):
        at_yield.append((i, ticks[-1]))
        _same(got.value, gathered[i].value)
    assert [i for i, _ in at_yield] == [0, 1, 2] and at_yield[0][1] < 1.0  # streamed, not gathered at the end
    streamed = dict(iter_studies(scens, Engine(jobs=2), block_runs=BLOCK))
    assert sorted(streamed) == [0, 1, 2]
    for i, got in streamed.items():
        _same(got.value, gathered[i].value)
    points = [(float(k), sc) for k, sc in enumerate(scens)]
    sweep = report.run_sweep(points, engine=Engine(jobs=2))
    whole = run_studies([dataclasses.replace(sc, exact=False) for sc in scens], Engine(jobs=1), curves=False)
    assert [json.dumps(p["modes"], sort_keys=True) for p in sweep] == [
        json.dumps(w.value.summary(), sort_keys=True) for w in whole]
    assert [p["value"] for p in sweep] == [0.0, 1.0, 2.0]
