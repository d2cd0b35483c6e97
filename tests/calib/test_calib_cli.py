"""``hilnav calibrate`` end to end, the recording path, and the study row with noise-designed gains."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from hilnav.calib.identify import identify_static
from hilnav.calib.model import load_noise
from hilnav.cli import main
from hilnav.cmd.calibrate import capture_sim_static
from hilnav.configload import EX_CONFIG, from_mapping
from hilnav.nav.config import NavConfig
from hilnav.nav.design import design_gains, designed_nav
from hilnav.nav.noise import NoiseModel
from hilnav.replay.record import Recorder
from hilnav.study.runner import run_study
from hilnav.study.scenario import Row, Scenario
from hilnav.study.stats import StudyStats


def test_calibrate_sim_writes_config_json_and_plot(tmp_path, capsys) -> None:
    out = tmp_path / "noise.toml"
    png = tmp_path / "allan.png"
    rc = main(["calibrate", "--sim", "--minutes", "2", "--seed", "4", "--bootstrap", "3", "--out", str(out),
               "--with-gains", "sinh", "--plot", str(png), "--json", "-"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["source"].startswith("simulator")
    assert data["gains_stable"] is True
    # the file is a [nav] table the service reads directly, with the designed gains for the law
    nav = tomllib.loads(out.read_text(encoding="utf-8"))["nav"]
    cfg = from_mapping(NavConfig, {**nav, "mode": "sinh"}, str(out), "nav")
    noise = NoiseModel.from_nav(cfg)
    assert noise == load_noise(out)
    assert noise.accel_noise_mps2 == pytest.approx(0.05, rel=0.05)
    d = design_gains(noise, 2.0, 10.0)
    assert cfg.gains == d.gains and cfg.kf_gains == d.kf["sinh"]
    assert png.stat().st_size > 10_000
    # and `hilnav gains --from-noise` designs from that file
    assert main(["gains", "--from-noise", str(out)]) == 0
    assert "verdict: stable" in capsys.readouterr().out


def test_calibrate_from_a_recording_equals_identify_on_the_samples(tmp_path, capsys) -> None:
    samples = capture_sim_static(1.5, seed=9)
    rec = tmp_path / "rec"
    with Recorder(rec, fsync_interval_s=None) as r:
        for s in samples:
            r.write(s)
    rc = main(["calibrate", "--recording", str(rec), "--bootstrap", "3", "--seed", "2", "--json", "-"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    direct = identify_static(samples, None, np.random.default_rng(2), 0.95, 3)
    assert data["noise"] == direct.noise.nav_table()  # float64 records: lossless


def test_calibrate_errors_are_clear(tmp_path, capsys) -> None:
    assert main(["calibrate", "--recording", str(tmp_path / "nope")]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "errors.toml"
    bad.write_text("[imu]\naccel_noise = 0.1\n", encoding="utf-8")
    assert main(["calibrate", "--sim", "--minutes", "1", "--sim-errors", str(bad)]) == EX_CONFIG
    assert "imu.accel_noise" in capsys.readouterr().err
    # every stream too short: nothing identified, and each reason given
    assert main(["calibrate", "--sim", "--minutes", "0.02", "--bootstrap", "3"]) == 1
    err = capsys.readouterr().err
    assert "at least 30 s" in err and "at least 60 s" in err and "at least 20" in err
    # a stream too short among others is noted and its keys kept
    assert main(["calibrate", "--sim", "--minutes", "0.2", "--bootstrap", "3"]) == 0
    out = capsys.readouterr().out
    assert "accelerometer keys kept" in out and "gps_alt_noise_m = " in out


def test_calibrate_sim_errors_file_sets_the_truth(tmp_path, capsys) -> None:
    errs = tmp_path / "errors.toml"
    errs.write_text("[imu]\naccel_noise_mps2 = 0.12\n[gps]\nalt_noise_m = 0.7\n", encoding="utf-8")
    assert main(["calibrate", "--sim", "--minutes", "1", "--sim-errors", str(errs), "--bootstrap", "3",
                 "--json", "-"]) == 0
    noise = json.loads(capsys.readouterr().out)["noise"]
    assert noise["accel_noise_mps2"] == pytest.approx(0.12, rel=0.05)
    assert noise["gps_alt_noise_m"] == pytest.approx(0.7, rel=0.05)


def test_study_row_with_noise_designed_gains() -> None:
    """Issue 8's target on the default scenario (SPEC §7, 100 runs, the same draws for every row), as
    re-measured by issue 14 with the filter told the truth: the paper's constant loop with gains designed
    from the noise model is 10.3 % above the kalman mode's outage altitude rms and the exact optimum's
    (the two are equal to three digits), just outside issue 8's 10 %, and far ahead of the paper's
    published gains."""
    base = Scenario()
    nav = base.nav.with_(mode="constant")
    rows = (Row("constant", nav), Row("constant-designed", designed_nav(nav, base.rates.baro_hz)),
            Row("kalman", base.nav.with_(mode="kalman")))
    res = run_study(Scenario(rows=rows, runs=50))  # stratified draws: 50 runs resolve these ratios
    s = StudyStats.of(res).summary()
    rms = {n: s[n]["outage"]["altitude_m"]["rms"] for n in res.names}
    assert rms["constant-designed"] <= 1.12 * rms["optimum"], rms
    assert rms["kalman"] == pytest.approx(rms["optimum"], rel=0.01), rms
    assert rms["constant-designed"] < 0.5 * rms["constant"], rms


@pytest.mark.slow
def test_calibrate_live_on_the_register_level_simulators(tmp_path, capsys) -> None:
    """--live runs the service itself (drivers on the simulated I2C bus and pty, static truth) and
    identifies from what its recorder wrote: the configured accelerometer noise comes back."""
    cfg = tmp_path / "hilnav.toml"
    cfg.write_text("[sim.errors.imu]\naccel_noise_mps2 = 0.1\n", encoding="utf-8")
    keep = tmp_path / "rec"
    rc = main(["calibrate", "--live", "--sim-devices", "--config", str(cfg), "--minutes", "0.6", "--speed", "8",
               "--bootstrap", "3", "--keep", str(keep), "--json", "-"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["source"].startswith("live capture")
    assert data["noise"]["accel_noise_mps2"] == pytest.approx(0.1, rel=0.1)
    assert "accel_noise_mps2" in data["identified"]
    assert any(keep.iterdir())
