"""The table's arithmetic on a small case checked by hand, and the Student-t quantiles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.study.stats import WindowStats, summarize
from hilnav.study.table import format_table, mean_ci, t_quantile, window_mask


@pytest.mark.parametrize(
    ("p", "dof", "value"),
    # printed tables of Student's t (two-sided 95 % and 99 %)
    [(0.975, 1, 12.706), (0.975, 2, 4.303), (0.975, 3, 3.182), (0.975, 4, 2.776), (0.975, 9, 2.262),
     (0.975, 30, 2.042), (0.975, 99, 1.984), (0.995, 6, 3.707), (0.995, 15, 2.947)],
)
def test_t_quantile_matches_the_tables(p, dof, value):
    assert t_quantile(p, dof) == pytest.approx(value, abs=6e-4)


def test_t_quantile_closed_forms():
    # dof 1 is Cauchy: tan(π (p - 1/2)); dof 2: (2p - 1) / sqrt(2 p (1 - p))
    assert t_quantile(0.9, 1) == pytest.approx(math.tan(math.pi * 0.4), rel=1e-10)
    assert t_quantile(0.9, 2) == pytest.approx(0.8 / math.sqrt(2 * 0.9 * 0.1), rel=1e-10)
    with pytest.raises(ValueError, match=r"0\.5 < p < 1"):
        t_quantile(0.4, 3)


def test_mean_ci():
    m, lo, hi = mean_ci([1.0, 2.0, 0.0], 0.95)
    half = 4.302652729749464 / math.sqrt(3)  # t(0.975, 2) · sd 1 / sqrt(3)
    assert (m, lo, hi) == pytest.approx((1.0, 1.0 - half, 1.0 + half), rel=1e-9)


def _case():
    # 2 rows × 3 runs × 4 times; t = 0 is before the settling time and must be ignored (the 99s)
    ref = np.array([[99, 2, 2, 2], [99, 4, 4, 4], [99, -3, 3, -3]], dtype=float)
    row = np.array([[99, 1, 1, 1], [99, 2, -2, 2], [99, 3, 3, 3]], dtype=float)
    err = np.stack([ref, row])
    return np.array([0.0, 10.0, 20.0, 30.0]), err


def _table(t, err_alt, err_vz, outages, settle_s, reference="c"):  # type: ignore[no-untyped-def]
    ones = np.ones_like(err_alt)
    windows = {}
    for w, spans in (("whole", None), ("outage", outages)):
        mask = window_mask(t, spans, settle_s)
        windows[w] = WindowStats.of((err_alt, err_vz), (ones, ones), mask) if mask.any() else None
    return summarize(["c", "a"], windows, reference, 0.95)


def test_summary_by_hand():
    t, err = _case()
    out = _table(t, err, 0.1 * err, outages=[(15.0, 35.0)], settle_s=10.0)
    c, a = out["c"], out["a"]
    assert c["whole"]["altitude_m"] == pytest.approx({"max": 4.0, "min": -3.0, "rms": math.sqrt(87 / 9)})
    assert a["whole"]["altitude_m"] == pytest.approx({"max": 3.0, "min": -2.0, "rms": math.sqrt(42 / 9)})
    assert a["whole"]["velocity_mps"] == pytest.approx({"max": 0.3, "min": -0.2, "rms": 0.1 * math.sqrt(42 / 9)})
    # outage = t 20 and 30 only
    assert c["outage"]["altitude_m"] == pytest.approx({"max": 4.0, "min": -3.0, "rms": math.sqrt(58 / 6)})
    # per-run rms: ref (2, 4, 3), row (1, 2, 3): differences (1, 2, 0), mean 1, sd 1
    imp = a["improvement"]["whole"]["altitude_m"]
    half = 4.302652729749464 / math.sqrt(3)
    assert imp["mean"] == pytest.approx(1.0)
    assert (imp["ci_low"], imp["ci_high"]) == pytest.approx((1.0 - half, 1.0 + half))
    assert imp["pct"] == pytest.approx(100.0 / 3.0)  # 1 m against the reference's mean rms of 3 m
    assert imp["pct_ci_low"] == pytest.approx(100.0 * (1.0 - half) / 3.0)
    assert imp["runs_better"] == 2
    assert a["improvement"]["whole"]["velocity_mps"]["mean"] == pytest.approx(0.1)
    # the reference against itself: exactly zero
    zero = c["improvement"]["outage"]["altitude_m"]
    assert (zero["mean"], zero["ci_low"], zero["ci_high"], zero["runs_better"]) == (0.0, 0.0, 0.0, 0)


def test_no_outage_samples_gives_none():
    t, err = _case()
    out = _table(t, err, err, outages=[], settle_s=10.0)
    assert out["a"]["outage"] is None and out["a"]["improvement"]["outage"] is None
    text = format_table(out, "c", 0.95)
    assert "no samples in this window" in text
    assert "a " in text and "+33.3%" in text


def test_window_mask_is_half_open():
    t = np.array([5.0, 10.0, 15.0, 20.0])
    assert window_mask(t, None, 10.0).tolist() == [False, True, True, True]
    assert window_mask(t, [(10.0, 20.0)], 0.0).tolist() == [False, True, True, False]


def test_unknown_reference_is_refused():
    t, err = _case()
    with pytest.raises(ValueError, match="reference row 'x' is not among the rows"):
        _table(t, err, err, [], 10.0, reference="x")


def test_parse_range():
    from hilnav.study.report import parse_range

    assert parse_range("10:40:10") == [10.0, 20.0, 30.0, 40.0]
    assert parse_range("0:0.5:0.25") == [0.0, 0.25, 0.5]
    assert parse_range("1.5, 3") == [1.5, 3.0]
    for bad in ("10:5:1", "1:2:0", "1:2", "a,b", ""):
        with pytest.raises(ValueError, match="START:STOP:STEP"):
            parse_range(bad)
