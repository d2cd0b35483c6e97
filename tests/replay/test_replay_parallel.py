"""The modes of one replay over worker processes (``hilnav replay --mode all --jobs N``): the same outputs,
byte for byte, as in one process; a worker that was not forked loads the log itself; a mode that fails in
a worker is named."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.nav import NavConfig
from hilnav.nav.config import MODES
from hilnav.parallel import Engine
from hilnav.replay import run as replay_run
from hilnav.replay.bench import record_run, synthetic_samples
from hilnav.replay.detect import load_log
from hilnav.replay.run import ModeResult, ModeUnit, ReplaySettings, mode_config, replay, run_mode_unit

TIMING = ("wall", "speed")


def untimed(doc: Any) -> Any:
    """A report without its timing keys (wall_s, the speed block)."""
    if isinstance(doc, dict):
        return {k: untimed(v) for k, v in doc.items() if not any(t in k for t in TIMING)}
    if isinstance(doc, list):
        return [untimed(v) for v in doc]
    return doc


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("rec_parallel")
    record_run(d, synthetic_samples(duration_s=40.0, imu_hz=100.0, seed=5), NavConfig())
    return d


def _same_mode(a: ModeResult, b: ModeResult) -> None:
    assert a.mode == b.mode and a.counters == b.counters
    for name in ("t_s", "alt_m", "vz_down_mps", "alt_std_m", "vz_std_mps", "gps_valid", "baro_alt_m"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), name
    assert a.at_checkpoints == b.at_checkpoints


def test_all_modes_on_two_workers_write_the_same_files_as_one_process(recorded: Path, tmp_path: Path) -> None:
    out: dict[str, tuple[Any, bytes]] = {}
    for jobs in ("1", "2"):
        js, cs = tmp_path / f"{jobs}.json", tmp_path / f"{jobs}.csv"
        assert main(["replay", str(recorded), "--mode", "all", "--noise", "config", "--outage", "20:28",
                     "--jobs", jobs, "--json", str(js), "--csv", str(cs)]) == 0
        out[jobs] = (untimed(json.loads(js.read_text())), cs.read_bytes())
    assert out["1"][1] == out["2"][1]  # the time series, byte for byte
    # as JSON text: a NaN statistic is equal to itself there
    assert json.dumps(out["1"][0]) == json.dumps(out["2"][0])
    assert list(out["2"][0]["modes"]) == list(MODES)  # the modes' order, not the workers'


def test_the_result_objects_are_identical_whatever_the_engine(recorded: Path) -> None:
    log = load_log(recorded)
    settings = ReplaySettings(nav=NavConfig(), modes=tuple(MODES), output_hz=20.0)
    one = replay(log, settings, Engine(jobs=1))
    two = replay(log, settings, Engine(jobs=2))
    assert list(two.modes) == list(MODES)
    for m in MODES:
        _same_mode(one.modes[m], two.modes[m])
    assert json.dumps(untimed(one.stats)) == json.dumps(untimed(two.stats))
    # the recorded mode reproduces the service's solutions from a worker as well
    rec = two.stats["modes"][NavConfig().mode]["reproduces_recording"]
    assert rec["identical"] == rec["solutions"] > 0


def test_a_worker_that_was_not_forked_loads_the_log_from_its_path(recorded: Path) -> None:
    """As a spawned or Dask worker: the replay's stream is not in its memory, so it reads the path."""
    log = load_log(recorded)
    settings = ReplaySettings(nav=NavConfig(), modes=("tanh",), outages=((20.0, 28.0),))
    here = replay(log, settings).modes["tanh"]
    unit = ModeUnit("not-this-process", str(recorded), (0, 0, 0), settings, mode_config(settings.nav, "tanh"))
    assert "not-this-process" not in replay_run._STREAMS
    _same_mode(here, run_mode_unit(unit))
    assert "not-this-process" in replay_run._LOADED  # kept for the worker's next mode of the same replay


def test_a_mode_that_fails_in_a_worker_is_named(recorded: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = replay_run.run_mode

    def fails_in_sinh(samples: Any, cfg: NavConfig, *args: Any) -> ModeResult:
        if cfg.mode == "sinh":
            raise FloatingPointError("injected")
        return real(samples, cfg, *args)

    monkeypatch.setattr(replay_run, "run_mode", fails_in_sinh)  # a forked worker inherits the patch
    with pytest.raises(ValueError, match=r"mode sinh failed in a worker process: FloatingPointError: injected"):
        replay(load_log(recorded), ReplaySettings(modes=tuple(MODES)), Engine(jobs=2))
    assert replay_run._STREAMS == {}  # the replay's stream is let go after its units


def test_one_mode_runs_in_this_process_whatever_the_jobs(recorded: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_pool(*args: Any, **kw: Any) -> Any:
        raise AssertionError("a single mode must not start workers")

    monkeypatch.setattr(replay_run, "run_units", no_pool)
    res = replay(load_log(recorded), ReplaySettings(modes=("kalman",)), Engine(jobs=2))
    assert np.all(np.isfinite(res.modes["kalman"].alt_m))


def test_dask_local_cluster_gives_the_same_result(recorded: Path) -> None:
    pytest.importorskip("distributed")
    log = load_log(recorded)
    settings = ReplaySettings(nav=NavConfig(), modes=("kalman", "tanh"), outages=((20.0, 28.0),))
    one = replay(log, settings)
    dask = replay(log, settings, Engine(jobs=2, dask="local"))
    for m in settings.modes:
        _same_mode(one.modes[m], dask.modes[m])
    assert json.dumps(untimed(one.stats)) == json.dumps(untimed(dask.stats))
