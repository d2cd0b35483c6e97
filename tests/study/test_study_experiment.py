"""The paper's experiment as a protocol (``--preset paper-experiment``, SPEC §8, issue 14)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilnav.cli import main
from hilnav.nav.config import NavConfig
from hilnav.presets import PRESETS, nav_for
from hilnav.study import experiment

LOG171 = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "log171.bin"
needs_log = pytest.mark.skipif(not LOG171.exists(), reason="../shared/data/log171.bin is not here")


def test_the_preset_has_table_3_gains_and_its_tanh_set_is_refused():
    nav = nav_for(experiment.PRESET)
    assert experiment.PRESET in PRESETS
    assert (nav.mode, nav.c1, nav.c2, nav.c3) == ("sinh", 0.04, 0.8e-3, 1.25e-6)
    assert (nav.kf_gains.c1, nav.kf_gains.c2, nav.dmax_m) == (0.035, 3.2e-4, 1.25)
    nav.with_(mode="constant")  # valid
    # issue 14: the experiment's outage set floored at adaptive_min_ratio under tanh is unstable
    with pytest.raises(ValueError, match="tanh KF set floored"):
        nav.with_(mode="tanh")
    assert isinstance(NavConfig(), NavConfig)


def test_only_the_refused_modes_are_dropped():
    nav = nav_for(experiment.PRESET)
    kept, refused = experiment.runnable_modes(nav, ("constant", "tanh", "sinh", "kalman"))
    assert kept == ("constant", "sinh", "kalman")
    assert refused[0][0] == "tanh" and "Routh–Hurwitz" in refused[0][1]
    with pytest.raises(ValueError, match="every mode is refused"):
        experiment.runnable_modes(nav, ("tanh",))


def test_the_two_outages_are_11_s_and_25_s_10_s_apart():
    assert experiment.windows_from(100.0) == ((100.0, 111.0), (121.0, 146.0))
    assert experiment.span_s() == 46.0


@pytest.fixture(scope="module")
def log171():
    from hilnav.replay.detect import load_log

    return load_log(str(LOG171))


@needs_log
def test_plan_places_the_outages_in_flight_or_where_asked(log171):
    windows, notes = experiment.plan(log171, None, 215.0, None)
    (a0, a1), (b0, b1) = windows
    assert (a1 - a0, b0 - a1, b1 - b0) == pytest.approx((11.0, 10.0, 25.0))
    assert b1 <= 215.0 and a0 > 45.0  # after the first fix (45 s), before the cut
    assert any("not the paper's 360 s" in n for n in notes)  # log171 flies 3 min: say so
    windows, notes = experiment.plan(log171, None, 215.0, 120.0)
    assert windows[0] == (120.0, 131.0) and "--outage-at" in notes[0]
    with pytest.raises(ValueError, match="--outage-at 200"):
        experiment.plan(log171, None, 215.0, 200.0)  # 200 + 46 s passes the cut


@needs_log
def test_replay_prints_table_3_and_draws_fig_8_and_fig_4(tmp_path, capsys):
    rep_path = tmp_path / "r.json"
    plot = tmp_path / "log171.png"
    assert main(["replay", str(LOG171), "--preset", "paper-experiment", "--to", "215", "--plot", str(plot),
                 "--json", str(rep_path)]) == 0
    out = capsys.readouterr().out
    assert "Table 3 (paper-experiment)" in out and "sinh (adaptive)" in out and "paper adaptive" in out
    assert "initialisation:" in out
    rep = json.loads(rep_path.read_text())
    tab = rep["paper_experiment"]["table3"]
    assert set(tab["modes"]) == {"constant", "sinh"}
    for entry in tab["modes"].values():
        assert entry["both"]["n"] > 100 and len(entry["windows"]) == 2
        assert entry["both"]["alt_m"]["min"] <= entry["both"]["alt_m"]["max"]
    assert tab["paper"]["constant"]["alt_m"]["rms"] == 1.114
    for name in ("log171.png", "log171_fig8.png", "log171_fig4.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_outage_options_that_do_not_go_together(capsys):
    assert main(["replay", "x.bin", "--outage-at", "100"]) == 2
    assert "--outage-at places the outages of --preset paper-experiment" in capsys.readouterr().err
    assert main(["replay", "x.bin", "--preset", "paper-experiment", "--outage", "10:20"]) == 2
    assert "move them with --outage-at" in capsys.readouterr().err
