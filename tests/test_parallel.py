"""hilnav.parallel: units in the items' order whatever the workers, a unit's failure is its own, one
progress tick per unit; the command-line options refuse what they cannot take."""

from __future__ import annotations

import argparse
import os
from functools import partial

import pytest

from hilnav.parallel import Engine, add_engine_arguments, default_jobs, engine_from_args, run_units


def _square_or_fail(x: int, bad: int = -1) -> int:
    if x == bad:
        raise ValueError(f"unit {x} refuses")
    return x * x


def _pid(_: int) -> int:
    return os.getpid()


@pytest.mark.parametrize("jobs", [1, 2, 3])
def test_results_come_in_the_items_order_and_a_failure_is_that_units(jobs: int) -> None:
    ticks: list[str] = []
    out = run_units(partial(_square_or_fail, bad=4), list(range(9)), Engine(jobs=jobs), ticks.append,
                    [f"u{i}" for i in range(9)])
    assert [o.value for o in out if o.ok] == [i * i for i in range(9) if i != 4]
    assert not out[4].ok and out[4].error is not None and "ValueError: unit 4 refuses" in out[4].error
    assert sorted(ticks) == sorted(f"u{i}" for i in range(9))  # one tick per unit, failed ones too


def test_jobs_1_runs_in_this_process_and_jobs_2_elsewhere() -> None:
    assert {o.value for o in run_units(_pid, [0, 1], Engine(jobs=1))} == {os.getpid()}
    assert os.getpid() not in {o.value for o in run_units(_pid, [0, 1, 2, 3], Engine(jobs=2))}


def test_a_worker_that_dies_fails_its_unit_not_the_run() -> None:
    ticks: list[str] = []
    out = run_units(_die_on_3, [1, 3, 5, 7], Engine(jobs=2), ticks.append)
    assert [o.value for o in out] == [1, None, 5, 7]
    assert out[1].error is not None and "died" in out[1].error
    assert len(ticks) == 4


def _die_on_3(x: int) -> int:
    if x == 3:
        os._exit(1)  # as the OOM killer would
    return x


def test_the_options() -> None:
    parser = argparse.ArgumentParser()
    add_engine_arguments(parser)
    args = parser.parse_args([])
    assert engine_from_args(args) == Engine(jobs=default_jobs())
    assert default_jobs() == len(os.sched_getaffinity(0))
    assert engine_from_args(parser.parse_args(["--jobs", "1", "--dask", "local"])) == Engine(1, "local")
    for bad in ("0", "x", "100000"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--jobs", bad])
    with pytest.raises(ValueError, match="jobs"):
        Engine(jobs=0)
    with pytest.raises(ValueError, match="labels"):
        run_units(_pid, [1, 2], Engine(), labels=["one"])
