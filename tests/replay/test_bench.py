"""hilnav.replay.bench: the synthetic run the replay tests and benchmarks share (seeded, at the rates asked,
the vertical profile it promises), record_run, which records it as the service does, and the bench itself."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hilnav.nav import NavConfig
from hilnav.replay.bench import record_run, synthetic_samples
from hilnav.replay.bench import run as bench_run
from hilnav.replay.record import read_recording
from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution
from tests.replay.conftest import UL, need


def test_the_synthetic_run_is_seeded_time_ordered_and_at_its_rates() -> None:
    a = synthetic_samples(duration_s=20.0, imu_hz=100.0, seed=5)
    assert [repr(s) for s in a] == [repr(s) for s in synthetic_samples(duration_s=20.0, imu_hz=100.0, seed=5)]
    assert [repr(s) for s in a] != [repr(s) for s in synthetic_samples(duration_s=20.0, imu_hz=100.0, seed=6)]
    t = np.array([s.t_s for s in a])
    assert np.all(np.diff(t) >= 0.0)
    counts = {cls: sum(type(s) is cls for s in a) for cls in (ImuSample, BaroSample, GpsFix)}
    assert counts == {ImuSample: 2000, BaroSample: 400, GpsFix: 200}  # 100, 20 and 10 Hz for 20 s


def test_the_profile_climbs_2_m_per_s_and_comes_back() -> None:
    gps = [s for s in synthetic_samples(duration_s=60.0, imu_hz=100.0, seed=1) if type(s) is GpsFix]
    t = np.array([g.t_s for g in gps])
    alt = np.array([g.alt_msl_m for g in gps])
    vz = np.array([g.vz_down_mps for g in gps])
    still = alt[t < 14.0]
    assert np.mean(still) == pytest.approx(535.0, abs=0.2)  # 500 m ISA + the 35 m GPS datum
    assert np.mean(vz[(t > 18.0) & (t < 26.0)]) == pytest.approx(-2.0, abs=0.05)  # up at 2 m/s, down-positive
    assert np.mean(alt[t > 55.0]) == pytest.approx(535.0, abs=0.3)  # and down again to where it started


def test_record_run_records_a_solution_per_batch(tmp_path: Path) -> None:
    samples = synthetic_samples(duration_s=20.0, imu_hz=100.0, seed=2)
    n = record_run(tmp_path, samples, NavConfig(), batch_s=0.1)
    items = list(read_recording(tmp_path))
    sols = [x for x in items if type(x) is NavSolution]
    # one a 0.1 s batch once the estimator has one: after the 10 s static alignment
    assert n == len(sols) and 95 <= n <= 100 and sols[0].t_s >= NavConfig().align_s
    assert [repr(x) for x in items if type(x) is not NavSolution] == [repr(s) for s in samples]
    assert np.all(np.diff([s.t_s for s in sols])[:-1] > 0.09)  # the last: the final one, at the end of the run


def test_the_bench_reports_every_figure_with_the_jobs_it_used(tmp_path: Path) -> None:
    """A short run: the keys that hilnav bench and the docs read, the all-modes figure over two workers
    beside the one-process one (speed itself is measured, not tested); no shared logs here: None."""
    out = bench_run(duration_s=20.0, data_dir=tmp_path, jobs=2)
    rec = out["hilnav_recording"]
    assert rec["replay_all_modes_jobs"] == 2 and rec["samples"] == 20 * 230
    for key in ("read_x", "replay_x", "replay_all_modes_x", "replay_all_modes_jobs1_x", "replay_output_20hz_x"):
        assert math.isfinite(rec[key]) and rec[key] > 0, key
    assert out["dataflash"] is None and out["ulog"] is None
    assert "replay_floor_x" not in rec  # no floor given: no ceiling claimed


def test_the_log_figures_are_timed_one_call_of_each_per_round_in_turn() -> None:
    """A figure and its ceiling in the same spells of the host: every round calls each once, in order."""
    from hilnav.replay.bench import _time_in_turn

    calls: list[str] = []

    def fn(name: str) -> Callable[[], str]:
        def call() -> str:
            calls.append(name)
            return f"{name}{len(calls)}"
        return call

    out = _time_in_turn([fn("a"), fn("b"), fn("c")], rounds=3)
    assert calls == ["a", "b", "c"] * 3
    assert [res for _, res in out] == ["a7", "b8", "c9"]  # each one's last result
    assert all(0.0 <= best < math.inf for best, _ in out)


def test_the_ulog_figure_comes_with_pyulogs_parse_alone_as_its_ceiling(tmp_path: Path) -> None:
    """The shared ULog (linked, not copied): its replay figure, and beside it pyulog's parse of the same
    topics alone in the same run (the timings themselves are measured, not tested)."""
    need(UL)
    (tmp_path / UL.name).symlink_to(UL)
    out = bench_run(duration_s=20.0, data_dir=tmp_path, jobs=1)
    ul = out["ulog"]
    assert out["dataflash"] is None and ul["file"] == str(tmp_path / UL.name)
    assert ul["duration_s"] > 30.0 and ul["library_parse_s"] > 0
    assert ul["library_parse_x"] == pytest.approx(ul["duration_s"] / ul["library_parse_s"])


def test_the_floor_ceilings_run_the_floor_over_the_recording_in_every_worker(tmp_path: Path) -> None:
    """With the arithmetic floor given, the ceilings come from the floor run over the recording's own
    samples: once here, and once per mode in the worker processes (a unit that did not run the floor, or
    failed, leaves the all-modes ceiling None rather than a figure)."""
    from hilnav.bench import runner_floor

    calls: list[int] = []

    def counting_floor(samples: list[object], start: int):  # type: ignore[no-untyped-def]
        run = runner_floor(samples, start)  # type: ignore[arg-type]

        def counted(a: int, b: int) -> None:
            calls.append(b - a)
            run(a, b)
        return counted

    out = bench_run(duration_s=20.0, data_dir=tmp_path, jobs=1, floor=counting_floor)
    rec = out["hilnav_recording"]
    # best of three in this process, then three rounds of four modes (jobs=1 runs them here too)
    assert calls == [rec["samples"]] * (3 + 3 * 4)
    assert rec["replay_floor_x"] > 0 and rec["replay_all_modes_floor_x"] > 0
    assert rec["floor_s"] > 0 and rec["all_modes_floor_s"] > 0

    made: list[int] = []

    def floor_failing_in_units(samples: list[object], start: int):  # type: ignore[no-untyped-def]
        made.append(1)
        if len(made) > 3:  # the three in-process runs work, every mode unit's fails
            raise RuntimeError("no floor here")
        return runner_floor(samples, start)  # type: ignore[arg-type]

    rec = bench_run(duration_s=20.0, data_dir=tmp_path, jobs=1, floor=floor_failing_in_units)["hilnav_recording"]
    assert rec["replay_floor_x"] > 0
    assert rec["all_modes_floor_s"] is None and rec["replay_all_modes_floor_x"] is None
