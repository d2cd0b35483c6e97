"""The INS history ring (hilnav.nav.history): interpolation at a sample's own time, the O(1) shift of
every stored step by a correction, the ring's wrap and its size from NavConfig.history_s."""

import pytest

from hilnav.nav import Estimator, NavConfig
from hilnav.nav.history import IMU_RATE_MAX_HZ, InsHistory, capacity_for


def test_capacity_follows_history_s_at_the_fastest_imu_rate():
    assert capacity_for(0.5) == 512 == round(0.5 * IMU_RATE_MAX_HZ)
    assert capacity_for(2.0) == 2048
    est = Estimator(NavConfig(history_s=1.0))
    assert est.history.capacity == 1024
    est.reconfigure(est.cfg.with_(history_s=0.25))
    assert est.history.capacity == 256
    for bad in (0.0, -1.0, 61.0):
        with pytest.raises(ValueError, match="history_s"):
            capacity_for(bad)
    with pytest.raises(ValueError, match="history_s"):
        NavConfig(history_s=120.0)


def test_at_interpolates_between_the_steps_around_a_time():
    h = InsHistory(8)
    assert h.at(0.0) == (None, None)  # empty
    for k in range(5):
        h.push(k * 0.1, 100.0 + k, float(k))
    assert h.at(0.25) == pytest.approx((102.5, 2.5))
    assert h.at(0.4) == (None, None)  # not older than the newest: the current state is the best
    assert h.at(-1.0) == (100.0, 0.0)  # older than the history: the oldest step


def test_shift_moves_every_stored_step_and_restart_forgets_it():
    h = InsHistory(4)
    for k in range(3):
        h.push(float(k), 10.0 * k, 1.0)
    h.shift(2.0, -0.5)
    assert h.at(0.5) == pytest.approx((7.0, 0.5))
    h.push(3.0, 50.0, 2.0)  # stored relative to the offset: read back as pushed
    assert h.at(2.5) == pytest.approx((36.0, 1.25))
    h.clear()
    assert h.n == 0 and h.off_h == 2.0  # clear keeps the offsets
    h.restart()
    assert h.n == 0 and h.off_h == 0.0 and h.off_v == 0.0


def test_the_ring_wraps_and_keeps_the_newest_capacity_steps():
    h = InsHistory(4)
    for k in range(10):
        h.push(float(k), float(k), 0.0)
    assert h.n == 4
    assert h.at(7.5) == pytest.approx((7.5, 0.0))
    assert h.at(1.0) == (6.0, 0.0)  # steps 0-5 fell out: the oldest kept is 6
    with pytest.raises(ValueError):
        InsHistory(1)
