"""The alignment window (hilnav.nav.alignment): the means, the still test and the baro climb-rate line."""

import math

import pytest

from hilnav.nav import NavConfig
from hilnav.nav.alignment import Alignment
from hilnav.samples import ImuSample


def _still(a: Alignment, n: int, t0: float = 0.0, wobble: float = 0.0) -> None:
    for k in range(n):
        a.add_imu(ImuSample(t0 + k * 0.01, 0.1, -0.2, -9.8 + wobble * (k % 2), 0.001, -0.002, 0.0005))


def test_means_and_still_test_of_a_still_window():
    cfg = NavConfig()
    a = Alignment()
    _still(a, 100)
    assert a.n == 100 and a.t0 == 0.0 and a.first_t_s == 0.0
    assert a.mean_f() == pytest.approx((0.1, -0.2, -9.8))
    assert a.mean_w() == pytest.approx((0.001, -0.002, 0.0005))
    assert a.f_norm_mean() == pytest.approx(math.sqrt(0.01 + 0.04 + 9.8**2))
    assert a.still(cfg)
    a.add_gps(100.0, (2 * cfg.still_gps_speed_mps) ** 2, cfg.still_gps_speed_mps)
    assert not a.still(cfg)  # GPS shows motion


def test_a_shaking_window_is_not_still_and_restart_keeps_the_first_time():
    cfg = NavConfig()
    a = Alignment()
    _still(a, 50, wobble=4.0 * cfg.still_accel_mps2)
    assert not a.still(cfg)
    a.restart()
    assert a.n == 0 and a.first_t_s == 0.0  # align_timeout_s counts from the first window
    _still(a, 10, t0=5.0)
    assert a.t0 == 5.0 and a.first_t_s == 0.0
    a.stop()
    _still(a, 10, t0=9.0)
    assert a.first_t_s == 9.0


def test_baro_line_gives_the_climb_rate_and_the_means():
    a = Alignment()
    assert math.isnan(a.baro_mean_m()) and math.isnan(a.gps_mean_m())
    for k in range(4):
        a.add_baro(10.0 + 0.5 * k, 200.0 + 1.5 * k)
    assert a.baro_vz_up(11.5, 500.0) is None  # fewer than 5 samples
    a.add_baro(12.0, 206.0)
    assert a.baro_vz_up(12.0, 500.0) == pytest.approx(3.0)
    assert a.baro_vz_up(12.0, 2.0) is None  # beyond the limit
    assert a.baro_mean_m() == pytest.approx(203.0)
