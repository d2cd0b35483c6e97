"""hilnav.nav.attitude.Tilt: levelling, propagation of the down axis with the gyros (d' = d × ω), the
accelerometer correction and its gates (docs/estimator.md)."""

from __future__ import annotations

import math

import pytest

from hilnav.atmosphere import G0_MPS2
from hilnav.nav.attitude import Tilt

G = G0_MPS2


def test_levelling_reads_roll_and_pitch_from_the_specific_force() -> None:
    t = Tilt(tau_s=30.0, gate_mps2=0.5)
    roll, pitch = math.radians(10.0), math.radians(-5.0)
    # FRD specific force at rest: -g times the body components of down
    d = (-math.sin(pitch), math.sin(roll) * math.cos(pitch), math.cos(roll) * math.cos(pitch))
    t.level(*(-G * c for c in d))
    assert (t.roll_rad, t.pitch_rad) == pytest.approx((roll, pitch), abs=1e-12)
    with pytest.raises(ValueError, match="zero specific force"):
        t.level(0.0, 0.0, 0.0)


def test_at_rest_the_down_force_is_gravity_and_nothing_is_gated() -> None:
    t = Tilt(tau_s=30.0, gate_mps2=0.5)
    t.level(0.0, 0.0, -G)
    for _ in range(200):
        f_d = t.step(0.0, 0.0, -G, 0.0, 0.0, 0.0, 0.005)
    assert f_d == pytest.approx(-G) and t.gated == 0


def test_the_gyros_turn_the_down_axis() -> None:
    t = Tilt(tau_s=30.0, gate_mps2=0.5)
    t.level(0.0, 0.0, -G)
    rate = math.radians(20.0)  # roll right at 20 °/s for 1 s, no correction (aid off)
    for _ in range(1000):
        t.step(0.0, 0.0, -G, rate, 0.0, 0.0, 0.001, aid=False)
    assert t.roll_rad == pytest.approx(math.radians(20.0), abs=1e-3) and t.gated == 1000


def test_the_accelerometer_pulls_a_wrong_tilt_back_with_its_time_constant() -> None:
    tau = 2.0
    t = Tilt(tau_s=tau, gate_mps2=0.5)
    t.level(0.0, G * math.sin(0.1), -G * math.cos(0.1))  # believes 0.1 rad of roll, is level
    for _ in range(int(tau / 0.005)):
        t.step(0.0, 0.0, -G, 0.0, 0.0, 0.0, 0.005)
    assert abs(t.roll_rad) == pytest.approx(0.1 * math.exp(-1.0), rel=0.02)  # one time constant: 1/e


def test_accelerating_or_turning_suspends_the_correction() -> None:
    t = Tilt(tau_s=1.0, gate_mps2=0.5, turn_gate_radps=0.05)
    t.level(0.0, 0.0, -G)
    t.step(3.0, 0.0, -G, 0.0, 0.0, 0.0, 0.005)  # |f| off g by 0.45 m/s²: inside the 0.5 m/s² gate
    assert t.gated == 0
    t.step(6.0, 0.0, -G, 0.0, 0.0, 0.0, 0.005)  # a hard horizontal acceleration: outside it
    t.step(0.0, 0.0, -G, 0.0, 0.0, 0.1, 0.005)  # yawing faster than the turn gate
    assert t.gated == 2


def test_a_shorter_time_constant_corrects_faster() -> None:
    slow, fast = Tilt(tau_s=30.0, gate_mps2=0.5), Tilt(tau_s=30.0, gate_mps2=0.5)
    for t in (slow, fast):
        t.level(0.0, G * math.sin(0.1), -G * math.cos(0.1))
    fast.set_tau(0.5)  # what the estimator does after an IMU gap, whose rotation the gyros did not see
    for _ in range(100):
        slow.step(0.0, 0.0, -G, 0.0, 0.0, 0.0, 0.005)
        fast.step(0.0, 0.0, -G, 0.0, 0.0, 0.0, 0.005)
    assert abs(fast.roll_rad) == pytest.approx(0.1 * math.exp(-1.0), rel=0.02)
    assert abs(slow.roll_rad) == pytest.approx(0.1 * math.exp(-0.5 / 30.0), rel=0.02)
