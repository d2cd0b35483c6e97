"""The damping loop's gains against SPEC §4/§5 numbers."""

import math

import numpy as np
import pytest

from hilnav.atmosphere import normal_gravity_mps2
from hilnav.nav import NavConfig
from hilnav.nav.gains import (
    PAPER_EXP,
    PAPER_EXP_KF,
    PAPER_SIM,
    PAPER_SIM_SINH_KF,
    PAPER_SIM_TANH_KF,
    Gains,
    UnstableGains,
    check_stability,
    gains_from_poles,
    gains_from_tau,
    kf_gains,
    poles,
    routh_hurwitz,
)
from hilnav.nav.gravity import C0_PER_S2
from hilnav.nav.laws import Law, law_value, multiplier_array, multiplier_scalar


def test_c0_and_gravity():
    assert pytest.approx(3.075e-6, rel=1e-3) == C0_PER_S2
    assert normal_gravity_mps2(0.0) == pytest.approx(9.7803253359)
    assert normal_gravity_mps2(math.pi / 2) == pytest.approx(9.8321849378, rel=1e-9)
    # free-air gradient ≈ -3.086e-6 1/s² per m
    g0 = normal_gravity_mps2(math.radians(45), 0.0)
    assert (normal_gravity_mps2(math.radians(45), 1000.0) - g0) / 1000.0 == pytest.approx(-3.086e-6, rel=2e-3)


def test_gains_from_tau_matches_issue_example():
    g = gains_from_tau(100.0)
    assert g.c1 == pytest.approx(0.03)
    assert g.c2 == pytest.approx(3e-4 + C0_PER_S2)
    assert g.c3 == pytest.approx(1e-6)
    assert np.allclose(poles(g), [-0.01, -0.01, -0.01], atol=1e-6)


def test_poles_round_trip():
    p = (-0.02, -0.005 + 0.003j, -0.005 - 0.003j)
    g = gains_from_poles(*p)
    got = sorted(poles(g), key=lambda z: (z.real, z.imag))
    assert np.allclose(got, sorted(p, key=lambda z: (z.real, z.imag)), atol=1e-9)
    with pytest.raises(ValueError, match="conjugate"):
        gains_from_poles(-0.01, -0.01 + 0.01j, -0.02 + 0.01j)


@pytest.mark.parametrize(
    ("g", "expected"),
    [
        (PAPER_SIM, [-0.0141, -0.00795 + 0.00468j, -0.00795 - 0.00468j]),
        (PAPER_SIM_TANH_KF, [-0.0476, -0.0099, -0.0026]),
        (PAPER_SIM_SINH_KF, [-0.0095, -0.0037 + 0.0106j, -0.0037 - 0.0106j]),
        (PAPER_EXP_KF, [-0.0239, -0.0055 + 0.0047j, -0.0055 - 0.0047j]),
    ],
)
def test_paper_sets_poles_and_stability(g, expected):
    got = poles(g)
    for z in expected:
        assert min(abs(got - z)) < 1.5e-4, (got, z)
    check_stability(g)
    assert all(ok for _, ok in routh_hurwitz(g))


def test_paper_simulation_constant_set_has_no_three_real_poles():
    # erratum (SPEC §4): the text says three real poles
    assert sum(abs(z.imag) > 0 for z in poles(PAPER_SIM)) == 2


def test_routh_hurwitz_names_the_failing_condition():
    with pytest.raises(UnstableGains, match=r"C2 > c0"):
        check_stability(Gains(0.03, 1e-6, 1.2e-6))
    with pytest.raises(UnstableGains, match=r"C1 \(C2 - c0\) > C3"):
        check_stability(Gains(0.001, 1e-4, 1e-6))
    with pytest.raises(UnstableGains, match=r"C3 > 0"):
        check_stability(Gains(0.03, 3e-4, -1e-7))
    with pytest.raises(UnstableGains, match="C1 > 0"):
        check_stability(Gains(-0.03, 3e-4, 1e-7))
    # a condition the paper omits: C1, C3 > 0 but C1(C2-c0) < C3 is unstable — confirm with the roots
    g = Gains(0.001, 1e-4, 1e-6)
    assert max(z.real for z in poles(g)) > 0


def test_unstable_config_is_refused():
    with pytest.raises(ValueError, match="C2 > c0"):
        NavConfig(c2=1e-6)
    with pytest.raises(ValueError, match="tanh KF set"):
        NavConfig(mode="tanh", c1_kf=0.06, c2_kf=1e-6)


def test_dmax_rule_reproduces_paper_numbers():
    # SPEC §5 [H]: Dmax = 2 m
    t = kf_gains(PAPER_SIM, "tanh", 2.0)
    assert t.c1 == pytest.approx(0.0622, abs=1e-4)
    assert t.c2 == pytest.approx(6.48e-4, rel=2e-3)
    s = kf_gains(PAPER_SIM, "sinh", 2.0)
    assert s.c1 == pytest.approx(0.0165, abs=1e-4)
    assert s.c2 == pytest.approx(1.72e-4, rel=3e-3)
    assert s.c3 == PAPER_SIM.c3 == t.c3
    # the experiment: Dmax = 1.25 m, sinh → C1KF ≈ 0.031 (paper 0.035)
    assert kf_gains(PAPER_EXP, "sinh", 1.25).c1 == pytest.approx(0.031, abs=5e-4)
    # the adaptive law equals the constant loop at |Dh| = Dmax
    for law in ("tanh", "sinh"):
        kf = kf_gains(PAPER_SIM, law, 2.0)
        assert kf.c1 * law_value(Law.parse(law), 2.0) == pytest.approx(PAPER_SIM.c1 * 2.0)


def test_law_multipliers_spec_values_and_linearisation():
    assert multiplier_scalar(Law.TANH, 1.0, 4.0) == pytest.approx(0.76, abs=0.01)
    assert multiplier_scalar(Law.TANH, 2.0, 4.0) == pytest.approx(0.48, abs=0.01)
    assert multiplier_scalar(Law.SINH, 1.0, 4.0) == pytest.approx(1.18, abs=0.01)
    assert multiplier_scalar(Law.SINH, 2.0, 4.0) == pytest.approx(1.81, abs=0.01)
    assert multiplier_scalar(Law.SINH, 3.0, 4.0) == pytest.approx(3.34, abs=0.01)
    for law in Law:
        assert multiplier_scalar(law, 1e-9, 4.0) == 1.0
        assert multiplier_scalar(law, 1e-3, 4.0) == pytest.approx(1.0, abs=1e-6)
    # the clamp: linear beyond xc with slope cosh(xc), continuous at xc, odd, no overflow
    assert law_value(Law.SINH, 4.0) == pytest.approx(math.sinh(4.0))
    assert law_value(Law.SINH, 5.0) == pytest.approx(math.sinh(4.0) + math.cosh(4.0))
    assert law_value(Law.SINH, -800.0) == -law_value(Law.SINH, 800.0)
    assert math.isfinite(law_value(Law.SINH, 1e6))
    assert Law.parse("tanh") is Law.TANH
    with pytest.raises(ValueError, match="unknown law 'cubic'"):
        Law.parse("cubic")
    # array form equals the scalar form
    x = np.array([-7.0, -3.0, -0.5, 0.0, 1e-8, 0.3, 2.0, 4.0, 9.0])
    for law in Law:
        m = multiplier_array(np.full(x.shape, law), x, 4.0)
        assert np.allclose(m, [multiplier_scalar(law, v, 4.0) for v in x])
