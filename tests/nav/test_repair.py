"""hilnav.nav.repair: the positive-definiteness test of the channel's 4×4 covariance against numpy's
Cholesky (an independent oracle), and the repair's promises (symmetric, positive definite, near)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.nav.repair import cov_ok, repaired_cov

IDX = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))
P0 = [4.0, 0.25, 1e-4, 0.01]


def packed(m: np.ndarray) -> list[float]:
    return [float(m[i, j]) for i, j in IDX]


def full(p: list[float]) -> np.ndarray:
    m = np.zeros((4, 4))
    for (i, j), v in zip(IDX, p, strict=True):
        m[i, j] = m[j, i] = v
    return m


def cholesky_ok(m: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        return False
    return True


@pytest.mark.parametrize("seed", range(40))
def test_cov_ok_agrees_with_cholesky_on_random_matrices(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(4, 4)) * np.array([2.0, 0.5, 1e-2, 0.1])
    m = a @ a.T
    if seed % 2:  # half of them pushed indefinite: one eigenvalue made negative
        w, v = np.linalg.eigh(m)
        w[0] = -abs(w[0]) - 1e-3 * w[-1]
        m = (v * w) @ v.T
    assert cov_ok(packed(m)) == cholesky_ok(m)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, 0.0])
def test_cov_ok_refuses_a_bad_diagonal(bad: float) -> None:
    p = packed(np.diag(P0))
    p[4] = bad  # P11
    assert not cov_ok(p)


def test_a_singular_matrix_is_not_ok() -> None:
    v = np.array([1.0, 2.0, 0.5, -1.0])
    assert not cov_ok(packed(np.outer(v, v)))  # rank one: positive semi-definite only
    m = np.eye(4)
    m[2, 3] = m[3, 2] = 1.0  # two states perfectly correlated
    assert not cov_ok(packed(m)) and cov_ok(packed(np.eye(4)))


def test_the_repair_is_positive_definite_and_keeps_a_good_matrix() -> None:
    rng = np.random.default_rng(7)
    a = rng.normal(size=(4, 4))
    good = a @ a.T + np.eye(4)
    assert np.allclose(full(repaired_cov(packed(good), P0)), good, rtol=1e-9, atol=1e-12)
    bad = good.copy()
    bad[0, 1] = bad[1, 0] = 10.0 * math.sqrt(good[0, 0] * good[1, 1])  # a correlation of 10
    assert not cov_ok(packed(bad))
    fixed = repaired_cov(packed(bad), P0)
    assert cov_ok(fixed) and cholesky_ok(full(fixed))
    # the eigenvalues of the correlations are floored, not the variances kept: the sign of the bad
    # correlation survives and it is brought inside [-1, 1]
    c01 = fixed[1] / math.sqrt(fixed[0] * fixed[4])
    assert 0.0 < c01 < 1.0


def test_a_non_finite_covariance_restarts_from_the_initial_diagonal() -> None:
    p = packed(np.eye(4))
    p[2] = math.nan
    assert repaired_cov(p, P0) == [4.0, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 1e-4, 0.0, 0.01]


def test_a_collapsed_variance_is_floored_at_the_initial_scale() -> None:
    p = packed(np.diag([1.0, 0.0, 1.0, 1.0]))
    out = full(repaired_cov(p, P0))
    assert out[1, 1] == pytest.approx(1e-9 * P0[1]) and cov_ok(packed(out))
