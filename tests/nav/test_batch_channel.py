"""BatchChannel's stacked arithmetic (hilnav.nav.batch_ops) is bit for bit VerticalChannel's entry-by-entry
equations run on arrays: the same batch stepped through both, every state, covariance, output variance,
gain and count compared by its bytes after every call, over gate rejections, re-acquisitions of each
gate, a baro-bias reset, an outage with the adaptive laws and a floored innovation variance."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hilnav.nav.channel_params import ChannelParams
from hilnav.nav.config import NavConfig
from hilnav.nav.gravity import GravityModel
from hilnav.nav.vertical import BatchChannel, VerticalChannel

MODES = ("constant", "tanh", "sinh", "kalman")


class _EntryByEntry(BatchChannel):
    """The batch with VerticalChannel's own methods for everything BatchChannel specialises: P a plain
    list of arrays, the covariance entry by entry, the updates through their generic masked branches."""

    P: Any = None  # an instance attribute again (not BatchChannel's stacked storage)
    propagate = VerticalChannel.propagate
    _propagate_cov = VerticalChannel._propagate_cov
    output_var = VerticalChannel.output_var
    _joseph = VerticalChannel._joseph
    baro_update = VerticalChannel.baro_update
    _gps_update = VerticalChannel._gps_update
    _reset_to = VerticalChannel._reset_to


def _pair(cfgs: list[NavConfig], alt0: np.ndarray, vz0: np.ndarray) -> tuple[BatchChannel, BatchChannel]:
    fast = VerticalChannel.batch(cfgs, alt0, vz0)
    return fast, _EntryByEntry(ChannelParams.batched(cfgs), alt0, vz0 + np.zeros(len(cfgs)), fast.lat_deg)


def _bytes(x: Any) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


def _assert_same(fast: BatchChannel, ref: BatchChannel, where: str) -> None:
    for name in ("h", "v", "ab", "bb", "t_gps_s", "baro_innov_m", "baro_ratio", "gps_ratio", "gps_vel_ratio",
                 "c1_eff", "c2_eff", "c3_eff"):
        assert _bytes(getattr(fast, name)) == _bytes(getattr(ref, name)), (where, name)
    assert _bytes(fast.covariance()) == _bytes(ref.covariance()), (where, "P")
    assert _bytes(fast.output_var()) == _bytes(ref.output_var()), (where, "output_var")
    for key in ref.counts:
        assert np.array_equal(fast.counts[key], ref.counts[key]), (where, key)


def _configs() -> list[NavConfig]:
    # tight gates and a short re-acquisition so that a few hundred steps see every gate path; the
    # offset follower on (its masked step); two gain sets per mode
    base = NavConfig(baro_gate_m=1.5, gps_gate_sigma=2.5, reacquire_samples=3, gate_reset_s=0.5,
                     baro_offset_tau_s=3.0)
    return [base.with_(mode=m, c1=base.c1 * f) for m in MODES for f in (1.0, 1.5)]


def test_stacked_batch_is_the_entry_by_entry_equations_bit_for_bit() -> None:
    rng = np.random.default_rng(27)
    cfgs = _configs()
    n = len(cfgs)
    fast, ref = _pair(cfgs, 100.0 + rng.normal(0, 1.0, n), rng.normal(0, 0.1, n))
    trace_f: list[tuple[Any, Any, Any, Any]] = []
    trace_r: list[tuple[Any, Any, Any, Any]] = []
    fast.gain_trace, ref.gain_trace = trace_f, trace_r
    g = GravityModel.at(45.0).g(100.0)
    pending: list[np.ndarray] = []
    for k in range(3000):
        a = g + rng.normal(0, 0.05, n)
        ref.propagate(a, 0.01)
        pending.append(a)  # the fast batch steps between aiding instants at once, as the study does
        if k % 10 != 9:
            continue
        fast.propagate_steps(np.array(pending), 0.01)
        pending.clear()
        gps = not 1200 < k < 1800
        hb = 100.0 + rng.normal(0, 1.0, n)
        if 400 < k < 700:
            hb[:3] += 20.0  # a baro that persists away from GPS: the bias takes it
        if 2000 < k < 2300:
            hb[n - 2:] += 30.0  # ... and in an outage's wake, h re-acquires
        for c in (fast, ref):
            c.baro_update(hb, 0.1, gps)
        _assert_same(fast, ref, f"baro {k}")
        if k == 1500:  # a covariance that lost positive definiteness: S floored at R
            p = fast.P
            p[0] = p[0].copy()
            p[0][1] = -1.0
            fast.P, ref.P = p, list(p)
        if gps:
            hg = 100.0 + rng.normal(0, 0.05, n)
            vg = rng.normal(0, 1e-3, n)
            if 900 < k < 1100:
                hg[3:5] += 8.0  # a GPS altitude jump: that gate re-acquires
            if 2500 < k < 2700:
                vg[5:7] += 2.0  # a velocity jump
            for c in (fast, ref):
                c.gps_update(hg, vg)
            _assert_same(fast, ref, f"gps {k}")
    assert len(trace_f) == len(trace_r) > 0
    for kf, kr in zip(trace_f, trace_r):
        assert _bytes(np.broadcast_arrays(*kf)) == _bytes(np.broadcast_arrays(*kr))
    counts = {key: int(np.sum(v)) for key, v in fast.counts.items()}
    for key in ("baro_rejected", "gps_rejected", "gps_vel_rejected", "gate_resets", "baro_bias_resets",
                "vel_resets", "innov_var_floored"):
        assert counts[key] > 0, (key, counts)


def test_covariance_storage_reads_as_copies_and_is_set_in_place() -> None:
    b = VerticalChannel.batch([NavConfig()] * 3, np.zeros(3), np.zeros(3))
    storage = b._pm
    entries = [np.full(3, float(i)) for i in range(10)]
    b.P = entries
    assert b._pm is storage
    assert all(np.array_equal(x, y) for x, y in zip(b.P, entries))
    p = b.P
    p[0][:] = 99.0  # a copy: the channel's covariance is not changed through it
    assert b.P[0].tolist() == [0.0, 0.0, 0.0]
    b.P = [1.0] * 10  # a scalar entry is every element's
    assert b.covariance().shape == (3, 4, 4) and np.all(b.covariance() == 1.0)
    with pytest.raises(ValueError, match="10 unique covariance entries"):
        b.P = [1.0] * 9


def test_the_generic_entry_points_agree_too() -> None:
    """The six-argument Joseph form and the coast over a gap: what the study does not call still runs the
    same arithmetic."""
    rng = np.random.default_rng(5)
    cfgs = _configs()
    n = len(cfgs)
    fast, ref = _pair(cfgs, 100.0 + rng.normal(0, 1.0, n), np.zeros(n))
    for c in (fast, ref):
        c.propagate(np.full(n, GravityModel.at(45.0).g(100.0)), 0.1)
        c.coast(0.7, 2.0)
    _assert_same(fast, ref, "coast")
    k = [rng.normal(0, 0.1, n), rng.normal(0, 0.01, n), 0.001, 0.0]
    p = fast.P
    c4 = (p[0], p[1], p[2], p[3])
    s = p[0] + 1.0
    fast._joseph(*k, c4, s)
    ref._joseph(*k, c4, s)
    _assert_same(fast, ref, "joseph")


def test_several_ins_steps_at_once_are_the_steps_one_by_one() -> None:
    """propagate_steps (hilnav.nav.batch_ops.ins_steps) is propagate per row, bit for bit, with the
    transport term on; the arrays it was given are not written, and no step is no change."""
    rng = np.random.default_rng(9)
    cfgs = _configs()
    n = len(cfgs)
    one = VerticalChannel.batch(cfgs, 100.0 + rng.normal(0, 1.0, n), rng.normal(0, 0.1, n))
    many = VerticalChannel.batch(cfgs, one.h.copy(), one.v.copy())
    for c in (one, many):
        c.transport_up_mps2 = 1e-3
    h0, v0 = many.h, many.v
    h0_bytes = _bytes(h0)
    rows = GravityModel.at(45.0).g(100.0) + rng.normal(0, 0.05, (7, n))
    for a in rows:
        one.propagate(a, 0.01)
    many.propagate_steps(rows, 0.01)
    many.propagate_steps(rows[:0], 0.01)
    assert _bytes(many.h) == _bytes(one.h) and _bytes(many.v) == _bytes(one.v)
    assert many.t_s == one.t_s
    assert _bytes(h0) == h0_bytes and many.h is not h0 and many.v is not v0


def test_the_law_moments_are_computed_once_per_run_of_equal_neighbours_bit_for_bit() -> None:
    """A row's filters share S in an outage: the quadrature runs once per run of neighbours with the same
    law, clamp, floor and S, and gives every element the bits of computing each one apart (the same
    batch with every element marked different), across law boundaries, a lone value and a NaN."""
    base = NavConfig()
    cfgs = [base.with_(mode=m) for m in ("tanh", "sinh", "constant", "kalman") for _ in range(6)]
    cfgs += [base.with_(mode="sinh", sinh_clamp_x=2.0)] * 3  # the same law, another clamp: its own run
    n = len(cfgs)
    shared, apart = (VerticalChannel.batch(cfgs, np.full(n, 100.0), np.zeros(n)) for _ in range(2))
    assert isinstance(shared, BatchChannel) and isinstance(apart, BatchChannel)
    apart._law_change[:] = True  # every element its own run: the quadrature on each
    s = np.repeat([0.8, 0.8, 2.5, 2.5, 0.3], [6, 6, 6, 6, 3]).astype(float)  # equal S across a law change too
    s[3] = 4.0  # a lone value inside a row's run
    s[20] = np.nan
    calls: list[int] = []
    real = BatchChannel._gh_moments

    def counted(self, sq, at):  # type: ignore[no-untyped-def]
        calls.append(len(sq))
        return real(self, sq, at)

    BatchChannel._gh_moments = counted  # type: ignore[method-assign]
    try:
        got, want = shared._law_moments(s), apart._law_moments(s)
    finally:
        BatchChannel._gh_moments = real  # type: ignore[method-assign]
    for a, b in zip(got, want, strict=True):
        assert _bytes(a) == _bytes(b)
    # tanh split by the lone value (3 runs), sinh (1), constant and kalman, whose law is the same constant
    # one, split by the NaN (3), the other clamp (1)
    assert calls == [8, n]
    assert np.isnan(got[1][20]) and np.isfinite(np.delete(got[1], 20)).all() and np.isfinite(got[0]).all()
