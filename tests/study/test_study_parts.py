"""hilnav.study.parts: a study cut into parts of its runs is the whole batch bit for bit, whatever the
cutting and the workers; ``hilnav montecarlo`` gives the same JSON with --jobs 1 and --jobs 2."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.parallel import Engine
from hilnav.study.parts import MIN_PART_RUNS, cut, merge, parts_per_study, run_studies
from hilnav.study.runner import run_study
from hilnav.study.scenario import Profile, Scenario

ARRAYS = ("err_alt_m", "err_vz_mps", "alt_std_m", "vz_std_mps", "loop_run0", "baro_err_run0_m")


def small(**kw) -> Scenario:  # type: ignore[no-untyped-def]
    base = Scenario(runs=9, seed=3, profile=Profile(duration_s=80.0), outages=((40.0, 60.0),))
    return dataclasses.replace(base, **kw)


def _same(a, b) -> None:  # type: ignore[no-untyped-def]
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.counters == b.counters
    assert a.names == b.names
    assert set(a.exact_var) == set(b.exact_var) and a.exact_var
    for k, (h, v) in a.exact_var.items():
        assert np.array_equal(h, b.exact_var[k][0]) and np.array_equal(v, b.exact_var[k][1]), k
    assert a.summary() == b.summary() and a.exact_summary() == b.exact_summary() and a.nees() == b.nees()


@pytest.mark.parametrize("sampling", ["stratified", "iid"])
def test_parts_side_by_side_are_the_whole_batch(sampling: str) -> None:
    scen = small(sampling=sampling)
    whole = run_study(scen)
    for edges in ([0, 4, 9], [0, 2, 5, 7, 9]):
        parts = [run_study(scen, part=p) for p in itertools.pairwise(edges)]
        _same(merge(scen, parts), whole)
    # ...and the check can fail: other runs are other numbers
    assert not np.array_equal(run_study(scen, part=(2, 9)).err_alt_m, whole.err_alt_m[:, :7])


def test_how_many_parts() -> None:
    two = Engine(jobs=2)
    assert parts_per_study(100, 1, two) == 1  # below 2 x SPLIT_MIN_RUNS: one part
    assert parts_per_study(1000, 1, two) == 2 and parts_per_study(1000, 4, two) == 1
    assert parts_per_study(10_000, 1, two) == 10  # none over MAX_PART_RUNS
    assert parts_per_study(9, 1, two, split_min_runs=2) == 2
    assert parts_per_study(5000, 1, Engine(jobs=8)) == 8


def test_the_cutting() -> None:
    assert cut(9, 2) == [(0, 4), (4, 9)]
    assert cut(100, 3) == [(0, 33), (33, 67), (67, 100)]
    assert cut(3, 8) == [(0, 3)]  # never a part of fewer than MIN_PART_RUNS runs
    assert cut(1, 4) == [(0, 1)]
    for runs in range(1, 30):
        for n in range(1, 9):
            c = cut(runs, n)
            assert c[0][0] == 0 and c[-1][1] == runs and all(a[1] == b[0] for a, b in itertools.pairwise(c))
            assert len(c) == 1 or min(hi - lo for lo, hi in c) >= MIN_PART_RUNS


def test_run_studies_is_the_same_on_one_and_two_workers() -> None:
    scens = [small(), small(seed=4, runs=5)]
    one = run_studies(scens, Engine(jobs=1))
    two = run_studies(scens, Engine(jobs=2), split_min_runs=2)  # parts this small only to test them
    for a, b, scen in zip(one, two, scens):
        assert a.ok and b.ok
        _same(a.value, b.value)
        _same(a.value, run_study(scen))


SMALL = ["montecarlo", "--runs", "6", "--duration-s", "60", "--outages", "30:45", "--seed", "1", "--no-progress"]


@pytest.mark.parametrize("what", [[], ["--sweep-outage", "5:15:5"], ["--check-exact", "1:3"]])
def test_montecarlo_json_does_not_depend_on_the_jobs(what: list[str], tmp_path) -> None:  # type: ignore[no-untyped-def]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([*SMALL, *what, "--jobs", "1", "--json", str(a)]) == 0
    assert main([*SMALL, *what, "--jobs", "2", "--json", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
