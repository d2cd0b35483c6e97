"""The tabulated IMU truth the real-time simulators use: close to the exact world, computed ahead."""

from __future__ import annotations

import numpy as np

from sim.truthcache import GRID_S, TabulatedImuTruth, max_interpolation_error
from sim.world import PROFILES, TruthWorld


def test_interpolation_error_is_far_below_an_lsb_over_the_whole_profile() -> None:
    world = TruthWorld(PROFILES["default3d"], seed=3)
    worst = max(max_interpolation_error(world, t0, t0 + 30.0) for t0 in np.arange(0.0, 600.0, 30.0))
    # the 16 g range's LSB is 4.8e-3 m/s²; the error must stay two orders below the finest (2 g: 6e-4)
    assert 0.0 < worst < 1e-5


def test_grid_points_are_the_worlds_own_values() -> None:
    world = TruthWorld(PROFILES["default3d"], seed=3)
    tab = TabulatedImuTruth(world)
    t = 123.0 + GRID_S * np.arange(50)
    f_tab, w_tab = tab.imu_truth(t)
    f_ex, w_ex = world.imu_truth(t)
    np.testing.assert_allclose(f_tab, f_ex, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w_tab, w_ex, rtol=0, atol=1e-12)


def test_prefetch_computes_the_chunk_before_it_is_asked_for() -> None:
    tab = TabulatedImuTruth(TruthWorld(PROFILES["default3d"], seed=3))
    tab.prefetch(42.3)
    assert tab.chunks_computed == 1
    tab.imu_truth(np.array([42.0, 42.5, 42.9]))  # the same 1 s chunk: nothing more to compute
    assert tab.chunks_computed == 1
    tab.prefetch(float("nan"))  # a clock that has no time yet: nothing to do
    assert tab.chunks_computed == 1
