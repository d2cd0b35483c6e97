"""The shipped [nav] defaults are a real board: gains designed from the default noise model, every
mode stable; the paper preset is exactly the paper's simulation (Table 1, SPEC §4/§7)."""

from __future__ import annotations

import pytest

from hilnav.nav import NavConfig
from hilnav.nav.config import MODES
from hilnav.nav.design import design_gains
from hilnav.nav.noise import NoiseModel
from hilnav.presets import PAPER, get, nav_for


def test_default_gains_are_designed_from_the_default_noise() -> None:
    nav = NavConfig()
    d = design_gains(NoiseModel.from_nav(nav), nav.dmax_m, nav.baro_rate_hz, sinh_clamp_x=nav.sinh_clamp_x)
    assert (nav.c1, nav.c2, nav.c3) == pytest.approx((d.gains.c1, d.gains.c2, d.gains.c3), rel=2e-3)


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_navigates_a_flight_with_the_defaults(mode: str) -> None:
    # the discrete-loop stability check of every gain set in force passes, and the mode follows a
    # simulated board's 3-minute flight (tests/calib/synthlog.py) within 1 m and 0.3 m/s
    import numpy as np

    from hilnav.replay.run import mode_config, run_mode
    from tests.calib.synthlog import synth_log

    log = synth_log(seed=3, duration_s=180.0, flight_accel_noise_mps2=0.3)
    res = run_mode(log.samples, mode_config(NavConfig(), mode))
    assert log.reference is not None and res.t_s.size > 1000
    assert np.all(np.isfinite(res.alt_m)) and np.all(np.isfinite(res.vz_down_mps))
    flying = (res.t_s > 60.0) & (res.t_s < 175.0)  # aligned, airborne, inside the reference
    ref_alt, ref_vz = log.reference.at(res.t_s[flying])
    assert np.all(np.isfinite(ref_alt)) and np.sum(flying) > 1000
    assert np.max(np.abs(res.alt_m[flying] - ref_alt)) < 1.0
    assert np.max(np.abs(res.vz_down_mps[flying] - ref_vz)) < 0.3


def test_the_paper_preset_is_table_1_and_the_simulation_gains() -> None:
    p = PAPER.apply()
    assert (p.c1, p.c2, p.c3) == (0.03, 3.124e-4, 1.2e-6)
    assert (p.accel_noise_mps2, p.baro_noise_m, p.gps_alt_noise_m) == (0.05, 1.0, 0.05)
    assert (p.baro_bias_sigma_m, p.baro_bias_tau_s, p.gps_vel_noise_mps) == (0.05, 300.0, 1e-3)
    assert p.baro_offset_tau_s == 0.0 and p.mode == "sinh" and p.gain_source == "manual"
    for mode in MODES:
        p.with_(mode=mode)


def test_presets_lay_over_a_config_and_refuse_unknown_names() -> None:
    base = NavConfig().with_(align_s=12.0)
    out = nav_for("paper", base)
    assert out.align_s == 12.0 and out.c1 == 0.03
    assert nav_for(None, base) is base
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        get("nope")


def test_the_study_keeps_the_papers_settings() -> None:
    from hilnav.study.scenario import Scenario, scenario_from_mapping

    scen = Scenario()
    assert scen.nav.c1 == 0.03 and scen.nav.baro_noise_m == 1.0 and scen.nav.baro_offset_tau_s == 0.0
    assert all(r.nav.baro_offset_tau_s == 0.0 for r in scen.rows)
    from_file = scenario_from_mapping({"nav": {"dmax_m": 2.0}})
    assert from_file.nav.accel_noise_mps2 == 0.05 and from_file.nav.gps_alt_noise_m == 0.05


def test_the_shipped_defaults_are_the_corpus_fit() -> None:
    # `hilnav fit` on the corpus (the golden fit_corpus, re-run by tests/golden when the data is there)
    # is what a user gets: its mode, its bias walk and its noise medians, to the 4 digits written
    import json
    from pathlib import Path

    fit = json.loads((Path(__file__).resolve().parents[1] / "golden" / "fit_corpus.json").read_text())["fit"]
    nav = NavConfig()
    assert nav.mode == fit["mode"]
    for key, value in fit["nav"].items():
        if key in ("mode", "gain_source"):
            continue
        assert getattr(nav, key) == pytest.approx(value, rel=1e-3), key
