"""The batch channel's covariance arithmetic on stacked rows (:class:`hilnav.nav.vertical.BatchChannel`).

A batch of N filters keeps its 10 unique covariance entries as one (10, N) array (:class:`CovKernels`,
the diagonal's rows first). The equations of vertical.py (eq. 9's Φ P Φᵀ + Q, the Joseph form, the
closed-form variance at an output instant) evaluate each entry as a short sum of products; here the
entries whose sums have the same shape are gathered into one stacked array and each step of the sum is
one numpy call over all of them: the study's batch is a few hundred elements, stepped 60 000 times, so
its cost is the number of numpy calls (about a microsecond each) plus their element work, and the
groups are cut to balance the two. Every element still sees the same IEEE operations in the same order
as the entry-by-entry form (a product's operands swapped at most, 2·k computed as k + k, and a missing
term padded with x + (-0.0), all exact for every double, signed zeros and NaN included), so the results
are bit for bit those of ``VerticalChannel._propagate_cov``, ``_joseph`` and :func:`~hilnav.nav.vertical.var_at`
on arrays (tests/nav/test_batch_channel.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hilnav.nav.channel_params import ChannelParams

# the storage's rows, ordered so that every group of entries the kernels compute together is a slice:
# the diagonal (rows 0-3, the Joseph form's p - 2 k c + s k k), the entries off it (rows 4-9), and the
# (h, v) block p00 p11 p01 (rows 2-4, the propagation's three-term sums); ``VerticalChannel.P``'s order
# p00 p01 p02 p03 p11 p12 p13 p22 p23 p33 is CANON
P22, P33, P00, P11, P01, P02, P03, P12, P13, P23 = range(10)
CANON = np.array([P00, P01, P02, P03, P11, P12, P13, P22, P23, P33], dtype=np.intp)
_DIAG = slice(0, 4)  # i = 2, 3, 0, 1
_DIAG_I = (2, 3, 0, 1)
_OFF = slice(4, 10)
_OFF_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))  # rows P01 P02 P03 P12 P13 P23
_HV = slice(2, 5)  # p00, p11, p01


def _rows(*names: int) -> np.ndarray:
    return np.array(names, dtype=np.intp)


# --- propagation, stage 1 (11 rows of S): Φ·P's rows h and v over the columns h, v, a, b, each
# A·x + B·y + C·z (_phi_p's sums, and the baro-bias column of _propagate_cov):
# [m00, m01, m02, m03, m10, m11, m12, m13]; then the diagonal block's first products
# [p22·a22, p23·a22, p33·a33] (rows 2-3 of Φ are diagonal)
_S1_A = _rows(P00, P01, P02, P03, P00, P01, P02, P03)
_S1_B = _rows(P01, P11, P12, P13, P01, P11, P12, P13)
_S1_C = _rows(P02, P12, P22, P23, P02, P12, P22, P23)
_S1_D = _rows(P22, P23, P33)
_S1 = np.concatenate([_S1_A, _S1_B, _S1_C, _S1_D])
_M00, _M01, _M02, _M03, _M10, _M11, _M12, _M13, _D22, _D23, _D33 = range(11)
# --- stage 2: the (h, v) block [p00, p11, p01] = ((A·x + B·y) + C·z) + q1 + q2 from M, straight into
# its rows; the other seven [p22, p33 | p02, p03, p12, p13, p23] = S·x + q (q = -0.0 where the entry has
# none: x + -0.0 is x), then copied to rows 0-1 and 5-9
_S2_HV = _rows(_M00, _M10, _M00, _M01, _M11, _M01, _M02, _M12, _M02)
_S2_REST = _rows(_D22, _D33, _M02, _M03, _M12, _M13, _D23)
# --- the output variances (p00, p11 of var_at): stage 1's m00 m01 m02 m10 m11 m12, then stage 2's two
_O1 = np.concatenate([_S1_A[[0, 1, 2, 4, 5, 6]], _S1_B[[0, 1, 2, 4, 5, 6]], _S1_C[[0, 1, 2, 4, 5, 6]]])
_O2 = _rows(0, 3, 1, 4, 2, 5)

# --- the Joseph form, gathered from the source [K (4), c (4), s·K (4)]. Off the diagonal, entry (i, j):
# p - k_i c_j - c_i k_j + (s k_i) k_j as A·B, C·D, E·D; on it p - (2 k_i) c_i + (s k_i) k_i on the
# diagonal's order of K, c, s·K (2 k_i as k_i + k_i, exact)
_JK, _JC, _JKS = 0, 4, 8
_J = np.concatenate([
    _rows(*(_JK + i for i, _ in _OFF_PAIRS)),
    _rows(*(_JC + j for _, j in _OFF_PAIRS)),
    _rows(*(_JC + i for i, _ in _OFF_PAIRS)),
    _rows(*(_JK + j for _, j in _OFF_PAIRS)),
    _rows(*(_JKS + i for i, _ in _OFF_PAIRS)),
    _rows(*(_JK + i for i in _DIAG_I)),
    _rows(*(_JC + i for i in _DIAG_I)),
    _rows(*(_JKS + i for i in _DIAG_I)),
])

#: P·Hᵀ of the baro, H = [1, 0, 0, -1]: the first four of these rows minus the last four
BARO_C = _rows(P00, P01, P02, P03, P03, P13, P23, P33)
#: the GPS altitude's P·Hᵀ, H = [1, 0, 0, 0], and its velocity's, H = [0, 1, 0, 0]
GPS_C = _rows(P00, P01, P02, P03)
GPS_V_C = _rows(P01, P11, P12, P13)
#: the rows the adaptive law's spread adds to: p00, p11, p01
SPREAD = _HV


@dataclass(frozen=True, slots=True)
class CovStep:
    """The scalars of one covariance propagation over ``d`` seconds, as full (rows, N) arrays the
    kernels multiply by (a ufunc broadcasting a column runs at a third of the speed); computed by the
    scalar expressions of vertical.py's _phi_p, var_at and _propagate_cov in their order, so that every
    product below rounds as there."""

    s1: np.ndarray  # (3, 8, N): M's x, y, z
    s1d: np.ndarray  # (3, N): the diagonal block's first factor
    hv: np.ndarray  # (5, 3, N): x, y, z, q1, q2 of [p00, p11, p01]
    rest: np.ndarray  # (2, 7, N): x, q of the other seven
    o1: np.ndarray  # (3, 6, N)
    o2: np.ndarray  # (5, 2, N)
    #: the rows above as views made once (CovKernels multiplies by them at every update): s1's x, y, z,
    #: hv's x, y, z, q1, q2, rest's x, q, o1's x, y, z, o2's x, y, z, q1, q2
    rows: tuple[np.ndarray, ...] = ()


def transition_terms(d: float, c0: float, qa: float, qab: float, beta_a: float, beta_b: float, sig_b2: float,
                     exp: Any) -> tuple[float, ...]:
    """Φ's entries over ``d`` (Φ = I + FΔ + F²Δ²/2, eq. 9, and the bias rows) and Q's terms (white
    acceleration noise qa and the accelerometer error's random walk q_ab integrated exactly for F without
    c0, the baro bias's Gauss-Markov process), for the scalar channel and the batch alike: (a00, a02, a10,
    a12, a22, a33, q00a, q00b, q01a, q01b, q02, q11a, q11b, q12, q22, q33). ``exp``: math.exp for the
    scalar channel, np.exp for the batch (the two may differ in the last bit)."""
    d2 = d * d
    d3 = d2 * d
    a33 = exp(-beta_b * d)
    return (1.0 + 0.5 * c0 * d2, 0.5 * d2, c0 * d, d - 0.5 * beta_a * d2,
            1.0 - beta_a * d + 0.5 * beta_a * beta_a * d2, a33,
            qa * d3 / 3.0, qab * d3 * d2 / 20.0, 0.5 * qa * d2, qab * d2 * d2 / 8.0, qab * d3 / 6.0,
            qa * d, qab * d3 / 3.0, 0.5 * qab * d2, qab * d, sig_b2 * (1.0 - a33 * a33))


def cov_step(d: float, c0: float, qa: float, qab: float, beta_a: float, beta_b: float, sig_b2: float,
             n: int) -> CovStep:
    """:class:`CovStep` over ``d`` for a batch of ``n`` (the terms of :func:`transition_terms`)."""
    (a00, a02, a10, a12, a22, a33, q00a, q00b, q01a, q01b, q02, q11a, q11b, q12, q22,
     q33) = transition_terms(d, c0, qa, qab, beta_a, beta_b, sig_b2, np.exp)
    q00 = (q00a, q00b)
    q01 = (q01a, q01b)
    q11 = (q11a, q11b)
    z = -0.0

    def full(*v: Any) -> np.ndarray:
        a = np.array(v, dtype=float)
        return np.ascontiguousarray(np.broadcast_to(a[..., None], (*a.shape, n)))

    s1 = full([a00] * 4 + [a10] * 4, [d] * 4 + [a00] * 4, [a02] * 4 + [a12] * 4)
    hv = full([a00, a10, a10], [d, a00, a00], [a02, a12, a12], [q00[0], q11[0], q01[0]], [q00[1], q11[1], q01[1]])
    rest = full([a22, a33, a22, a33, a22, a33, a33], [q22, q33, q02, z, q12, z, z])
    o1 = full([a00] * 3 + [a10] * 3, [d] * 3 + [a00] * 3, [a02] * 3 + [a12] * 3)
    o2 = full([a00, a10], [d, a00], [a02, a12], [q00[0], q11[0]], [q00[1], q11[1]])
    return CovStep(s1=s1, s1d=full(a22, a22, a33), hv=hv, rest=rest, o1=o1, o2=o2,
                   rows=(*s1, *hv, *rest, *o1, *o2))


_mul = np.multiply


def _sum3v(a: np.ndarray, b: np.ndarray, c: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
           out: np.ndarray, t: np.ndarray) -> None:
    """out = (a·x + b·y) + c·z for stacked rows a, b, c (slices of a gather buffer) and the CovStep's rows
    x, y, z. (``out`` positional and ``take`` into buffers for gathers throughout: a fifth and two
    thirds off a call's cost.)"""
    _mul(a, x, out)
    _mul(b, y, t)
    np.add(out, t, out)
    _mul(c, z, t)
    np.add(out, t, out)


class CovKernels:
    """A batch's covariance in one (10, N) array (the rows above) and the stacked kernels on it, with
    their work arrays."""

    def __init__(self, n: int) -> None:
        self.pm = np.zeros((10, n))
        self._s = np.empty((11, n))
        self._t8 = np.empty((8, n))
        self._t6 = np.empty((6, n))
        self._src = np.empty((12, n))
        self._u = np.empty((4, n))
        # the Joseph form's gathered operands and the views it works on, made once (a view costs as
        # much as a small ufunc, and the study makes 15 600 updates)
        self._jg = np.empty((_J.size, n))
        g = self._jg
        self._j_views = (g[:6], g[6:12], g[12:18], g[18:24], g[24:30], g[30:34], g[34:38], g[38:42])
        self._src_views = (self._src[_JK:_JK + 4], self._src[_JC:_JC + 4], self._src[_JKS:_JKS + 4])
        self._off, self._on = self.pm[_OFF], self.pm[_DIAG]
        # the same for the propagation and the output variances: gather buffers and their slices
        self._g1 = np.empty((_S1.size, n))
        self._g2 = np.empty((_S2_HV.size, n))
        self._rest = np.empty((_S2_REST.size, n))
        self._go1 = np.empty((_O1.size, n))
        self._go2 = np.empty((_O2.size, n))
        g1, g2, go1, go2, sv = self._g1, self._g2, self._go1, self._go2, self._s
        self._p_views = (g1[:8], g1[8:16], g1[16:24], g1[24:], g2[:3], g2[3:6], g2[6:], sv[:8], sv[8:],
                         self.pm[_HV], self._t8[:3], self.pm[:2], self.pm[5:], self._rest[:2], self._rest[2:])
        self._o_views = (go1[:6], go1[6:12], go1[12:], go2[:2], go2[2:4], go2[4:], sv[:6], self._t6[:2])

    def entries(self) -> list[np.ndarray]:
        """Copies of the 10 entries in VerticalChannel.P's order."""
        return list(self.pm.take(CANON, 0))

    def set_entries(self, value: Any) -> None:
        """Set the 10 entries (VerticalChannel.P's order; a float is every element's) in place."""
        if len(value) != 10:
            raise ValueError(f"P takes the 10 unique covariance entries p00..p33, got {len(value)}")
        for row, x in zip(CANON, value):
            self.pm[row] = x

    def propagate(self, co: CovStep) -> None:
        """P ← Φ P Φᵀ + Q in place (VerticalChannel._propagate_cov's entries)."""
        pm, t8 = self.pm, self._t8
        ga, gb, gc, gd, ha, hb, hc, s8, sd, hv, t3, p01, p_rest, rest01, rest_rest = self._p_views
        x1, y1, z1, xh, yh, zh, q1, q2, xr, qr = co.rows[:10]
        pm.take(_S1, 0, self._g1, "clip")  # (the indices are in range: "clip" is not buffered)
        _sum3v(ga, gb, gc, x1, y1, z1, s8, t8)
        _mul(gd, co.s1d, sd)
        self._s.take(_S2_HV, 0, self._g2, "clip")
        _sum3v(ha, hb, hc, xh, yh, zh, hv, t3)
        np.add(hv, q1, hv)
        np.add(hv, q2, hv)
        rest = self._rest
        self._s.take(_S2_REST, 0, rest, "clip")
        _mul(rest, xr, rest)
        np.add(rest, qr, rest)
        np.copyto(p01, rest01)
        np.copyto(p_rest, rest_rest)

    def output_var(self, co: CovStep) -> np.ndarray:
        """(2, N): the altitude and velocity variances of P propagated over the CovStep's d (var_at)."""
        oa, ob, oc, va, vb, vc, o, t2 = self._o_views
        x1, y1, z1, x2, y2, z2, q1, q2 = co.rows[10:]
        self.pm.take(_O1, 0, self._go1, "clip")
        _sum3v(oa, ob, oc, x1, y1, z1, o, self._t6)
        o.take(_O2, 0, self._go2, "clip")
        v = np.empty((2, o.shape[1]))
        _sum3v(va, vb, vc, x2, y2, z2, v, t2)
        np.add(v, q1, v)
        np.add(v, q2, v)
        return v

    def joseph(self, k: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
        """P ← P - K cᵀ - c Kᵀ + s K Kᵀ in place (VerticalChannel._joseph), K and c of shape (4, N)."""
        src_k, src_c, src_ks = self._src_views
        np.copyto(src_k, k)
        np.copyto(src_c, c)
        _mul(k, s, src_ks)
        self._src.take(_J, 0, self._jg, "clip")  # (the indices are in range: "clip" is not buffered)
        a, b, ci, d, ks, kd, cd, ksd = self._j_views
        off, on, t, u = self._off, self._on, self._t6, self._u
        _mul(a, b, t)
        np.subtract(off, t, off)
        _mul(ci, d, t)
        np.subtract(off, t, off)
        _mul(ks, d, t)
        np.add(off, t, off)
        np.add(kd, kd, u)
        _mul(u, cd, u)
        np.subtract(on, u, on)
        _mul(ksd, kd, u)
        np.add(on, u, on)


class StepConstants:
    """What a batch's updates take from its parameters and an interval alone, built once per value and
    kept (the study's Δt is constant, and t_s's rounding gives the covariance's interval a handful of
    values): the covariance's :class:`CovStep`, the INS step's constants, the loop's gain columns and
    the GPS gates' tolerances."""

    def __init__(self, params: ChannelParams, n: int) -> None:
        self._p = params
        self._n = n
        self._cache: dict[tuple[Any, ...], Any] = {}

    def _get(self, key: tuple[Any, ...], build: Any) -> Any:
        value = self._cache.get(key)
        if value is None:
            if len(self._cache) > 256:
                self._cache.clear()
            value = self._cache[key] = build()
        return value

    def cov(self, d: float, c0: float, qab: float) -> CovStep:
        p = self._p
        return self._get(("cov", d, c0, qab),
                         lambda: cov_step(d, c0, p.qa, qab, p.beta_a, p.beta_b, p.sig_b2, self._n))

    def ins(self, dt_s: float, g0: float, k1: float, k2: float) -> tuple[np.ndarray, ...]:
        """The INS step's k2, k1, 1, g0, Δt, Δt/2 as arrays of the batch's shape (a ufunc runs faster
        on arrays alone than with a Python float to convert at each call)."""
        return self._get(("ins", dt_s, g0, k1, k2),
                         lambda: tuple(np.full(self._n, x) for x in (k2, k1, 1.0, g0, dt_s, 0.5 * dt_s)))

    def loop(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For the loop's correction interval T: [C1, C2, C3, 0]·T (4, N), the adaptive spread's columns
        for p00, p11, p01 (:data:`SPREAD`): [C1KF, C2KF, C1KF]·T and [C1KF, C2KF, C2KF]·T (3, N)."""
        def build() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            p = self._p
            k = np.zeros((4, self._n))
            k[0], k[1], k[2] = p.c1 * t, p.c2 * t, p.c3 * t
            a0, a1 = p.c1kf * t, p.c2kf * t
            return k, np.array([a0, a1, a0]), np.array([a0, a1, a1])
        return self._get(("loop", t), build)

    def gps_tol(self, r: Any, least: float) -> Any:
        """A GPS gate's re-acquisition tolerance: ``least``, or 6σ·√2 of the noise variance r (the
        expression of VerticalChannel._gps_update; kept when r is the batch's one float)."""
        if isinstance(r, np.ndarray):
            return np.maximum(least, self._p.gate_gps * np.sqrt(2.0 * r))
        return self._get(("tol", r, least), lambda: np.maximum(least, self._p.gate_gps * np.sqrt(2.0 * r)))


def ins_step(h: np.ndarray, v: np.ndarray, ab: np.ndarray, a_up_mps2: Any, transport_up_mps2: float,
             consts: tuple[np.ndarray, ...], hh: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`VerticalChannel.propagate`'s operations in the same order on the work arrays hh, acc:
    the new (h, v), fresh arrays. ``out`` goes by position and the scalars as arrays (``consts``,
    :meth:`StepConstants.ins`): each takes a fifth or more off a call, and this runs 60 000 times."""
    k2, k1, one, g0, dt, half_dt = consts
    _mul(k2, h, hh)
    hh *= h
    _mul(k1, h, acc)
    np.subtract(one, acc, acc)
    acc += hh
    acc *= g0
    np.subtract(a_up_mps2, acc, acc)
    acc -= ab
    if transport_up_mps2 != 0.0:
        acc += transport_up_mps2
    acc *= dt
    v_new = np.add(v, acc)
    np.add(v, v_new, hh)
    # 0.5·x·dt as x·(0.5·dt): a product by a power of two is exact, so both round the same product
    # once (outside the subnormal range |x| < 2⁻¹⁰²¹, where the halving itself would round)
    hh *= half_dt
    return np.add(h, hh), v_new


def ins_steps(h: np.ndarray, v: np.ndarray, ab: np.ndarray, a_rows: np.ndarray, transport_up_mps2: float,
              consts: tuple[np.ndarray, ...], hh: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ins_step` for each row of ``a_rows`` (steps, N) in turn: the new (h, v), fresh arrays (``h``
    and ``v`` are not written). The same operations in the same order per step; between the steps the
    state stays in this call's own buffers (no new arrays), which with the per-step call of a method
    taken away is a third off the study's INS (60 000 steps of a dozen ufuncs on a few hundred floats)."""
    k2, k1, one, g0, dt, half_dt = consts
    mul, sub, add = np.multiply, np.subtract, np.add
    h_out = np.empty_like(h)
    # v_new and v are both read by a step's last operations: v alternates between two buffers
    v_bufs = (np.empty_like(v), np.empty_like(v))
    i = 0
    transport = transport_up_mps2 != 0.0
    for a_up_mps2 in a_rows:
        mul(k2, h, hh)
        mul(hh, h, hh)
        mul(k1, h, acc)
        sub(one, acc, acc)
        add(acc, hh, acc)
        mul(acc, g0, acc)
        sub(a_up_mps2, acc, acc)
        sub(acc, ab, acc)
        if transport:
            add(acc, transport_up_mps2, acc)
        mul(acc, dt, acc)
        v_new = v_bufs[i]
        add(v, acc, v_new)
        add(v, v_new, hh)
        mul(hh, half_dt, hh)  # 0.5·(v + v_new)·dt as (v + v_new)·(0.5·dt): ins_step's note
        add(h, hh, h_out)
        h, v = h_out, v_new
        i ^= 1
    return h, v


__all__ = ["BARO_C", "CANON", "GPS_C", "GPS_V_C", "P00", "P11", "SPREAD", "CovKernels", "CovStep", "StepConstants",
           "cov_step", "ins_step", "ins_steps", "transition_terms"]
