"""Per-window NEES (with GPS, in the outages) of every mode, tanh and sinh included (issue 14).

The filter is told the truth (the study's default), so its streamed 1σ must be honest in each window, not
only pooled over the run: a gain that depends on the innovation (tanh, sinh in outages) needs the
covariance of the correction it actually applies (VerticalChannel._law_moments).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.nav.config import NavConfig
from hilnav.nav.vertical import VerticalChannel
from hilnav.study.runner import run_study
from hilnav.study.scenario import scenario_from_mapping
from hilnav.study.stats import StudyStats

RUNS = 32
MODES = ("constant", "tanh", "sinh", "kalman")


@pytest.fixture(scope="module")
def result():
    """32 runs of 200 s with one 60 s outage over the second and third manoeuvres (100-160 s)."""
    sc = scenario_from_mapping({
        "runs": RUNS, "seed": 1, "profile": {"duration_s": 200.0}, "outages": [[100.0, 160.0]], "exact": False,
        "rows": [{"name": m, "mode": m} for m in MODES],
    })
    return run_study(sc)


def _chi2_band(dof: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided band of chi2(dof)/dof by the Wilson–Hilferty cube-root approximation (z of the level)."""
    z = {0.95: 1.959964}[level]
    c = 2.0 / (9.0 * dof)
    return ((1 - c - z * math.sqrt(c)) ** 3, (1 - c + z * math.sqrt(c)) ** 3)


def test_nees_per_window_is_honest_for_every_mode(result):
    # measured (seed 1): 0.87-1.03 in every window and mode (velocity in the outage 0.79 for every row:
    # this seed's draws); 32 runs of ~600 correlated samples each: a band of ±30 % is the honest one
    nees = StudyStats.of(result).nees()
    assert set(nees) == {*MODES, "optimum"}
    for name, per in nees.items():
        for window in ("gps", "outage"):
            for q in ("altitude", "velocity"):
                assert 0.7 < per[window][q] < 1.3, (name, window, q, per[window][q])


def test_adaptive_laws_are_as_honest_as_the_constant_loop_in_outages(result):
    # Paired (the same draws): the adaptive rows' outage NEES equals the constant row's within 8 %.
    # With the Joseph form of the gain applied (before issue 14) tanh was 21 % above and sinh 12 % below.
    nees = StudyStats.of(result).nees()
    ref = nees["constant"]["outage"]
    for name in ("tanh", "sinh"):
        for q in ("altitude", "velocity"):
            assert abs(nees[name]["outage"][q] / ref[q] - 1.0) < 0.08, (name, q, nees[name]["outage"][q], ref[q])


def test_per_epoch_nees_mostly_inside_the_chi2_band(result):
    lo, hi = _chi2_band(RUNS)
    t = result.t_s
    windows = {"gps": (t >= 30.0) & (t < 100.0), "outage": (t >= 100.0) & (t < 160.0)}
    for r, name in enumerate(result.names):
        for window, mask in windows.items():
            per_epoch = np.mean((result.err_alt_m[r][:, mask] / result.alt_std_m[r][:, mask]) ** 2, axis=0)
            inside = np.mean((per_epoch > lo) & (per_epoch < hi))
            assert inside > 0.8, (name, window, inside)


def test_law_moments_match_a_direct_expectation():
    # γ = E[z² m(b√S z)] and E[z² m²] by quadrature against a large seeded sample, for each law; the
    # scalar filter and a batch give the same numbers; a linear law gives γ = 1 and no spread.
    rng = np.random.default_rng(5)
    z = rng.standard_normal(400_000)
    for mode in ("tanh", "sinh", "constant"):
        cfg = NavConfig(mode=mode)
        one = VerticalChannel.single(cfg)
        many = VerticalChannel.batch([cfg, cfg], np.zeros(2), np.zeros(2))
        for s in (0.3, 1.0, 4.0):
            gamma, spread = one._law_moments(s)
            m = np.array([one._multiplier(float(v)) for v in math.sqrt(s) * z[:20_000]])
            mv = many._multiplier(np.multiply.outer(np.ones(2), math.sqrt(s) * z))[0]  # (N, samples) form
            direct_gamma = float(np.mean(z**2 * mv))
            direct_spread = s * (float(np.mean(z**2 * mv**2)) - direct_gamma**2)
            if mode != "constant":  # (constant: exactly 1 and 0 below; the sample's own E[z²] is not 1)
                assert gamma == pytest.approx(direct_gamma, rel=0.01), (mode, s)
                assert spread == pytest.approx(direct_spread, rel=0.06, abs=2e-3), (mode, s)
            assert np.mean(z[:20_000] ** 2 * m) == pytest.approx(direct_gamma, rel=0.05)
            bg, bs = many._law_moments(np.array([s, s]))
            assert bg.tolist() == pytest.approx([gamma, gamma], rel=1e-12)
            assert bs.tolist() == pytest.approx([spread, spread], rel=1e-9, abs=1e-15)
            if mode == "constant":
                assert gamma == pytest.approx(1.0) and spread == pytest.approx(0.0, abs=1e-12)
