"""hilnav.nav.config.NavConfig: every value range refused by name, the gain sets a law can reach checked for
stability, the GPS-valid and outage sets by gain source and law."""

from __future__ import annotations

import math

import pytest

from hilnav.nav.config import MODES, NavConfig
from hilnav.nav.gains import Gains, gains_from_tau, kf_gains


@pytest.mark.parametrize(("change", "message"), [
    ({"mode": "fast"}, "mode must be one of constant, tanh, sinh, kalman"),
    ({"gain_source": "guess"}, "gain_source must be manual, tau or noise"),
    ({"dmax_m": math.nan}, "dmax_m must be a finite number"),
    ({"align_s": 0.0}, "align_s must be > 0"),
    ({"baro_bias_sigma_m": -0.1}, "baro_bias_sigma_m must be >= 0"),
    ({"history_s": 61.0}, r"history_s must be within \(0, 60\]"),
    ({"noise_adapt_n": 2.5}, "noise_adapt_n must be an integer"),
    ({"noise_adapt_bound": 0.5}, r"noise_adapt_bound must be within \[1, 100\]"),
    ({"accel_bias_adapt_n": 10, "accel_bias_rw_mps2_sqrt_s": 0.0}, "accel_bias_adapt_n needs"),
    ({"lat_deg": 91.0}, r"lat_deg must be within \[-90, 90\]"),
    ({"adaptive_min_ratio": 1.5}, r"adaptive_min_ratio must be within \[0, 1\]"),
    ({"inflight_align_s": 6.0}, r"inflight_align_s must be within \[0, 5\]"),
    ({"outage_vrw_mps_sqrt_s": 11.0}, "outage_vrw_mps_sqrt_s must be <= 10.0"),
])
def test_a_value_out_of_range_is_refused_by_name(change: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        NavConfig().with_(**change)


def test_the_defaults_are_valid_in_every_mode() -> None:
    for mode in MODES:
        NavConfig(mode=mode)  # type: ignore[arg-type]


def test_an_unstable_gain_set_is_refused_naming_the_set() -> None:
    with pytest.raises(ValueError, match="nav gains"):
        NavConfig(c1=0.001, c2=1e-9, c3=5.0)  # Routh-Hurwitz: C1 C2 > C3 fails


def test_the_gain_source_decides_the_gps_valid_set() -> None:
    assert NavConfig(c1=0.5, c2=0.1, c3=0.005, mode="constant").gains == Gains(0.5, 0.1, 0.005)
    assert NavConfig(gain_source="tau", tau_s=20.0, mode="constant").gains == gains_from_tau(20.0)
    unresolved = NavConfig(gain_source="noise")
    with pytest.raises(ValueError, match="was not resolved"):
        unresolved.gains  # noqa: B018


def test_the_outage_set_is_explicit_or_the_dmax_rule_and_c3_stays() -> None:
    cfg = NavConfig(mode="sinh")
    rule = kf_gains(cfg.gains, "sinh", cfg.dmax_m, cfg.b_per_m, cfg.sinh_clamp_x)
    assert cfg.law == "sinh" and cfg.kf_gains == Gains(rule.c1, rule.c2, cfg.c3)
    explicit = cfg.with_(c1_kf=0.5, c2_kf=0.08)
    assert explicit.kf_gains == Gains(0.5, 0.08, cfg.c3)
    assert NavConfig(mode="kalman").law == "constant" and NavConfig(mode="kalman").kf_gains == NavConfig().gains


def test_the_sets_in_force_span_each_laws_multipliers() -> None:
    assert [w for w, _ in NavConfig(mode="constant").gain_sets_in_force()] == ["nav gains (GPS valid)"]
    tanh = NavConfig(mode="tanh", adaptive_min_ratio=0.25)
    sets = tanh.gain_sets_in_force()
    kf = tanh.kf_gains
    assert len(sets) == 6 and "floored at adaptive_min_ratio = 0.25" in sets[1][0]
    assert sets[1][1] == Gains(kf.c1 * 0.25, kf.c2 * 0.25, kf.c3) and sets[-1][1] == kf
    sinh = NavConfig(mode="sinh")
    top = sinh.gain_sets_in_force()[-1][1]
    assert top.c1 == pytest.approx(sinh.kf_gains.c1 * math.cosh(sinh.sinh_clamp_x)) and top.c3 == sinh.kf_gains.c3
