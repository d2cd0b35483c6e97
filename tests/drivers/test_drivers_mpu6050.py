"""MPU-6050 pieces that need no bus: temperature vectors, rates, orientation, the cadence clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.mpu6050 import CadenceClock, gyro_rate_hz, resolve_orientation, temperature_c


@pytest.mark.parametrize(("raw", "temp"), [(0, 36.53), (-1000, 33.589), (340, 37.53), (-12420, 0.0)])
def test_temperature_vectors(raw: int, temp: float) -> None:
    assert temperature_c(raw) == pytest.approx(temp, abs=1e-3)


def test_gyro_rate_follows_dlpf() -> None:
    assert gyro_rate_hz(0) == 8000.0 and gyro_rate_hz(7) == 8000.0
    assert all(gyro_rate_hz(d) == 1000.0 for d in range(1, 7))


def test_orientation_presets() -> None:
    assert resolve_orientation("flat_up") == ((1, 0, 0), (0, -1, 0), (0, 0, -1))
    assert resolve_orientation("flat_down") == ((1, 0, 0), (0, 1, 0), (0, 0, 1))
    # rotated 90° about z: chip x points right
    assert resolve_orientation([[0, -1, 0], [-1, 0, 0], [0, 0, -1]]) == ((0, -1, 0), (-1, 0, 0), (0, 0, -1))


def _simulate(true_rate_hz: float, nominal_hz: float, seconds: float, jitter_s: float, seed: int) -> tuple:  # type: ignore[type-arg]
    """A sensor ticking at ``true_rate_hz`` read every ~20 ms with scheduling jitter."""
    rng = np.random.default_rng(seed)
    cc = CadenceClock(nominal_hz)
    t0 = 0.0
    phase = float(rng.uniform(0, 1.0 / true_rate_hz))
    cc.reset(t0)
    produced = 0
    now = t0
    errors = []
    stamps: list[float] = []
    while now < seconds:
        before = now + 0.02 + float(rng.uniform(0.0, jitter_s))
        # the FIFO_COUNT transfer happens a little after ``before`` and ``after`` is read once it is
        # done; one read in ten the thread is pre-empted on one side of the transfer for up to 5 ms
        t_transfer = before + float(rng.uniform(20e-6, 150e-6))
        now = t_transfer + float(rng.uniform(10e-6, 50e-6))
        if rng.uniform() < 0.1:
            if rng.uniform() < 0.5:
                before -= float(rng.uniform(0.0, 5e-3))
            else:
                now += float(rng.uniform(0.0, 5e-3))
        n_total = math.floor((t_transfer - t0 - phase) * true_rate_hz) + 1
        n = n_total - produced
        times = cc.stamp(n)
        stamps += times
        for k, t in enumerate(times):
            errors.append(t - (t0 + phase + (produced + k) / true_rate_hz))
        produced = n_total
        if n:
            cc.correct(now)
    return np.array(errors), np.array(stamps), cc


@pytest.mark.parametrize("drift", [0.0, 0.01, -0.01, 0.03])
def test_cadence_clock_tracks_oscillator_drift_and_ignores_jitter(drift: float) -> None:
    errors, stamps, cc = _simulate(200.0 * (1 + drift), 200.0, 30.0, jitter_s=0.015, seed=4)
    settled = errors[len(errors) // 2 :]
    assert np.abs(settled).max() < 1e-3  # the sample instants, within a fifth of a period
    assert cc.drift == pytest.approx(1 / (1 + drift) - 1, abs=5e-4)
    dts = np.diff(stamps[len(stamps) // 2 :])
    # the spacing varies by far less than the 15 ms read jitter
    assert dts.max() - dts.min() < 1e-3


def test_cadence_clock_never_stamps_a_sample_after_it_was_read() -> None:
    cc = CadenceClock(100.0)
    cc.reset(0.0)
    # nominal 0.01..0.05, but five counted by 0.03: the sensor is faster than assumed, so they share the
    # 30 ms (more than a period late: stepping back by the excess alone would go behind the last stamp)
    times = cc.stamp(5, t_read=0.03)
    assert times == pytest.approx([0.006, 0.012, 0.018, 0.024, 0.03]) and cc.t_last_s == pytest.approx(0.03)
    cc.correct(0.03)
    assert cc.t_last_s == pytest.approx(0.03)
    # less than a period late (the usual case at real time: a pass that woke a little early): the
    # batch keeps the period and ends at the read, after the last stamp
    times = cc.stamp(3, t_read=0.055)
    assert times == pytest.approx([0.035, 0.045, 0.055])
    # without t_read the old contract: the next periods on, corrected after the read
    assert cc.stamp(2) == pytest.approx([0.065, 0.075])


def test_a_step_in_stamp_is_accounted_as_in_correct() -> None:
    a, b = CadenceClock(200.0), CadenceClock(200.0)
    for cc in (a, b):
        cc.reset(0.0)
    late = []
    t = 0.0
    for k in range(1, 260):  # a sensor 2 % fast, read every 20 ms: the time base keeps falling late
        t = 0.02 * k
        n = math.floor(t * 204.0) - math.floor((t - 0.02) * 204.0)
        ta = a.stamp(n, t)
        a.correct(t)
        b.stamp(n)
        b.correct(t)
        late.append(max(0.0, b.t_last_s - t))
        assert ta[-1] <= t + 1e-12
    # the same loop, the same estimate of the oscillator: only where the stamps land differs
    assert a.drift == pytest.approx(b.drift) and a.last_error_s == pytest.approx(b.last_error_s)
    assert a.drift < -0.01


def test_cadence_clock_arguments() -> None:
    with pytest.raises(ValueError):
        CadenceClock(0.0)
