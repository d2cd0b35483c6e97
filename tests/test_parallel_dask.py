"""The same units on a Dask cluster (``--dask``): a LocalCluster of two workers gives the JSON of one
process for ``hilnav evaluate`` and ``hilnav montecarlo``, and a unit's failure is its own. Skipped
without the optional extra (pip install 'hilnav[cluster]')."""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pytest

from hilnav.cli import main
from hilnav.parallel import Engine, run_units
from tests.replay.test_evaluate_parallel import _logs, without_wall
from tests.test_parallel import _square_or_fail

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """The address of a LocalCluster of two single-threaded worker processes."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as c:
        yield c.scheduler_address


def test_units_in_order_and_a_failure_is_that_units(scheduler: str) -> None:
    ticks: list[str] = []
    out = run_units(partial(_square_or_fail, bad=2), list(range(6)), Engine(dask=scheduler), ticks.append)
    assert [o.value for o in out] == [0, 1, None, 9, 16, 25]
    assert out[2].error is not None and "unit 2 refuses" in out[2].error and len(ticks) == 6


def _json(args: list[str], path: Path) -> Any:
    assert main([*args, "--json", str(path), "--no-progress"]) == 0
    return without_wall(json.loads(path.read_text()))


def test_evaluate_on_the_cluster_is_the_same_as_in_one_process(scheduler: str, tmp_path: Path) -> None:
    logs = _logs()[:2]
    assert _json(["evaluate", *logs, "--dask", scheduler], tmp_path / "d.json") == _json(
        ["evaluate", *logs, "--jobs", "1"], tmp_path / "1.json")


MC = ["montecarlo", "--runs", "6", "--duration-s", "60", "--outages", "30:45", "--seed", "1"]


def test_montecarlo_on_a_local_cluster_is_the_same_as_in_one_process(tmp_path: Path) -> None:
    # --dask local starts (and stops) its own LocalCluster of --jobs workers
    assert _json([*MC, "--dask", "local", "--jobs", "2"], tmp_path / "d.json") == _json(
        [*MC, "--jobs", "1"], tmp_path / "1.json")


def test_no_scheduler_at_the_address_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main([*MC, "--dask", "tcp://127.0.0.1:9", "--no-progress"]) == 2
    assert "hilnav montecarlo" in capsys.readouterr().err
