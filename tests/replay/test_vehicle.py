"""``hilnav fit`` and ``hilnav evaluate --cv`` (hilnav.replay.vehicle): the one-standard-error choice of
the bias walk, the fit → config round trip, leave-one-flight-out without leakage, and within_1sigma."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hilnav.cli import main
from hilnav.cmd.fit import config_text
from hilnav.cmd.replay import load_nav_config
from hilnav.nav import NavConfig
from hilnav.replay.evaluate import EvalSettings, summary, within_1sigma_counts
from hilnav.replay.vehicle import choose_walk, cross_validate, fit_vehicle, window_score
from hilnav.samples import GpsFix
from tests.calib.synthlog import synth_log

LOG171 = Path(__file__).resolve().parents[3] / "shared" / "data" / "log171.bin"
MODES = ("tanh", "kalman")


def _settings() -> EvalSettings:
    return EvalSettings(nav=NavConfig(), modes=MODES, windows=((70.0, 95.0), (110.0, 135.0)))


def _logs() -> list:  # type: ignore[type-arg]
    from sim.errmodels import ImuErrors

    return [dataclasses.replace(synth_log(seed=s, duration_s=160.0, flight_accel_noise_mps2=0.3,
                                          imu=ImuErrors(accel_noise_mps2=0.05, accel_bias_walk_mps2_per_rts=w)),
                                path=f"synthetic-{s}")
            for s, w in ((1, 0.003), (2, 0.01), (3, 0.001))]


# ------------------------------------------------------------------ the choice of the walk
def test_the_largest_walk_within_one_standard_error_is_chosen() -> None:
    rng = np.random.default_rng(0)
    base = list(rng.normal(0.0, 0.1, 40))
    # candidate 1 is better than 0 by far more than its error; 2 is worse than 1 by less than its error
    # (paired differences 0.001 ± 0.02: a mean of 0.001 against a standard error of 0.02/√40 = 0.003)
    scores = [[x + 0.2 for x in base], base, [x + 0.001 + 0.02 * (-1) ** k for k, x in enumerate(base)],
              [x + 0.3 for x in base]]
    assert choose_walk(scores) == 2
    # a larger walk clearly worse is not taken
    assert choose_walk([base, [x + 0.05 for x in base]]) == 0
    assert choose_walk([[], []]) is None


def test_a_failed_window_scores_as_ten_times_the_baseline() -> None:
    assert window_score(None, 0.5) == pytest.approx(0.5 * (math.log(10.0) + math.log(0.5)))
    assert window_score(0.25, 0.25) == pytest.approx(math.log(0.25))


# ------------------------------------------------------------------ fit -> config
@pytest.fixture(scope="module")
def fitted() -> tuple:  # type: ignore[type-arg]
    logs = _logs()
    fit, cands = fit_vehicle(logs, NavConfig(), _settings())
    return logs, fit, cands


def test_the_fit_round_trips_through_its_config(fitted: tuple, tmp_path: Path) -> None:  # type: ignore[type-arg]
    _, fit, cands = fitted
    path = tmp_path / "vehicle.toml"
    path.write_text(config_text(fit, 3), encoding="utf-8")
    nav = load_nav_config(str(path))
    assert nav.mode == fit.mode and nav.gain_source == "noise"
    for key, value in fit.nav.items():
        got = getattr(nav, key)
        assert got == (pytest.approx(value, rel=1e-3) if isinstance(value, float) else value), key
    # the mode written is the one with the best score, run at its own best walk
    assert fit.score_by_mode[fit.mode] == min(fit.score_by_mode.values())
    assert nav.accel_bias_rw_mps2_sqrt_s == pytest.approx(fit.rw_by_mode[fit.mode], rel=1e-3)
    assert fit.nav["accel_bias_rw_mps2_sqrt_s"] in cands.grid


def test_the_fit_medians_are_the_logs_own(fitted: tuple) -> None:  # type: ignore[type-arg]
    logs, fit, _ = fitted
    from hilnav.calib.fromlog import identify_log

    flight = sorted(identify_log(lg.samples).accel_flight_mps2 for lg in logs)
    assert fit.nav["accel_noise_mps2"] == pytest.approx(flight[1])


# ------------------------------------------------------------------ leave-one-flight-out
def _perturbed(log):  # type: ignore[no-untyped-def]
    """The same log with its GPS moved (a different flight as far as any fit can tell)."""
    samples = [dataclasses.replace(s, alt_msl_m=s.alt_msl_m + 0.02 * s.t_s, vz_down_mps=s.vz_down_mps - 0.02)
               if type(s) is GpsFix else s for s in log.samples]
    return dataclasses.replace(log, samples=samples)


def test_a_held_out_log_never_enters_its_own_fold() -> None:
    logs = _logs()
    settings = _settings()
    before = cross_validate(logs, NavConfig(), settings)
    changed = [_perturbed(logs[0]), *logs[1:]]
    after = cross_validate(changed, NavConfig(), settings)
    # the fold that holds log 0 out was fitted on logs 1 and 2 only: the same fit
    assert json.dumps(before["folds"][0]["fit"], sort_keys=True) == json.dumps(after["folds"][0]["fit"], sort_keys=True)
    # ...while the folds that train on log 0 see the change (so the check above can fail)
    assert any(json.dumps(before["folds"][i]["fit"], sort_keys=True) != json.dumps(after["folds"][i]["fit"],
                                                                                   sort_keys=True) for i in (1, 2))
    # the layout: per log ratios and one summary over the held-out evaluations
    assert [p["path"] for p in before["per_log"]] == ["synthetic-1", "synthetic-2", "synthetic-3"]
    assert [f["path"] for f in before["folds"]] == ["synthetic-1", "synthetic-2", "synthetic-3"]
    assert before["summary"] == summary(before["results"], MODES)


# ------------------------------------------------------------------ within_1sigma
def test_within_1sigma_counts_by_hand() -> None:
    err_a = np.array([0.5, -1.5, 2.0, np.nan, 0.1])
    std_a = np.array([1.0, 1.0, 2.0, 1.0, np.nan])
    err_v = np.array([0.2, np.nan, -0.3, 0.05, 0.4])
    std_v = np.array([0.1, 0.1, 0.3, 0.1, 0.5])
    assert within_1sigma_counts(err_a, err_v, std_a, std_v) == {
        "alt_n": 3, "alt_within": 2, "vz_n": 4, "vz_within": 3}


def test_within_1sigma_in_the_summary_pools_the_windows() -> None:
    from hilnav.replay.evaluate import LogResult, WindowResult

    def window(alt_n: int, alt_in: int, vz_n: int, vz_in: int) -> WindowResult:
        entry = {"alt_rms_m": 1.0, "vz_rms_mps": 0.5, "alt_n": alt_n, "alt_within": alt_in, "vz_n": vz_n,
                 "vz_within": vz_in}
        return WindowResult(0.0, 25.0, alt_n, {"kalman": entry},
                            {"baro_offset": {"alt_rms_m": 2.0}, "baro_derivative": {"vz_rms_mps": 1.0}}, None)

    lg = LogResult("x", [window(10, 7, 10, 5), window(30, 18, 20, 16)], {}, {}, [], 0.0)
    s = summary([lg], ("kalman",))["kalman"]
    assert s["within_1sigma"] == {"alt": pytest.approx(25 / 40), "vz": pytest.approx(21 / 30)}
    assert s["alt_ratio"] == pytest.approx(0.5) and s["vz_ratio"] == pytest.approx(0.5)


# ------------------------------------------------------------------ the commands
@pytest.mark.skipif(not LOG171.exists(), reason="shared flight log absent")
def test_fit_then_evaluate_with_its_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "vehicle.toml"
    assert main(["fit", str(LOG171), "-o", str(cfg), "--mode", "kalman", "--mode", "tanh", "--no-progress",
                 "--json", str(tmp_path / "fit.json")]) == 0
    text = cfg.read_text(encoding="utf-8")
    assert text.startswith("# hilnav fit on 1 log(s)") and "[nav]" in text
    doc = json.loads((tmp_path / "fit.json").read_text())
    assert doc["fit"]["mode"] in ("kalman", "tanh") and doc["grid"]
    out = tmp_path / "e.json"
    assert main(["evaluate", str(LOG171), "--config", str(cfg), "--mode", doc["fit"]["mode"], "--no-progress",
                 "--json", str(out)]) == 0
    ev = json.loads(out.read_text())
    assert ev["settings"]["nav"]["accel_bias_rw_mps2_sqrt_s"] == pytest.approx(
        doc["fit"]["nav"]["accel_bias_rw_mps2_sqrt_s"], rel=1e-3)


def test_cv_refuses_the_paper_experiment(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "nowhere.bin", "--cv", "--preset", "paper-experiment"]) == 2
    assert "--cv" in capsys.readouterr().err


def test_fit_needs_a_readable_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fit", str(tmp_path / "absent.bin"), "-o", str(tmp_path / "v.toml")]) == 1
    err = capsys.readouterr().err
    assert "absent.bin" in err and "nothing to fit" in err
    assert not (tmp_path / "v.toml").exists()
