"""Repairs of the channel's covariance after a numerical fault (docs/estimator.md, "Faults"): the test
that P is still positive definite, and the nearest positive definite matrix when it is not."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def cov_ok(p: Sequence[float]) -> bool:
    """Whether the 4×4 covariance (10 unique entries) is positive definite and finite: an LDLᵀ
    factorisation whose pivots are all above a relative round-off margin."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
    if not (p00 > 0.0 and p11 > 0.0 and p22 > 0.0 and p33 > 0.0):  # also catches NaN
        return False
    if not (p00 + p11 + p22 + p33 < math.inf):
        return False
    eps = 1e-12
    l10 = p01 / p00
    l20 = p02 / p00
    l30 = p03 / p00
    d1 = p11 - l10 * p01
    if not d1 > eps * p11:
        return False
    e21 = p12 - l20 * p01
    e31 = p13 - l30 * p01
    l21 = e21 / d1
    l31 = e31 / d1
    d2 = p22 - l20 * p02 - l21 * e21
    if not d2 > eps * p22:
        return False
    e32 = p23 - l30 * p02 - l31 * e21
    l32 = e32 / d2
    d3 = p33 - l30 * p03 - l31 * e31 - l32 * e32
    return bool(d3 > eps * p33)


def repaired_cov(p: Sequence[float], p0: Sequence[float]) -> list[float]:
    """A positive definite covariance near ``p``: symmetric by construction (10 entries); the diagonal
    floored at 1e-9 of the initial variances ``p0``, the correlations' eigenvalues floored at 1e-6; a
    non-finite one is replaced by the initial diagonal."""
    if not all(math.isfinite(x) for x in p):
        return [p0[0], 0.0, 0.0, 0.0, p0[1], 0.0, 0.0, p0[2], 0.0, p0[3]]
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
    m = np.array([[p00, p01, p02, p03], [p01, p11, p12, p13], [p02, p12, p22, p23], [p03, p13, p23, p33]])
    d = np.sqrt(np.maximum(np.diag(m), 1e-9 * np.asarray(p0, dtype=float)))
    c = m / np.outer(d, d)
    np.fill_diagonal(c, 1.0)
    w, v = np.linalg.eigh(c)
    c = (v * np.maximum(w, 1e-6)) @ v.T
    m = c * np.outer(d, d)
    return [float(m[0, 0]), float(m[0, 1]), float(m[0, 2]), float(m[0, 3]), float(m[1, 1]), float(m[1, 2]),
            float(m[1, 3]), float(m[2, 2]), float(m[2, 3]), float(m[3, 3])]


__all__ = ["cov_ok", "repaired_cov"]
