"""The stratified sampling design (hilnav.study.strata, issue 14): exact marginals, determinism, and a
Monte Carlo rms that lands near the exact one with few runs."""

from __future__ import annotations

import dataclasses
import math
from statistics import NormalDist

import numpy as np
import pytest

from hilnav.study import exact as ex
from hilnav.study import strata
from hilnav.study.draws import RunDraws
from hilnav.study.errors import SensorErrors
from hilnav.study.runner import run_study
from hilnav.study.scenario import Profile, Scenario
from hilnav.study.stats import StudyStats

_CDF = np.vectorize(NormalDist().cdf)


def _ks(x: np.ndarray) -> float:
    """Kolmogorov–Smirnov distance of the sample to N(0, 1)."""
    u = np.sort(_CDF(np.asarray(x).ravel()))
    n = u.size
    return float(max(np.max(np.arange(1, n + 1) / n - u), np.max(u - np.arange(n) / n)))


def test_latin_hypercube_one_value_per_stratum_and_each_run_normal():
    runs, dims = 50, 3
    x = strata.latin_hypercube(7, runs, dims)
    for d in range(dims):  # the runs take every one of the runs equiprobable strata once
        assert sorted(np.floor(_CDF(x[:, d]) * runs).astype(int).tolist()) == list(range(runs))
    # each run alone is N(0, 1): run 0's first coordinate over 600 seeds, and all coordinates pooled
    run0 = np.array([strata.latin_hypercube(s, runs, 1)[0, 0] for s in range(600)])
    assert _ks(run0) < 1.63 / math.sqrt(run0.size)  # the 1 % critical value
    pooled = np.concatenate([strata.latin_hypercube(s, 20, 2).ravel() for s in range(100)])
    assert _ks(pooled) < 1.63 / math.sqrt(pooled.size)
    assert np.array_equal(strata.latin_hypercube(7, runs, dims), x)
    assert not np.array_equal(strata.latin_hypercube(8, runs, dims), x)


def _design(duration_s: float = 60.0, outages: tuple[tuple[float, float], ...] = ((20.0, 50.0),)) -> strata.Design:
    scen = Scenario(profile=Profile(duration_s=duration_s), outages=outages, settle_s=5.0, runs=2)
    return strata.design(scen.errors, 100.0, 10.0, 45.0, round(duration_s * 100), outages, scen.row("constant").nav)


def test_the_directions_do_not_depend_on_lapacks_choice_of_eigenvector_signs(monkeypatch):
    """OpenBLAS's kernels for one CPU and another's return eigenvectors of opposite signs (SkylakeX and
    Zen did); the draws of a seed must not follow them."""
    base = _design().windows[0].u
    real_eigh = np.linalg.eigh

    def flipped(a):  # type: ignore[no-untyped-def]
        lam, vec = real_eigh(a)
        return lam, vec * np.where(np.arange(vec.shape[1]) % 2 == 0, -1.0, 1.0)[None, :]

    strata._directions.cache_clear()
    monkeypatch.setattr(strata.np.linalg, "eigh", flipped)
    try:
        np.testing.assert_allclose(_design().windows[0].u, base, rtol=0, atol=1e-12)
    finally:
        strata._directions.cache_clear()


def test_directions_orthonormal_and_the_noise_keeps_its_law():
    d = _design()
    (basis,) = d.windows
    assert basis.periods == 300 and basis.baro_div == 10 and basis.components == strata.COMPONENTS_PER_WINDOW
    assert basis.accel0 == 1990 and basis.baro0 == 199  # the period ending at the first outage baro instant
    u = basis.u.reshape(-1, basis.components)
    np.testing.assert_allclose(u.T @ u, np.eye(basis.components), atol=1e-12)
    # n' - U Uᵀ n' + U ξ with iid n' and ξ: zero mean, unit variance in every direction, the stratified
    # ones included, and no correlation between them
    rng = np.random.default_rng(3)
    n = 4000
    out = np.stack([strata.stratified_noise(basis, rng.standard_normal(basis.u.shape[:2]), rng.standard_normal(4))
                    for _ in range(n)]).reshape(n, -1)
    proj = out @ u  # the stratified coordinates: they are the ξ themselves
    cov = np.cov(proj.T)
    assert np.all(np.abs(cov - np.eye(4)) < 5 * math.sqrt(2.0 / n))
    other = out[:, [0, 7, 1234, 3299]]  # single samples of the window: still N(0, 1)
    assert np.all(np.abs(other.var(axis=0) - 1.0) < 5 * math.sqrt(2.0 / n))
    assert _ks(other[:, 0]) < 1.63 / math.sqrt(n)


def test_one_direction_carries_the_outage_mean_square():
    # the reason for the design (docs/study.md): at Table 1 one direction of the noise carries 99 % of
    # the variance of a 60 s window's mean square error, which with iid draws has a CV above 1
    scen = Scenario()
    model = ex.TruthModel.of(scen.errors, 100.0, 10.0, 45.0)
    gain = strata.loop_outage_gain(scen.row("constant").nav, 0.1, 45.0)
    cv, left = strata.window_rms_cv(model, gain, 10, 600)
    assert cv > 1.0
    assert left[0] < 0.01 and left[2] < 1e-4


def test_draws_deterministic_with_the_constants_stratified():
    d = _design()
    errors = SensorErrors()
    truth = np.zeros(100)

    def sample(seed: int) -> tuple[np.ndarray, ...]:
        dr = RunDraws(errors, seed, 40, d)
        acc = np.concatenate([dr.accel(truth, 0.01) for _ in range(30)], axis=1)
        baro = np.concatenate([dr.baro(truth[:10], 0.1) for _ in range(30)], axis=1)
        return dr.init_alt_err_m, dr.accel_bias_mps2, acc, baro

    a, b = sample(4), sample(4)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert not np.array_equal(sample(5)[2], a[2])
    init, bias, acc, baro = a
    # the per-run constants: one run in each of the 40 strata of their normal law
    for z in (init / errors.init_alt_sigma_m, bias / errors.imu.accel_bias_mps2):
        assert sorted(np.floor(_CDF(z) * 40).astype(int).tolist()) == list(range(40))
    # the white noise keeps its size inside and outside the window (samples 1990.. and baro 199..)
    noise = (acc - bias[:, None]) / errors.imu.accel_noise_mps2
    assert abs(noise[:, 2000:].std() - 1.0) < 0.03 and abs(noise[:, :1990].std() - 1.0) < 0.03
    bnoise = baro / errors.baro.noise_m
    assert abs(bnoise[:, 199:].std() - 1.0) < 0.1


def test_stratified_study_lands_near_the_exact_rms_with_few_runs():
    # a 50 s scenario with one 30 s outage, the constant row only: with the stratified design its outage
    # altitude rms is within 5 % of the exact covariance recursion's at each of seeds 1-4 (iid draws at
    # seeds 1-8 range over 0.875-1.131 on this scenario; stratified over 0.972-1.043, measured)
    base = Scenario(runs=100, profile=Profile(duration_s=50.0), outages=((20.0, 50.0),), settle_s=5.0,
                    optimum_row=False)
    base = dataclasses.replace(base, rows=(base.row("constant"),))
    for seed in (1, 2, 3, 4):
        res = run_study(dataclasses.replace(base, seed=seed))
        ratio = StudyStats.of(res).exact_summary()["constant"]["outage"]["altitude_m"]["ratio"]
        assert abs(ratio - 1.0) < 0.05, (seed, ratio)


def test_sampling_is_a_scenario_key():
    with pytest.raises(ValueError, match="sampling"):
        Scenario(sampling="antithetic")
    assert Scenario().sampling == "stratified"


def test_check_exact_over_seeds():
    from hilnav.study import accuracy

    assert accuracy.parse_seeds("1:3") == [1, 2, 3] and accuracy.parse_seeds("4,9") == [4, 9]
    for bad in ("3", "x:y", "2,2", "-1:1"):
        with pytest.raises(ValueError, match="seeds"):
            accuracy.parse_seeds(bad)
    base = Scenario(runs=8, profile=Profile(duration_s=30.0), outages=((15.0, 30.0),), settle_s=5.0)
    scen = dataclasses.replace(base, rows=(base.row("constant"),))
    rep = accuracy.check_exact(scen, [1, 2])
    cell = rep["rows"]["constant"]["outage"]["altitude_m"]
    single = [StudyStats.of(run_study(dataclasses.replace(scen, seed=s))).exact_summary()
              ["constant"]["outage"]["altitude_m"]["ratio"] for s in (1, 2)]
    assert cell["ratios"] == single  # one study per seed, the same as running them one by one
    assert cell["min"] <= cell["mean"] <= cell["max"] and cell["within"] == sum(abs(r - 1) <= 0.05 for r in single) / 2
    assert set(rep["rows"]) == {"constant", "optimum"}
    text = accuracy.format_check(rep)
    assert "2 seeds (1..2), 8 runs each, stratified sampling" in text and "within ±5%" in text
