"""The batch channel's covariance arithmetic on stacked rows (:class:`hilnav.nav.vertical.BatchChannel`).

A batch of N filters keeps its 10 unique covariance entries as one (10, N) array ``pm`` (rows p00 p01 p02
p03 p11 p12 p13 p22 p23 p33, the order of ``VerticalChannel.P``). The scalar equations of vertical.py
(eq. 9's Φ P Φᵀ + Q, the Joseph form, the closed-form variance at an output instant) evaluate each
entry as a short sum of products; here the entries that share a sum's *shape* are gathered into one
stacked array and each step of the sum is one numpy call over all of them. Every element still sees the
same IEEE operations in the same order as the entry-by-entry form (a product's operands swapped at most,
which is exact), so the results are bit for bit those of :func:`hilnav.nav.vertical.var_at` and
``VerticalChannel._propagate_cov`` / ``_joseph`` on arrays: the study's cost is the number of numpy calls
per step (a few dozen elements each), not their size. Two identities pad a stacked row whose entry has
no such term: ``x + (-0.0)`` and ``x * 1.0`` are x for every double (signed zeros and NaN included).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

# rows of pm; row 10 (ZERO) is always 0.0, a source of exact padding terms
P00, P01, P02, P03, P11, P12, P13, P22, P23, P33 = range(10)
ZERO = 10


def _rows(*names: int) -> np.ndarray:
    return np.array(names, dtype=np.intp)


# --- propagation, stage 1: S = A·x + B·y + C·z, 11 rows from pm:
# Φ·P's rows h and v over the columns h, v, a, b (_phi_p's sums, and the baro-bias column of
# _propagate_cov): [m00, m01, m02, m03, m10, m11, m12, m13], then the diagonal block's first products
# [p22·a22, p23·a22, p33·a33] padded with 0·(-1) = -0.0 twice
_S1_A = _rows(P00, P01, P02, P03, P00, P01, P02, P03, P22, P23, P33)
_S1_B = _rows(P01, P11, P12, P13, P01, P11, P12, P13, ZERO, ZERO, ZERO)
_S1_C = _rows(P02, P12, P22, P23, P02, P12, P22, P23, ZERO, ZERO, ZERO)
_S1 = np.concatenate([_S1_A, _S1_B, _S1_C])
_N1 = _S1_A.size
# --- stage 2: P⁺ = ((A·x + B·y) + C·z) + q1 + q2 per entry, from S (row 11 of S's buffer is 0.0, S_ZERO)
_M00, _M01, _M02, _M03, _M10, _M11, _M12, _M13, _D22, _D23, _D33, _SZ = range(12)
_S2_A = _rows(_M00, _M00, _M02, _M03, _M10, _M12, _M13, _D22, _D23, _D33)
_S2_B = _rows(_M01, _M01, _SZ, _SZ, _M11, _SZ, _SZ, _SZ, _SZ, _SZ)
_S2_C = _rows(_M02, _M02, _SZ, _SZ, _M12, _SZ, _SZ, _SZ, _SZ, _SZ)
_S2 = np.concatenate([_S2_A, _S2_B, _S2_C])
# --- the output variances (p00, p11 of var_at): stage 1's rows m00 m01 m02 m10 m11 m12, then stage 2's two
_O1 = np.concatenate([_S1_A[[0, 1, 2, 4, 5, 6]], _S1_B[[0, 1, 2, 4, 5, 6]], _S1_C[[0, 1, 2, 4, 5, 6]]])
_O2 = _rows(0, 3, 1, 4, 2, 5)

# --- the Joseph form, over all 10 entries at once: P⁺ = (P - A·B) - C·D + (E·s)·F with, from the source
# [K (4), c (4), 2K (4), 0, s]: off the diagonal (i, j) A·B = k_i c_j, C·D = c_i k_j, E·F = k_i k_j (the
# entry's p - k_i c_j - c_i k_j + s k_i k_j); on it A·B = (2 k_i) c_i, C·D = 0·0 = +0.0 (x - 0.0 is x),
# E·F = k_i k_i (p - 2 k_i c_i + s k_i k_i)
_PAIRS = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))
_JK, _JC, _J2K, _JZ, _JS = 0, 4, 8, 12, 13
_J = np.concatenate([
    _rows(*(_J2K + i if i == j else _JK + i for i, j in _PAIRS)),
    _rows(*(_JC + j for i, j in _PAIRS)),
    _rows(*(_JZ if i == j else _JC + i for i, j in _PAIRS)),
    _rows(*(_JZ if i == j else _JK + j for i, j in _PAIRS)),
    _rows(*(_JK + i for i, j in _PAIRS)),
    _rows(*(_JK + j for i, j in _PAIRS)),
    _rows(*(_JS for _ in _PAIRS)),
])

#: P·Hᵀ of the baro, H = [1, 0, 0, -1]: rows 0-3 minus these
BARO_C_MINUS = _rows(P03, P13, P23, P33)
#: the GPS velocity's P·Hᵀ, H = [0, 1, 0, 0]: rows p01, p11, p12, p13
GPS_V_C = _rows(P01, P11, P12, P13)
#: the three entries the adaptive law's spread adds to (p00, p01, p11)
SPREAD_ROWS = _rows(P00, P01, P11)


@dataclass(frozen=True, slots=True)
class CovStep:
    """The scalars of one covariance propagation over ``d`` seconds, as full (rows, N) arrays the
    kernels multiply by (a ufunc broadcasting a column runs at a third of the speed); computed by the
    scalar expressions of vertical.py's _phi_p, var_at and _propagate_cov in their order, so that every
    product below rounds as there."""

    s1: np.ndarray  # (3, 11, N): stage 1's x, y, z
    s2: np.ndarray  # (5, 10, N): stage 2's x, y, z, q1, q2
    o1: np.ndarray  # (3, 6, N)
    o2: np.ndarray  # (5, 2, N)


def cov_step(d: float, c0: float, qa: float, qab: float, beta_a: float, beta_b: float, sig_b2: float,
             n: int) -> CovStep:
    """:class:`CovStep` over ``d`` for a batch of ``n`` (VerticalChannel._propagate_cov's and var_at's
    scalar terms)."""
    d2 = d * d
    a00 = 1.0 + 0.5 * c0 * d2
    a02 = 0.5 * d2
    a10 = c0 * d
    a12 = d - 0.5 * beta_a * d2
    a22 = 1.0 - beta_a * d + 0.5 * beta_a * beta_a * d2
    a33 = np.exp(-beta_b * d)  # np.exp of a float, as _ArrayOps.exp there
    d3 = d2 * d
    q00 = (qa * d3 / 3.0, qab * d3 * d2 / 20.0)
    q01 = (0.5 * qa * d2, qab * d2 * d2 / 8.0)
    q11 = (qa * d, qab * d3 / 3.0)
    z = -0.0
    s1 = [[a00] * 4 + [a10] * 4 + [a22, a22, a33],
          [d] * 4 + [a00] * 4 + [-1.0] * 3,
          [a02] * 4 + [a12] * 4 + [-1.0] * 3]
    s2 = [[a00, a10, a22, a33, a10, a22, a33, a22, a33, a33],
          [d, a00, -1.0, -1.0, a00, -1.0, -1.0, -1.0, -1.0, -1.0],
          [a02, a12, -1.0, -1.0, a12, -1.0, -1.0, -1.0, -1.0, -1.0],
          [q00[0], q01[0], qab * d3 / 6.0, z, q11[0], 0.5 * qab * d2, z, qab * d, z, sig_b2 * (1.0 - a33 * a33)],
          [q00[1], q01[1], z, z, q11[1], z, z, z, z, z]]
    o1 = [[a00] * 3 + [a10] * 3, [d] * 3 + [a00] * 3, [a02] * 3 + [a12] * 3]
    o2 = [[a00, a10], [d, a00], [a02, a12], [q00[0], q11[0]], [q00[1], q11[1]]]

    def full(v: list[list[Any]]) -> np.ndarray:
        a = np.array(v, dtype=float)
        return np.ascontiguousarray(np.broadcast_to(a[..., None], (*a.shape, n)))

    return CovStep(s1=full(s1), s2=full(s2), o1=full(o1), o2=full(o2))


def _sum3(g: np.ndarray, k: int, x: np.ndarray, out: np.ndarray, t: np.ndarray) -> None:
    """out = (A·x0 + B·x1) + C·x2 for the stacked A, B, C (k rows each) of g."""
    np.multiply(g[:k], x[0], out=out)
    np.multiply(g[k:2 * k], x[1], out=t)
    out += t
    np.multiply(g[2 * k:3 * k], x[2], out=t)
    out += t


class CovKernels:
    """The (11, N) storage of a batch's covariance (rows p00..p33, then ZERO) and the stacked kernels
    on it, with their work arrays."""

    def __init__(self, n: int) -> None:
        self.pm = np.zeros((11, n))
        self._s = np.zeros((12, n))  # stage 1's rows, then S_ZERO
        self._t11 = np.empty((_N1, n))
        self._t10 = np.empty((10, n))
        self._o = np.empty((6, n))
        self._t6 = np.empty((6, n))
        self._src = np.zeros((14, n))  # the Joseph form's source; its row _JZ stays 0.0

    def propagate(self, co: CovStep) -> None:
        """P ← Φ P Φᵀ + Q in place (VerticalChannel._propagate_cov's entries)."""
        pm, s = self.pm, self._s
        _sum3(pm[_S1], _N1, co.s1, s[:_N1], self._t11)
        p = pm[:10]
        t = self._t10
        _sum3(s[_S2], 10, co.s2, p, t)
        p += co.s2[3]
        p += co.s2[4]

    def output_var(self, co: CovStep) -> np.ndarray:
        """(2, N): the altitude and velocity variances of P propagated over the CovStep's d (var_at)."""
        o = self._o
        _sum3(self.pm[_O1], 6, co.o1, o, self._t6)
        v = np.empty((2, o.shape[1]))
        _sum3(o[_O2], 2, co.o2, v, self._t6[:2])
        v += co.o2[3]
        v += co.o2[4]
        return v

    def joseph(self, k: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
        """P ← P - K cᵀ - c Kᵀ + s K Kᵀ in place (VerticalChannel._joseph), K and c of shape (4, N)."""
        src = self._src
        src[_JK:_JK + 4] = k
        src[_JC:_JC + 4] = c
        np.add(k, k, out=src[_J2K:_J2K + 4])  # 2·k, exact
        src[_JS] = s
        g = src[_J]
        p = self.pm[:10]
        t = self._t10
        np.multiply(g[:10], g[10:20], out=t)
        p -= t
        np.multiply(g[20:30], g[30:40], out=t)
        p -= t
        np.multiply(g[40:50], g[60:70], out=t)
        t *= g[50:60]
        p += t


__all__ = ["BARO_C_MINUS", "GPS_V_C", "SPREAD_ROWS", "CovKernels", "CovStep", "cov_step"]
