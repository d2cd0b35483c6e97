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

# rows of pm
P00, P01, P02, P03, P11, P12, P13, P22, P23, P33 = range(10)

# Φ·P, rows h and v (Φ's rows 0-1) over the columns h, v, a, b: stacked as
# M = [m00, m01, m02, m03, m10, m11, m12, m13], each x·P_a + y·P_b + z·P_c (_phi_p's sums, and the
# baro-bias column of _propagate_cov)
_M_A = np.array([P00, P01, P02, P03, P00, P01, P02, P03])
_M_B = np.array([P01, P11, P12, P13, P01, P11, P12, P13])
_M_C = np.array([P02, P12, P22, P23, P02, P12, P22, P23])
# the new (h, v) block [p00, p01, p11] from M: M_a·x + M_b·y + M_c·z + q_a + q_b
_HV_ROWS = np.array([P00, P01, P11])
_HV_A, _HV_B, _HV_C = np.array([0, 0, 4]), np.array([1, 1, 5]), np.array([2, 2, 6])
# the output variances (p00, p11) only: rows 0 and 2 of the block, from M's rows 0-2 and 4-6
_OUT_M = np.array([0, 1, 2, 4, 5, 6])
# [p02, p03, p12, p13] = [m02, m03, m12, m13]·[a22, a33, a22, a33] + q
_AB_ROWS = np.array([P02, P03, P12, P13])
_AB_M = np.array([2, 3, 6, 7])
# [p22, p23, p33]·x·y + q: rows 2-3 of Φ are diagonal
_DIAG_ROWS = np.array([P22, P23, P33])

# the Joseph form's entries (i, j) of K, c: off the diagonal p - k_i c_j - c_i k_j + s k_i k_j, on it
# p - 2 k_i c_i + s k_i k_i
_OFF_ROWS = np.array([P01, P02, P03, P12, P13, P23])
_OFF_I = np.array([0, 0, 0, 1, 1, 2])
_OFF_J = np.array([1, 2, 3, 2, 3, 3])
_ON_ROWS = np.array([P00, P11, P22, P33])

#: P·Hᵀ of the baro, H = [1, 0, 0, -1]: rows 0-3 minus these
BARO_C_MINUS = np.array([P03, P13, P23, P33])
#: the GPS velocity's P·Hᵀ, H = [0, 1, 0, 0]: rows p01, p11, p12, p13
GPS_V_C = np.array([P01, P11, P12, P13])
#: the three entries the adaptive law's spread adds to (p00, p01, p11)
SPREAD_ROWS = np.array([P00, P01, P11])

_COL = (-1, 1)


@dataclass(frozen=True, slots=True)
class CovStep:
    """The scalars of one covariance propagation over ``d`` seconds, as the stacked columns the
    kernels multiply by; computed by the scalar expressions of vertical.py's _phi_p, var_at and
    _propagate_cov in their order (so every product below rounds as there)."""

    m_a: np.ndarray
    m_b: np.ndarray
    m_c: np.ndarray
    hv_a: np.ndarray
    hv_b: np.ndarray
    hv_c: np.ndarray
    hv_q1: np.ndarray
    hv_q2: np.ndarray
    out_a: np.ndarray
    out_b: np.ndarray
    out_c: np.ndarray
    out_q1: np.ndarray
    out_q2: np.ndarray
    ab_x: np.ndarray
    ab_q: np.ndarray
    dg_x: np.ndarray
    dg_y: np.ndarray
    dg_q: np.ndarray


def cov_step(d: float, c0: float, qa: float, qab: float, beta_a: float, beta_b: float, sig_b2: float) -> CovStep:
    """:class:`CovStep` over ``d`` (VerticalChannel._propagate_cov's and var_at's scalar terms)."""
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

    def col(*v: Any) -> np.ndarray:
        return np.array(v, dtype=float).reshape(_COL)

    return CovStep(
        m_a=col(a00, a00, a00, a00, a10, a10, a10, a10),
        m_b=col(d, d, d, d, a00, a00, a00, a00),
        m_c=col(a02, a02, a02, a02, a12, a12, a12, a12),
        hv_a=col(a00, a10, a10), hv_b=col(d, a00, a00), hv_c=col(a02, a12, a12),
        hv_q1=col(q00[0], q01[0], q11[0]), hv_q2=col(q00[1], q01[1], q11[1]),
        out_a=col(a00, a10), out_b=col(d, a00), out_c=col(a02, a12),
        out_q1=col(q00[0], q11[0]), out_q2=col(q00[1], q11[1]),
        ab_x=col(a22, a33, a22, a33), ab_q=col(qab * d3 / 6.0, -0.0, 0.5 * qab * d2, -0.0),
        dg_x=col(a22, a22, a33), dg_y=col(a22, a33, a33),
        dg_q=col(qab * d, -0.0, sig_b2 * (1.0 - a33 * a33)),
    )


def _phi_rows(pm: np.ndarray, co: CovStep) -> np.ndarray:
    """M = Φ·P's rows h and v (8, N): a·P_a + b·P_b + c·P_c per entry."""
    m = pm[_M_A]
    m *= co.m_a
    t = pm[_M_B]
    t *= co.m_b
    m += t
    np.multiply(pm[_M_C], co.m_c, out=t)
    m += t
    return m


def propagate_cov(pm: np.ndarray, co: CovStep) -> None:
    """pm ← Φ P Φᵀ + Q in place (VerticalChannel._propagate_cov's entries)."""
    m = _phi_rows(pm, co)
    hv = m[_HV_A]
    hv *= co.hv_a
    t = m[_HV_B]
    t *= co.hv_b
    hv += t
    np.multiply(m[_HV_C], co.hv_c, out=t)
    hv += t
    hv += co.hv_q1
    hv += co.hv_q2
    ab = m[_AB_M]
    ab *= co.ab_x
    ab += co.ab_q
    dg = pm[_DIAG_ROWS]
    dg *= co.dg_x
    dg *= co.dg_y
    dg += co.dg_q
    pm[_HV_ROWS] = hv
    pm[_AB_ROWS] = ab
    pm[_DIAG_ROWS] = dg


def output_var(pm: np.ndarray, co: CovStep) -> np.ndarray:
    """(2, N): the altitude and velocity variances of P propagated over the CovStep's d (var_at)."""
    m = _phi_rows(pm, co)[_OUT_M]
    v = m[[0, 3]]
    v *= co.out_a
    t = m[[1, 4]]
    t *= co.out_b
    v += t
    np.multiply(m[[2, 5]], co.out_c, out=t)
    v += t
    v += co.out_q1
    v += co.out_q2
    return v


def joseph(pm: np.ndarray, k: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
    """pm ← P - K cᵀ - c Kᵀ + s K Kᵀ in place (VerticalChannel._joseph), K and c of shape (4, N)."""
    ki = k[_OFF_I]
    kj = k[_OFF_J]
    off = pm[_OFF_ROWS]
    t = ki * c[_OFF_J]
    off -= t
    np.multiply(c[_OFF_I], kj, out=t)
    off -= t
    np.multiply(ki, s, out=t)
    t *= kj
    off += t
    on = pm[_ON_ROWS]
    u = k * 2.0
    u *= c
    on -= u
    np.multiply(k, s, out=u)
    u *= k
    on += u
    pm[_OFF_ROWS] = off
    pm[_ON_ROWS] = on


__all__ = ["BARO_C_MINUS", "GPS_V_C", "SPREAD_ROWS", "CovStep", "cov_step", "joseph", "output_var", "propagate_cov"]
