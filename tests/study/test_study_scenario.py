"""The SPEC §7 scenario: the truth profile, the defaults and the TOML scenario file."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hilnav.configload import ConfigError
from hilnav.study.scenario import (
    SPEC_OUTAGES,
    Profile,
    Rates,
    Scenario,
    load_scenario,
    scenario_from_mapping,
    scenario_toml,
    with_outage_length,
)


def test_default_profile_matches_spec_range_and_speed():
    # SPEC §7: range ≈ 308–740 m, |V| ≤ 12 m/s, from 500 m, 600 s
    p = Profile()
    h, v, a = p.truth(np.arange(0.0, 600.0 + 1e-9, 0.01))
    assert h[0] == pytest.approx(500.0)
    assert h.min() == pytest.approx(308.0, abs=0.5)
    assert h.max() == pytest.approx(740.0, abs=0.5)
    assert np.abs(v).max() == pytest.approx(12.0, abs=0.01)
    assert np.abs(a).max() == pytest.approx(4.0, abs=1e-9)
    assert v[-1] == pytest.approx(0.0, abs=1e-9)


def test_truth_is_kinematically_consistent():
    # The smoothed acceleration is piecewise linear with its corners on this grid (pulse edges ± 0.5 s),
    # so the trapezoid rule integrates it exactly, and v (piecewise quadratic) integrates exactly with
    # the trapezoid rule's end correction -dt²·Δa/12: v and h must follow from a to rounding error.
    p = Profile()
    dt = 0.01
    t = np.arange(60001) * dt
    h, v, a = p.truth(t)
    dv = v[1:] - v[:-1]
    assert np.max(np.abs(dv - dt * (a[1:] + a[:-1]) / 2)) < 1e-9
    dh = h[1:] - h[:-1]
    assert np.max(np.abs(dh - (dt * (v[1:] + v[:-1]) / 2 - dt * dt * (a[1:] - a[:-1]) / 12))) < 1e-7
    # the 1 s moving average turns each step of a into a ramp: the jerk never exceeds 4 m/s² per 1 s
    assert np.max(np.abs(np.diff(a))) <= 4.0 * dt + 1e-9


def test_truth_of_one_pulse_by_hand():
    # one pulse of 2 m/s² from 10 s to 14 s, smoothed 1 s: Δv = 8 m/s, and after it h rises at 8 m/s
    p = Profile(duration_s=30.0, alt0_m=0.0, pulses=((10.0, 4.0, 2.0),))
    h, v, a = p.truth(np.array([0.0, 9.5, 12.0, 20.0]))
    assert a.tolist() == pytest.approx([0.0, 0.0, 2.0, 0.0])
    assert v[3] == pytest.approx(8.0)
    # the centred smoothing keeps the pulse's centre at 12 s: h(20) = 8 m/s × (20 - 12) s
    assert h[3] == pytest.approx(64.0)


def test_truth_with_a_pulse_starting_at_zero_starts_from_rest():
    p = Profile(duration_s=10.0, alt0_m=100.0, vz_up0_mps=1.0, pulses=((0.0, 2.0, 1.0),))
    h, v, _ = p.truth(np.array([0.0]))
    assert h[0] == pytest.approx(100.0)
    assert v[0] == pytest.approx(1.0)


def test_defaults_reproduce_spec_section_7():
    s = Scenario()
    assert s.runs == 100 and s.settle_s == 20.0
    assert s.outages == SPEC_OUTAGES == ((150.0, 210.0), (420.0, 480.0))
    assert (s.rates.imu_hz, s.rates.baro_hz, s.rates.gps_hz, s.rates.stats_hz) == (100.0, 10.0, 10.0, 10.0)
    assert [r.name for r in s.rows] == ["constant", "tanh", "sinh", "kalman", "constant-designed", "sinh-paper-kf"]
    assert s.row("constant-designed").nav.gain_source == "manual"  # designed from the noise keys
    assert s.row("constant-designed").nav.c1 > 5 * s.row("constant").nav.c1
    assert [r.nav.mode for r in s.rows] == ["constant", "tanh", "sinh", "kalman", "constant", "sinh"]
    assert s.row("sinh-paper-kf").nav.kf_gains.c1 == 0.017 and s.row("sinh-paper-kf").nav.kf_gains.c2 == 2e-4
    e = s.errors
    assert (e.imu.accel_noise_mps2, e.imu.accel_bias_mps2) == (0.05, 1e-4)
    assert (e.gps.alt_noise_m, e.gps.alt_bias_m, e.gps.vel_noise_mps, e.gps.vel_bias_mps) == (0.05, 1e-4, 1e-3, 1e-5)
    assert (e.baro.noise_m, e.baro.bias_m, e.baro.bias_tau_s) == (1.0, 0.05, 300.0)
    assert s.gps_valid(np.array([149.9, 150.0, 209.9, 210.0, 450.0])).tolist() == [True, False, False, True, False]


def test_rates_must_divide_the_imu_rate():
    with pytest.raises(ValueError, match=r"rates.baro_hz = 30.0 Hz must divide rates.imu_hz"):
        Rates(baro_hz=30.0)
    assert Rates(imu_hz=200.0, gps_hz=5.0).decimation("gps_hz") == 40


def test_rows_from_toml_merge_over_nav(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        'runs = 4\nreference_row = "lin"\n[nav]\ndmax_m = 2.5\n'
        '[[rows]]\nname = "lin"\nmode = "constant"\n'
        '[[rows]]\nname = "soft"\nmode = "sinh"\nc1_kf = 0.02\n'
        "[errors.baro]\nnoise_m = 2.0\n"
    )
    s = load_scenario(str(path))
    assert s.runs == 4 and s.reference_row == "lin"
    assert [r.name for r in s.rows] == ["lin", "soft"]
    assert s.row("soft").nav.dmax_m == 2.5 and s.row("soft").nav.c1_kf == 0.02
    assert s.row("lin").nav.mode == "constant" and s.row("lin").nav.dmax_m == 2.5
    assert s.errors.baro.noise_m == 2.0


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"rnus": 4}, r"key 'rnus': unknown key"),
        ({"rows": [{"mode": "sinh"}]}, r"rows\[0\].name"),
        ({"rows": [{"name": "a", "mode": "cubic"}]}, r"rows\[0\].mode"),
        ({"rows": [{"name": "a"}, {"name": "a"}]}, r"duplicate names \['a'\]"),
        ({"reference_row": "nope"}, r"reference_row = 'nope' is not a row"),
        ({"outages": [[210.0, 150.0]]}, r"outages\[0\]"),
        ({"outages": [[100.0, 200.0], [150.0, 250.0]]}, r"overlaps"),
        ({"runs": 1}, r"runs must be >= 2"),
        ({"errors": {"baro": {"noise_m": -1.0}}}, r"noise_m must be a finite number >= 0"),
        ({"nav": {"c1": -0.1}}, r"nav"),
    ],
)
def test_bad_scenarios_are_refused_with_the_key_named(data, match):
    with pytest.raises(ConfigError, match=match):
        scenario_from_mapping(data, "test.toml")


def test_scenario_toml_round_trips(tmp_path):
    s = scenario_from_mapping({
        "seed": 7,
        "rows": [{"name": "c", "mode": "constant"}, {"name": "s2", "mode": "sinh", "dmax_m": 2.5}],
        "reference_row": "c",
        "profile": {"pulses": [[10, 2, 1.0]], "duration_s": 100.0},
        "outages": [[20.0, 40.0]],
    })
    path = tmp_path / "dump.toml"
    path.write_text(scenario_toml(s))
    assert load_scenario(str(path)) == s


def test_outage_sweep_keeps_the_starts_and_refuses_what_does_not_fit():
    s = Scenario()
    assert with_outage_length(s, 30.0).outages == ((150.0, 180.0), (420.0, 450.0))
    with pytest.raises(ValueError, match=r"outage length 300\.0 s does not fit"):
        with_outage_length(s, 300.0)
    with pytest.raises(ValueError, match="at least one outage window"):
        with_outage_length(dataclasses.replace(s, outages=()), 30.0)


def test_the_example_scenario_loads():
    from pathlib import Path

    import hilnav.study

    path = Path(hilnav.study.__file__).parent / "examples" / "gain_shapes.toml"
    s = load_scenario(str(path))
    assert [r.name for r in s.rows] == ["constant", "tanh", "sinh", "sinh-dmax1", "const-0.04", "const-0.05"]
    assert s.row("sinh-dmax1").nav.dmax_m == 1.0 and s.row("const-0.05").nav.c1 == 0.0512
