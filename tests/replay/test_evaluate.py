"""hilnav evaluate: baselines against hand-computed values, window selection, the JSON layout, and a
mode that raises on a window reported for that window."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.nav import NavConfig
from hilnav.replay.evaluate import (
    EvalSettings,
    Streams,
    baro_derivative_vz_down,
    baro_offset_alt,
    evaluate_log,
    report,
    rms,
    select_windows,
    smoothed_baro_vz_up,
    summary,
)
from tests.calib.synthlog import synth_log

LOG171 = Path(__file__).resolve().parents[3] / "shared" / "data" / "log171.bin"


def _streams(bt: np.ndarray, ba: np.ndarray, gt: np.ndarray, ga: np.ndarray, gv: np.ndarray) -> Streams:
    nan = np.full(np.shape(gt), np.nan)
    return Streams(bt, ba, gt, ga, gv, nan, nan.copy())


def test_baro_offset_baseline_by_hand() -> None:
    bt = np.arange(0.0, 60.0, 0.1)
    ba = 0.1 * bt
    gt = np.arange(0.0, 60.0, 0.2)
    # GPS = baro + 2 ± 0.5 alternately: the pre-window mean is exactly 2 (an even count of fixes)
    wiggle = np.where(np.arange(gt.size) % 2 == 0, 0.5, -0.5)
    ga = 0.1 * gt + 2.0 + wiggle
    st = _streams(bt, ba, gt, ga, np.full(gt.size, np.nan))
    est = baro_offset_alt(st, 30.0, 40.0)
    sel = st.fixes_in(30.0, 40.0)
    assert est.size == 50
    np.testing.assert_allclose(est, 0.1 * gt[sel] + 2.0, atol=1e-9)
    assert rms(est - ga[sel]) == pytest.approx(0.5)
    # an offset of the whole GPS moves the baseline, not its error
    st2 = _streams(bt, ba, gt, ga + 7.0, np.full(gt.size, np.nan))
    assert rms(baro_offset_alt(st2, 30.0, 40.0) - (ga + 7.0)[sel]) == pytest.approx(0.5)


def test_baro_offset_uses_only_the_20_s_before_the_window() -> None:
    bt = np.arange(0.0, 60.0, 0.1)
    gt = np.arange(0.0, 60.0, 0.2)
    ga = np.where(gt < 10.0, 50.0, 3.0)  # an offset of 50 m before t = 10 s must not count
    st = _streams(bt, np.zeros(bt.size), gt, ga, np.full(gt.size, np.nan))
    np.testing.assert_allclose(baro_offset_alt(st, 30.0, 35.0), 3.0)
    # with no fix before the window: no baseline
    assert np.all(np.isnan(baro_offset_alt(st, 0.0, 5.0)))


def test_baro_derivative_baseline_by_hand() -> None:
    bt = np.arange(0.0, 20.0, 0.1)
    ba = bt**2  # central differences are exact on a quadratic: d/dt = 2t in the interior
    gt = np.arange(2.0, 18.0, 0.2)
    st = _streams(bt, ba, gt, np.zeros(gt.size), np.zeros(gt.size))
    up = smoothed_baro_vz_up(st)
    # the centred 1 s mean of 2t over t-0.5 .. t+0.5 is 2t
    i = int(np.argmin(np.abs(bt - 5.0)))
    assert up[i] == pytest.approx(10.0)
    # down-positive, interpolated at the fix times
    np.testing.assert_allclose(baro_derivative_vz_down(st, gt), -2.0 * gt, atol=1e-9)
    # the ends: numpy.gradient's one-sided differences, averaged with the neighbours within 0.5 s
    d = np.gradient(ba, bt)
    assert up[0] == pytest.approx(np.mean(d[:6]))
    # against a GPS VZ of truth + 0.3 alternately: rms 0.3
    gv = -2.0 * gt + np.where(np.arange(gt.size) % 2 == 0, 0.3, -0.3)
    assert rms(baro_derivative_vz_down(st, gt) - gv) == pytest.approx(0.3)


def _flight(gps_drop: tuple[float, float] | None = None, glitch_t: float | None = None) -> Streams:
    bt = np.arange(0.0, 300.0, 0.1)
    ba = np.where((bt > 40.0) & (bt < 260.0), 10.0, 0.0)
    gt = np.arange(0.0, 300.0, 0.2)
    keep = np.ones(gt.size, dtype=bool)
    if gps_drop is not None:
        keep &= ~((gt >= gps_drop[0]) & (gt < gps_drop[1]))
    gt = gt[keep]
    ga = 100.0 + np.interp(gt, bt, ba)
    if glitch_t is not None:
        ga[int(np.argmin(np.abs(gt - glitch_t)))] += 5.0
    return _streams(bt, ba, gt, ga, np.zeros(gt.size))


def test_windows_airborne_spread_and_non_overlapping() -> None:
    st = _flight()
    w = select_windows(st, 25.0, 4)
    assert len(w) == 4
    for a, b in w:
        assert b - a == pytest.approx(25.0)
        assert a >= 40.0 and b <= 260.0  # airborne throughout
    starts = [a for a, _ in w]
    assert all(b2 - b1 >= 25.0 for b1, b2 in itertools.pairwise(starts))
    # spread: the first in the first quarter of the flight, the last in the last quarter
    assert starts[0] < 100.0 and starts[-1] > 190.0
    assert len(select_windows(st, 25.0, 2)) == 2


def test_windows_avoid_gps_dropouts_and_glitches() -> None:
    st = _flight(gps_drop=(100.0, 110.0), glitch_t=180.0)
    w = select_windows(st, 25.0, 8)
    assert w
    for a, b in w:
        # GPS at >= 80 % of its rate: the 10 s dropout covers at most 20 % of the window and of the
        # 20 s before it (one fix of rounding)
        def lost(lo: float, hi: float) -> float:
            return max(0.0, min(hi, 110.0) - max(lo, 100.0))

        assert lost(a, b) <= 0.2 * 25.0 + 0.2 and lost(a - 20.0, a) <= 0.2 * 20.0 + 0.2
        # the glitch at 180 s neither inside nor in the 20 s before
        assert not (a - 20.0 <= 180.0 < b)


def test_no_window_on_the_ground_or_without_gps() -> None:
    bt = np.arange(0.0, 100.0, 0.1)
    st = _streams(bt, np.zeros(bt.size), np.arange(0.0, 100.0, 0.2), np.full(500, 100.0), np.zeros(500))
    assert select_windows(st) == []
    assert select_windows(_streams(bt, np.zeros(bt.size), np.zeros(0), np.zeros(0), np.zeros(0))) == []


@pytest.fixture(scope="module")
def synthetic_result() -> tuple[object, EvalSettings]:
    log = synth_log(seed=7, duration_s=160.0, flight_accel_noise_mps2=0.3)
    settings = EvalSettings(nav=NavConfig(), modes=("constant", "kalman"), windows=((70.0, 95.0), (110.0, 135.0)))
    return evaluate_log(log, settings), settings


def test_json_layout(synthetic_result: tuple[object, EvalSettings]) -> None:
    res, settings = synthetic_result
    doc = json.loads(json.dumps(report([res], settings, 1.0)))  # type: ignore[list-item]
    assert set(doc) >= {"logs", "summary"}
    (lg,) = doc["logs"]
    assert lg["path"] == "synthetic"
    assert len(lg["windows"]) == 2
    for w in lg["windows"]:
        assert set(w) >= {"start_s", "end_s", "n", "modes", "baselines", "autopilot"}
        assert w["n"] == 125  # 25 s of 5 Hz fixes
        assert set(w["modes"]) == {"constant", "kalman"}
        for e in w["modes"].values():
            assert set(e) >= {"alt_rms_m", "vz_rms_mps"}
            assert e["alt_rms_m"] > 0 and e["vz_rms_mps"] > 0
        assert set(w["baselines"]) == {"baro_offset", "baro_derivative"}
        assert w["baselines"]["baro_offset"]["alt_rms_m"] > 0
        assert w["baselines"]["baro_derivative"]["vz_rms_mps"] > 0
        assert set(w["autopilot"]) >= {"alt_rms_m", "vz_rms_mps"}
    assert set(doc["summary"]) == {"constant", "kalman", "autopilot"}
    for s in doc["summary"].values():
        assert set(s) >= {"alt_ratio", "vz_ratio", "windows"}
        assert s["windows"] == 2


def test_summary_is_the_geometric_mean_of_the_ratios(synthetic_result: tuple[object, EvalSettings]) -> None:
    res, settings = synthetic_result
    s = summary([res], settings.modes)  # type: ignore[list-item]
    ws = res.windows  # type: ignore[attr-defined]
    ratios = [w.modes["kalman"]["alt_rms_m"] / w.baselines["baro_offset"]["alt_rms_m"] for w in ws]
    assert s["kalman"]["alt_ratio"] == pytest.approx(math.sqrt(ratios[0] * ratios[1]))


def test_a_mode_that_raises_is_reported_for_its_windows() -> None:
    log = synth_log(seed=8, duration_s=160.0)

    class Poison:  # the estimator refuses an unknown sample type (TypeError)
        t_s = 115.0

    i = next(k for k, s in enumerate(log.samples) if s.t_s > 115.0)
    log.samples.insert(i, Poison())  # type: ignore[arg-type]
    settings = EvalSettings(modes=("constant",), windows=((60.0, 85.0), (110.0, 120.0), (130.0, 140.0)))
    res = evaluate_log(log, settings)
    first, second, third = (w.modes["constant"] for w in res.windows)
    assert "error" not in first and first["alt_rms_m"] is not None
    assert "raised in the window" in second["error"] and "TypeError" in second["error"]
    assert "raised before the window" in third["error"]
    s = summary([res], ("constant",))
    assert s["constant"]["failed"] == 2 and s["constant"]["windows"] == 3


def test_a_copy_per_window_equals_a_separate_replay() -> None:
    # the method of the module docstring: identical to replaying with only that window removed
    from hilnav.replay.run import ReplaySettings, replay

    log = synth_log(seed=9, duration_s=120.0)
    res = evaluate_log(log, EvalSettings(modes=("sinh",), windows=((60.0, 85.0),)))
    rep = replay(log, ReplaySettings(modes=("sinh",), outages=((60.0, 85.0),)))
    assert res.windows[0].modes["sinh"]["alt_rms_m"] == pytest.approx(
        rep.stats["modes"]["sinh"]["windows"][0]["alt_m"]["rms"], rel=1e-12)


@pytest.mark.skipif(not LOG171.exists(), reason="shared flight log absent")
def test_cli_on_a_real_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "e.json"
    rc = main(["evaluate", str(LOG171), "--mode", "kalman", "--mode", "sinh", "--windows", "120:145",
               "--json", str(out), "--csv", str(tmp_path / "e.csv"), "--plot", str(tmp_path / "plots")])
    assert rc == 0
    doc = json.loads(out.read_text())
    (w,) = doc["logs"][0]["windows"]
    assert w["start_s"] == 120.0 and w["n"] > 100
    assert doc["summary"]["kalman"]["windows"] == 1
    assert doc["logs"][0]["noise"]["gps_alt_source"] == "residual against the baro"
    text = capsys.readouterr().out
    assert "summary" in text and "autopilot" in text
    rows = (tmp_path / "e.csv").read_text().splitlines()
    assert rows[0].startswith("log,start_s,end_s,n,estimate")
    assert len(rows) == 1 + 5  # kalman, sinh, autopilot, two baselines
    assert (tmp_path / "plots" / "ratios.png").stat().st_size > 0
    assert len(list((tmp_path / "plots").glob("log171_*.png"))) == 1
    # --json - : stdout is pure JSON
    assert main(["evaluate", str(LOG171), "--mode", "kalman", "--windows", "120:145", "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["summary"]["kalman"]["windows"] == 1


def test_cli_refuses_bad_windows(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["evaluate", "x.bin", "--windows", "30:20"])
    assert "START < END" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "x.bin", "--max-windows", "0"])


def test_cli_names_a_missing_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(tmp_path / "nope.bin")]) == 1
    assert "nope.bin" in capsys.readouterr().err
