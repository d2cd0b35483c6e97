"""hilnav evaluate --preset paper-experiment: the paper's protocol (two outages of 11 s and 25 s, 10 s
apart) in every window, Table 3 per window and over all, tanh reported as a refused row (issue 14)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hilnav.cli import main
from hilnav.nav.config import MODES
from hilnav.presets import PAPER_EXPERIMENT
from hilnav.replay.evaluate import EvalSettings, evaluate_log, pooled_table3, report
from hilnav.study import experiment
from tests.calib.synthlog import synth_log

LOG171 = Path(__file__).resolve().parents[3] / "shared" / "data" / "log171.bin"


def _settings(**kw: object) -> EvalSettings:
    args: dict[str, object] = {"nav": PAPER_EXPERIMENT.apply(), "modes": tuple(MODES), "noise": "config",
                               "protocol": experiment.PROTOCOL, **kw}
    return EvalSettings(**args)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def protocol_result() -> object:
    return evaluate_log(synth_log(seed=8, duration_s=200.0), _settings(max_windows=2))


def test_each_window_is_the_protocol_and_tanh_is_a_refused_row(protocol_result: object) -> None:
    res = protocol_result
    assert res.windows, res.notes  # type: ignore[attr-defined]
    for w in res.windows:  # type: ignore[attr-defined]
        (a1, b1), (a2, b2) = w.outages
        assert (b1 - a1, a2 - b1, b2 - a2) == pytest.approx((11.0, 10.0, 25.0))
        assert (w.start_s, w.end_s) == pytest.approx((a1, b2))
        assert w.n == 36 * 5  # only the fixes of the two outages are the reference (5 Hz)
        tab = w.table3
        assert set(tab["modes"]) == {"constant", "sinh", "kalman"}
        assert "tanh" in tab["refused"] and "unstable" in tab["refused"]["tanh"]
        for entry in tab["modes"].values():
            assert [p["n"] for p in entry["windows"]] == [55, 125]
            for q in ("alt_m", "vz_mps"):
                cell = entry["both"][q]
                assert all(math.isfinite(cell[k]) for k in ("max", "min", "rms"))
                assert cell["min"] <= cell["max"] and cell["rms"] > 0
    assert "unstable" in res.refused["tanh"]  # type: ignore[attr-defined]
    # the placement and the initialisation the log had are said
    assert any("initialisation" in n and "not the paper's 360 s" in n for n in res.notes)  # type: ignore[attr-defined]


def test_the_fork_removes_gps_in_the_two_outages_only(protocol_result: object) -> None:
    # the same as replaying with GPS removed in exactly those two windows (the replay's protocol)
    from hilnav.replay.run import ReplaySettings, replay

    log = synth_log(seed=8, duration_s=200.0)
    w = protocol_result.windows[0]  # type: ignore[attr-defined]
    rep = replay(log, ReplaySettings(nav=PAPER_EXPERIMENT.apply(), modes=("sinh",), outages=tuple(w.outages)))
    got = w.table3["modes"]["sinh"]
    want = rep.stats["modes"]["sinh"]
    assert got["both"]["alt_m"]["rms"] == pytest.approx(want["outage"]["alt_m"]["rms"], rel=1e-9)
    for mine, theirs in zip(got["windows"], want["windows"]):
        assert mine["vz_mps"]["rms"] == pytest.approx(theirs["vz_mps"]["rms"], rel=1e-9)


def test_pooled_table3_and_json(protocol_result: object) -> None:
    res = protocol_result
    pooled = pooled_table3([res], experiment.PROTOCOL)  # type: ignore[list-item]
    n = sum(w.table3["modes"]["constant"]["both"]["n"] for w in res.windows)  # type: ignore[attr-defined]
    assert pooled["modes"]["constant"]["both"]["n"] == n
    worst = max(w.table3["modes"]["sinh"]["both"]["alt_m"]["max"] for w in res.windows)  # type: ignore[attr-defined]
    assert pooled["modes"]["sinh"]["both"]["alt_m"]["max"] == worst
    doc = json.loads(json.dumps(report([res], _settings(max_windows=2), 1.0), allow_nan=False))  # type: ignore[list-item]
    pe = doc["paper_experiment"]
    assert pe["protocol"]["outages_s"] == list(experiment.OUTAGES_S) and pe["protocol"]["gap_s"] == 10.0
    assert "tanh" in pe["table3"]["refused"]
    assert doc["logs"][0]["refused"]["tanh"].startswith("the config is refused")
    assert all(len(w["outages"]) == 2 for w in doc["logs"][0]["windows"])
    text = experiment.format_table3(pooled)
    assert "tanh (adaptive)" in text and "refused:" in text and "sinh (adaptive)" in text


def test_outage_at_places_one_protocol_or_says_why_not() -> None:
    log = synth_log(seed=8, duration_s=200.0)
    res = evaluate_log(log, _settings(outage_at_s=100.0, modes=("constant",)))
    (w,) = res.windows
    assert w.outages[0] == pytest.approx((100.0, 111.0)) and w.outages[1] == pytest.approx((121.0, 146.0))
    late = evaluate_log(log, _settings(outage_at_s=190.0, modes=("constant",)))
    assert late.windows == [] and "--outage-at 190" in late.notes[0]
    with pytest.raises(ValueError, match="paper_experiment"):
        EvalSettings(outage_at_s=100.0)
    with pytest.raises(ValueError, match="not windows"):
        _settings(windows=((10.0, 20.0),))


@pytest.mark.skipif(not LOG171.exists(), reason="shared flight log absent")
def test_cli_on_log171(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "pe.json"
    assert main(["evaluate", str(LOG171), "--mode", "all", "--preset", "paper-experiment", "--no-progress",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Table 3 (paper-experiment)" in text and "tanh refused" in text
    doc = json.loads(out.read_text())
    tab = doc["paper_experiment"]["table3"]
    assert set(tab["modes"]) == {"constant", "sinh", "kalman"} and "tanh" in tab["refused"]
    for entry in tab["modes"].values():
        for q in ("alt_m", "vz_mps"):
            assert all(math.isfinite(entry["both"][q][k]) for k in ("max", "min", "rms"))
