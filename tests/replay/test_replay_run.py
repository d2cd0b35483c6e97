"""The replay engine on a simulated run: bit-exact round trip, outage injection, cut, CLI, detection."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.logdata import ACCEL_LIMIT_MPS2, GYRO_LIMIT_RADPS, merge, tidy
from hilnav.nav import Estimator, NavConfig
from hilnav.nav.config import MODES
from hilnav.presets import PAPER
from hilnav.replay.bench import record_run, synthetic_samples
from hilnav.replay.detect import LogFormatError, detect_format, load_log
from hilnav.replay.record import read_recording
from hilnav.replay.run import ReplaySettings, mode_config, replay, run_mode
from hilnav.samples import PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution

DEFAULT_MODE = NavConfig().mode
DURATION_S = 60.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """As the service records: a solution after each 0.1 s batch of samples."""
    d = tmp_path_factory.mktemp("rec")
    record_run(d, synthetic_samples(duration_s=DURATION_S, imu_hz=100.0, seed=3), NavConfig(),
               max_file_bytes=200_000)
    return d


@pytest.fixture(scope="module")
def recorded_every_step(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("rec_every")
    record_run(d, synthetic_samples(duration_s=DURATION_S, imu_hz=100.0, seed=3), NavConfig(), batch_s=0.0,
               max_file_bytes=200_000)
    return d


def test_round_trip_reproduces_the_services_solutions_exactly(recorded: Path) -> None:
    live = [x for x in read_recording(recorded) if isinstance(x, NavSolution)]
    assert 450 < len(live) < 600  # ~10 Hz after the alignment
    log = load_log(recorded)
    assert log.counters["recording_files"] > 1  # across a rotation
    res = replay(log, ReplaySettings(nav=NavConfig()))
    rr = res.stats["modes"][DEFAULT_MODE]["reproduces_recording"]
    assert rr == {"solutions": len(live), "compared": len(live), "identical": len(live), "max_abs_alt_diff_m": 0.0}
    # other settings do not reproduce it, and say so
    other = replay(log, ReplaySettings(nav=NavConfig(baro_noise_m=0.5)))
    rr = other.stats["modes"][DEFAULT_MODE]["reproduces_recording"]
    assert rr["identical"] < len(live) and rr["max_abs_alt_diff_m"] > 0
    # an outage changes the stream: no reproduction claim is made
    cut = replay(log, ReplaySettings(outages=((20.0, 30.0),)))
    assert "reproduces_recording" not in cut.stats["modes"][DEFAULT_MODE]


def test_round_trip_is_bit_exact_at_every_step(recorded_every_step: Path) -> None:
    recorded = recorded_every_step
    live = [x for x in read_recording(recorded) if isinstance(x, NavSolution) and x.phase == PHASE_NAV]
    assert len(live) > 4000
    log = load_log(recorded)
    assert log.format == "hilnav" and log.counters["recording_files"] > 1
    res = replay(log, ReplaySettings(nav=NavConfig()))
    mr = res.modes[DEFAULT_MODE]
    for field, arr in (("t_s", mr.t_s), ("alt_m", mr.alt_m), ("vz_down_mps", mr.vz_down_mps),
                       ("alt_std_m", mr.alt_std_m), ("vz_std_mps", mr.vz_std_mps)):
        expected = np.array([getattr(s, field) for s in live])
        assert np.array_equal(arr, expected), field  # bit for bit, not approximately
    assert np.array_equal(mr.gps_valid, [s.gps_valid for s in live])
    # the recorded solutions are the reference: the replay's difference to them is exactly zero
    whole = res.stats["modes"][DEFAULT_MODE]["vs_autopilot"]["whole"]
    assert whole["alt_m"]["max"] == whole["alt_m"]["min"] == 0.0


def test_outage_windows_run_with_k_zero_and_normal_outside(recorded: Path) -> None:
    log = load_log(recorded)
    # the paper's slow loop: its 1-sigma visibly grows in a 10 s outage (a real board's fast loop holds
    # the altitude on the baro within a second, so its 1-sigma barely moves)
    cfg = PAPER.apply()
    res = replay(log, ReplaySettings(nav=cfg, modes=("constant", "sinh"), outages=((20.0, 30.0), (40.0, 45.0))))
    t0 = res.t0_s
    removed = [f.t_s - t0 for f in res.gps_removed]
    assert removed and all(20 <= t < 30 or 40 <= t < 45 for t in removed)
    fed = [f.t_s - t0 for f in res.gps_fed]
    assert not any(20 <= t < 30 or 40 <= t < 45 for t in fed)
    for mr in res.modes.values():
        t = mr.t_s - t0
        inside = ((t >= 20 + cfg.gps_timeout_s + 0.1) & (t < 30)) | ((t >= 40 + cfg.gps_timeout_s + 0.1) & (t < 45))
        outside = (t > 16) & ~(((t >= 20) & (t < 31)) | ((t >= 40) & (t < 46)))
        assert not mr.gps_valid[inside].any()  # K = 0: no GPS update inside the windows
        assert mr.gps_valid[outside].all()  # and GPS is used again after them
        # the 1-sigma grows without GPS and shrinks back once fixes return
        i_end = np.searchsorted(t, 29.9)
        i_start = np.searchsorted(t, 20.0)
        assert mr.alt_std_m[i_end] > 2 * mr.alt_std_m[i_start]
    st = res.stats["modes"]["sinh"]
    n_valid = sum(1 for f in res.gps_removed if f.valid)
    assert st["outage"]["n"] == n_valid and len(st["windows"]) == 2
    assert sum(w["n"] for w in st["windows"]) == n_valid
    assert 0 < st["outage"]["alt_m"]["rms"] < 5.0
    assert st["gps_valid"]["alt_m"]["rms"] < 1.0


def test_outage_origin_first_fix_and_cut(recorded: Path) -> None:
    log = load_log(recorded)
    first = log.first_fix_t_s
    assert first is not None
    res = replay(log, ReplaySettings(outages=((5.0, 8.0),), outage_origin="gps", t_from_s=2.0, t_to_s=50.0))
    assert res.windows_s == [(first + 5.0, first + 8.0)]
    assert all(first + 5.0 <= f.t_s < first + 8.0 for f in res.gps_removed)
    mr = res.modes[DEFAULT_MODE]
    assert mr.t_s[-1] < res.t0_s + 50.0
    assert res.duration_s <= 48.0 + 1e-9


def test_settings_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match="END must be greater"):
        ReplaySettings(outages=((10.0, 5.0),))
    with pytest.raises(ValueError, match="unknown mode 'fast'"):
        ReplaySettings(modes=("fast",))
    with pytest.raises(ValueError, match="--to"):
        ReplaySettings(t_from_s=10.0, t_to_s=5.0)


def test_replay_of_a_cut_with_no_samples(recorded: Path) -> None:
    with pytest.raises(ValueError, match="no samples between"):
        replay(load_log(recorded), ReplaySettings(t_from_s=1000.0))


def test_cli_writes_csv_json_plot(recorded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "hilnav.toml"
    cfg.write_text("[nav]\nmode = \"tanh\"\ngps_timeout_s = 0.3\n\n[mavlink]\nport = 1\n")
    args = ["replay", str(recorded), "--config", str(cfg), "--mode", "all", "--outage", "20:30",
            "--csv", str(tmp_path / "r.csv"), "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "r.png")]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "outage error vs removed GPS" in text and "kalman" in text
    rep = json.loads((tmp_path / "r.json").read_text())
    assert list(rep["modes"]) == list(MODES)
    assert rep["settings"]["nav"]["gps_timeout_s"] == 0.3
    assert rep["settings"]["outage_origin"] == "log start"
    for entry in rep["modes"].values():
        assert entry["outage"]["n"] > 0 and math.isfinite(entry["outage"]["alt_m"]["rms"])
    with open(tmp_path / "r.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"t_s", "t_log_s", "outage", "sinh_alt_m", "sinh_alt_std_m", "gps_alt_msl_m", "baro_alt_m",
            "ap_alt_m"} <= set(rows[0])
    inside = [r for r in rows if r["outage"] == "1.0"]
    assert inside and all(r["gps_removed"] in ("", "1.0") for r in inside)
    assert (tmp_path / "r.png").stat().st_size > 10_000


def test_cli_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\x01\x02 not a log")
    assert main(["replay", str(junk)]) == 2
    err = capsys.readouterr().err
    assert "junk.bin" in err and "not a log hilnav can replay" in err
    assert main(["replay", str(tmp_path / "missing.ulg")]) == 2
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", str(junk), "--outage", "9:3"])
    assert main(["replay"]) == 2


def test_detection_by_content_not_extension(tmp_path: Path, recorded: Path) -> None:
    assert detect_format(recorded) == "hilnav"
    one = sorted(recorded.iterdir())[0]
    assert detect_format(one) == "hilnav"
    fake = tmp_path / "flight.bin"
    fake.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(100))
    assert detect_format(fake) == "ulog"
    text = tmp_path / "flight.log"
    text.write_text("FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns\n")
    assert detect_format(text) == "dataflash"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(LogFormatError, match=r"without \.hrec files"):
        detect_format(empty)


def test_tidy_orders_and_counts_irregular_streams() -> None:
    nan = math.nan
    imu = [ImuSample(t, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0) for t in (0.00, 0.01, 0.03, 0.02, 0.03, 0.04, 0.5, 0.51)]
    imu.insert(2, ImuSample(nan, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0))
    imu.insert(3, ImuSample(0.025, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0))  # a corrupt record
    counters: dict[str, int] = {}
    out = tidy("imu", imu, counters)
    assert [s.t_s for s in out] == [0.00, 0.01, 0.02, 0.03, 0.04, 0.5, 0.51]
    assert counters["imu_out_of_order"] == 1
    assert counters["imu_duplicates"] == 1
    assert counters["imu_nonfinite"] == 1
    assert counters["imu_implausible"] == 1
    assert counters["imu_gaps"] == 1
    baro = [BaroSample(0.0, 95000.0, 20.0, 500.0), BaroSample(0.1, 5.0, 20.0, 500.0)]
    gps = [GpsFix(0.0, 3, alt_msl_m=1e7), GpsFix(0.2, 1, alt_msl_m=1e7)]
    c2: dict[str, int] = {}
    assert len(tidy("baro", baro, c2)) == 1 and c2["baro_implausible"] == 1
    # an invalid fix is kept (it tells the estimator there is none); an absurd "valid" one is not
    assert [g.fix_type for g in tidy("gps", gps, c2)] == [1] and c2["gps_implausible"] == 1


def test_tidy_tests_each_kind_by_its_own_limits_in_a_mixed_stream_and_takes_a_generator() -> None:
    nan = math.nan
    given = [
        ImuSample(0.0, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0),
        BaroSample(0.01, 95000.0, 20.0, 500.0),
        BaroSample(0.02, 5.0, 20.0, 500.0),  # pressure below the MS5611's range: implausible
        GpsFix(0.03, 3, alt_msl_m=1e7),  # a "valid" fix far above any vehicle: implausible
        GpsFix(0.04, 1, alt_msl_m=1e7),  # no fix: kept, whatever its altitude
        ImuSample(nan, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0),  # no time and past full scale: counted once, as no time
        ImuSample(0.05, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0),
    ]
    counters: dict[str, int] = {}
    kept = tidy("mixed", (s for s in given), counters)
    assert kept == [given[0], given[1], given[4]]
    assert counters == {"mixed_nonfinite": 1, "mixed_implausible": 3, "mixed_samples": 3}
    # an ordered clean stream: kept whole, in its order, nothing counted but its size
    clean = [ImuSample(0.005 * i, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0) for i in range(50)]
    c2: dict[str, int] = {}
    assert tidy("imu", clean, c2) == clean and c2 == {"imu_samples": 50}


def test_merge_puts_equal_times_imu_then_baro_then_gps_whatever_the_argument_order() -> None:
    rng = np.random.default_rng(7)
    # times on a coarse grid, so that many coincide within and across the streams
    def times(n: int) -> list[float]:
        return (np.sort(rng.integers(0, 40, n)) * 0.01).tolist()

    imu = [ImuSample(t, 0.0, 0.0, -9.8, 0.0, 0.0, float(i)) for i, t in enumerate(times(60))]
    baro = [BaroSample(t, 95000.0, 20.0, float(i)) for i, t in enumerate(times(20))]
    gps = [GpsFix(t, 3, alt_msl_m=float(i)) for i, t in enumerate(times(10))]
    rank = {ImuSample: 0, BaroSample: 1, GpsFix: 2}
    # what the merge promises, written as the sort it stands for (a stable sort on time, then kind)
    want = sorted([*imu, *baro, *gps], key=lambda x: (x.t_s, rank[type(x)]))
    for order in itertools.permutations((imu, baro, gps)):
        got = merge(*order)
        assert [id(x) for x in got] == [id(x) for x in want]
    assert merge(imu, [], gps) == sorted([*imu, *gps], key=lambda x: (x.t_s, rank[type(x)]))
    assert merge() == [] and merge([], []) == []


def test_the_engine_runs_the_service_estimator_unchanged(recorded: Path) -> None:
    """Feeding the same samples to a fresh Estimator by hand gives the replay's numbers."""
    log = load_log(recorded)
    cfg = NavConfig(mode="kalman")
    est = Estimator(cfg)
    sols = [s for s in (est.step(x) for x in log.samples) if s is not None and s.phase == PHASE_NAV]
    res = replay(log, ReplaySettings(nav=cfg))
    assert np.array_equal(res.modes["kalman"].alt_m, [s.alt_m for s in sols])


def test_reproduction_when_fixes_are_stamped_after_the_imu_samples_that_follow(tmp_path: Path) -> None:
    """A GPS fix stamped at reception can come before IMU samples older than itself in the stream."""
    out: list[ImuSample | BaroSample | GpsFix] = []
    for s in synthetic_samples(duration_s=30.0, imu_hz=100.0, seed=5):
        if isinstance(s, GpsFix):
            out.insert(len(out) - 3, s)
        else:
            out.append(s)
    n = record_run(tmp_path, out, NavConfig(), batch_s=0.05)
    rr = replay(load_log(tmp_path), ReplaySettings()).stats["modes"][DEFAULT_MODE]["reproduces_recording"]
    assert rr["solutions"] == n > 300 and rr["identical"] == n


def test_checkpoints_are_the_solutions_whichever_loop_takes_them(recorded: Path) -> None:
    """Every step kept, a checkpoint's numbers come from the state columns; with the loop trace on they
    come from Estimator.solution() at the step: the same, refused IMU samples and odd times included."""
    log = load_log(recorded)
    samples = list(log.samples)
    imu_at = [i for i, s in enumerate(samples) if type(s) is ImuSample]
    dup = samples[imu_at[3000]]
    bad = samples[imu_at[3500]]
    samples[imu_at[4000]] = ImuSample(math.nan, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0)  # no time at all
    samples[imu_at[3500]] = ImuSample(bad.t_s, math.nan, 0.0, -9.8, 0.0, 0.0, 0.0)  # refused: not a number
    samples.insert(imu_at[3000] + 1, dup)  # the same time again: refused (dt = 0)
    times = sorted({r.t_s for r in log.recorded} | {dup.t_s, bad.t_s, dup.t_s + 1e-4, -1.0, 1e9})
    cfg = mode_config(NavConfig(), DEFAULT_MODE)
    quick = run_mode(samples, cfg, 0.0, times)
    general = run_mode(samples, cfg, 0.0, times, loop_trace=True)
    assert len(quick.at_checkpoints) == len(times)
    assert quick.at_checkpoints == general.at_checkpoints
    assert np.array_equal(quick.alt_m, general.alt_m) and quick.counters == general.counters
    kept = dict(zip(times, quick.at_checkpoints, strict=True))
    assert kept[-1.0] is None and kept[1e9] is None and kept[dup.t_s + 1e-4] is None
    assert kept[dup.t_s] is not None and kept[dup.t_s][0] == dup.t_s  # its first, accepted, step
    assert kept[bad.t_s] is None  # refused: the service had a solution there, the replay has none
    assert quick.counters["inputs_rejected"] == 3 and sum(x is not None for x in quick.at_checkpoints) > 400


def test_an_imu_record_is_implausible_past_full_scale_or_not_a_number() -> None:
    ok = ImuSample(1.0, 0.1, -0.2, -9.8, 0.01, -0.02, 0.03)
    counters: dict[str, int] = {}
    bad_values = (math.nan, math.inf, -math.inf, 1e6, -1e6)
    bad = [ImuSample(2.0 + 0.01 * i, *(v if k == axis else 0.0 for k in range(6)))
           for i, (axis, v) in enumerate((axis, v) for axis in range(6) for v in bad_values)]
    edge = [ImuSample(3.0, ACCEL_LIMIT_MPS2 * 0.999, 0.0, 0.0, 0.0, 0.0, -GYRO_LIMIT_RADPS * 0.999)]
    kept = tidy("imu", [ok, *bad, *edge], counters)
    assert kept == [ok, *edge] and counters["imu_implausible"] == len(bad) == 30
