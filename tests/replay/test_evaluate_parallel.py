"""``hilnav evaluate`` (plain and ``--cv``) and ``hilnav fit`` over worker processes: the same JSON as in
one process (its wall-clock keys aside), and a log that fails is that log's failure, named."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from hilnav.cli import main
from hilnav.nav import NavConfig
from hilnav.parallel import Engine
from hilnav.replay.evaluate import EvalSettings
from hilnav.replay.vehicle import cross_validate, fit_vehicle
from tests.calib.synthlog import synth_log

FLIGHTS = Path(__file__).resolve().parents[3] / "shared" / "data" / "flights"
SMALLEST = ["pxf_copter_8-10-2014_10.BIN", "pxf_copter_09-10-2014_30.BIN", "pxf_copter_26-11-2014_181.BIN"]


def without_wall(doc: Any) -> Any:
    """The document without its timing keys (wall_s, candidates_wall_s, ...)."""
    if isinstance(doc, dict):
        return {k: without_wall(v) for k, v in doc.items() if "wall" not in k}
    if isinstance(doc, list):
        return [without_wall(v) for v in doc]
    return doc


def _logs() -> list[str]:
    paths = [FLIGHTS / n for n in SMALLEST]
    if not all(p.exists() for p in paths):
        pytest.skip("the flight corpus (../shared/data/flights) is not here")
    return [str(p) for p in paths]


def _json(args: list[str], path: Path) -> Any:
    assert main([*args, "--json", str(path), "--no-progress"]) == 0
    return without_wall(json.loads(path.read_text()))


def test_evaluate_is_the_same_on_one_and_two_workers(tmp_path: Path) -> None:
    logs = _logs()
    one = _json(["evaluate", *logs, "--jobs", "1"], tmp_path / "1.json")
    two = _json(["evaluate", *logs, "--jobs", "2"], tmp_path / "2.json")
    assert one == two
    assert [lg["path"] for lg in one["logs"]] == logs  # the logs' order, not the workers'


def test_a_log_that_fails_is_named_and_the_others_go_on(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    logs = _logs()[:1]
    bad = tmp_path / "broken.bin"
    bad.write_bytes(b"\xa3\x95" + b"\x00" * 64)
    doc = _json(["evaluate", str(bad), *logs, "--jobs", "2", "--mode", "tanh"], tmp_path / "out.json")
    assert [lg["path"] for lg in doc["logs"]] == logs
    assert str(bad) in capsys.readouterr().err


MODES = ("tanh", "kalman")


def _synthetic() -> list[Any]:
    return [dataclasses.replace(synth_log(seed=s, duration_s=160.0, flight_accel_noise_mps2=0.3), path=f"synthetic-{s}")
            for s in (1, 2, 3)]


def test_cross_validation_and_fit_are_the_same_on_one_and_two_workers() -> None:
    logs = _synthetic()
    settings = EvalSettings(nav=NavConfig(), modes=MODES, windows=((70.0, 95.0), (110.0, 135.0)))
    one = cross_validate(logs, NavConfig(), settings, engine=Engine(jobs=1))
    two = cross_validate(logs, NavConfig(), settings, engine=Engine(jobs=2))
    assert one["failed"] == two["failed"] == []
    assert json.dumps(without_wall(one["folds"])) == json.dumps(without_wall(two["folds"]))
    assert json.dumps([one["summary"], one["per_log"]]) == json.dumps([two["summary"], two["per_log"]])
    # as JSON text: a NaN (a window without a vz fix) is equal to itself there
    assert json.dumps(without_wall([r.as_json() for r in one["results"]])) == json.dumps(
        without_wall([r.as_json() for r in two["results"]]))
    fit1, c1 = fit_vehicle(logs, NavConfig(), settings, engine=Engine(jobs=1))
    fit2, c2 = fit_vehicle(logs, NavConfig(), settings, engine=Engine(jobs=2))
    assert json.dumps(fit1.as_json()) == json.dumps(fit2.as_json()) and json.dumps(c1.scores) == json.dumps(c2.scores)


def test_a_log_that_cannot_be_read_leaves_the_cross_validation_to_the_others(tmp_path: Path) -> None:
    logs = _synthetic()[:2]
    settings = EvalSettings(nav=NavConfig(), modes=("tanh",), windows=((70.0, 95.0),))
    missing = str(tmp_path / "missing.bin")
    cv = cross_validate([missing, *logs], NavConfig(), settings, engine=Engine(jobs=2))
    assert [f["path"] for f in cv["folds"]] == ["synthetic-1", "synthetic-2"]
    assert [p for p, _ in cv["failed"]] == [missing]
