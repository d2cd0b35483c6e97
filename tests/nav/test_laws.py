"""hilnav.nav.laws: the adaptive laws f(x) of SPEC §5 and their multiplier f(x)/x, scalar and batch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.nav.laws import LAWS, Law, law_value, multiplier_array, multiplier_scalar

XS = (-50.0, -4.5, -4.0, -1.0, -1e-7, 0.0, 1e-7, 0.3, 3.9, 4.0, 4.1, 700.0, 1e6)


def test_parse_names_each_law_and_refuses_others() -> None:
    assert [Law.parse(n) for n in LAWS] == [Law.CONSTANT, Law.TANH, Law.SINH]
    assert Law.parse("TANH") is Law.TANH
    with pytest.raises(ValueError, match="unknown law 'cosh'; expected one of constant, tanh, sinh"):
        Law.parse("cosh")


def test_the_values_are_identity_tanh_and_sinh_inside_the_clamp() -> None:
    for x in (-3.0, -0.5, 0.0, 0.7, 3.99):
        assert law_value(Law.CONSTANT, x) == x
        assert law_value(Law.TANH, x) == math.tanh(x)
        assert law_value(Law.SINH, x, 4.0) == math.sinh(x)


def test_the_clamped_sinh_continues_linearly_with_the_slope_at_the_clamp() -> None:
    xc = 4.0
    at = law_value(Law.SINH, xc, xc)
    for dx in (0.5, 10.0, 1e6):  # SPEC §9: no overflow, slope cosh(xc)
        assert law_value(Law.SINH, xc + dx, xc) == pytest.approx(at + math.cosh(xc) * dx)
        assert law_value(Law.SINH, -(xc + dx), xc) == -law_value(Law.SINH, xc + dx, xc)
    assert math.isfinite(law_value(Law.SINH, 1e300, xc))


@pytest.mark.parametrize("law", list(Law))
def test_the_multiplier_is_f_over_x_and_one_at_zero(law: Law) -> None:
    for x in XS:
        m = multiplier_scalar(law, x, 4.0)
        if abs(x) < 1e-6:
            assert m == 1.0  # the laws linearise to the constant loop
        else:
            assert m == pytest.approx(law_value(law, x, 4.0) / x, rel=1e-12)


def test_the_batch_multiplier_equals_the_scalar_one_element_by_element() -> None:
    x = np.array(XS * 3)
    laws = np.repeat(np.array([int(law) for law in Law]), len(XS))
    clamp = np.full(x.shape, 4.0)
    got = multiplier_array(laws, x, clamp)
    want = [multiplier_scalar(Law(int(k)), float(v), 4.0) for k, v in zip(laws, x, strict=True)]
    assert np.allclose(got, want, rtol=1e-12, atol=0.0)
