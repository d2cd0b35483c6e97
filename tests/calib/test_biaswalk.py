"""The accelerometer bias walk identified from a log (hilnav.calib.biaswalk, via identify_log) is the
simulated board's: a synthetic 20-minute flight from the error models (tests/calib/synthlog.py) with a
known random walk of the accelerometer bias, the in-flight vibration and the GPS velocity noise on top."""

from __future__ import annotations

import numpy as np
import pytest

from hilnav.calib.biaswalk import fit_avar, fit_bias_walk, pooled_avar
from hilnav.calib.fromlog import identify_log
from sim.errmodels import GpsErrors, ImuErrors
from tests.calib.synthlog import synth_log


@pytest.mark.parametrize(("walk", "seed"), [(0.003, 1), (0.01, 2), (0.03, 3)])
def test_a_simulated_bias_walk_is_recovered_within_20_percent(walk: float, seed: int) -> None:
    log = synth_log(seed=seed, duration_s=1200.0,
                    imu=ImuErrors(accel_noise_mps2=0.3, accel_bias_walk_mps2_per_rts=walk),
                    gps=GpsErrors(alt_noise_m=0.3, vel_noise_mps=0.1))
    found = identify_log(log.samples)
    assert found.accel_bias_rw_mps2_sqrt_s is not None, found.notes
    assert found.accel_bias_rw_mps2_sqrt_s == pytest.approx(walk, rel=0.2)
    # the white terms of the same fit are the simulated ones: the GPS velocity's 0.1 m/s
    assert found.accel_bias_walk["gps_vel_mps"] == pytest.approx(0.1, rel=0.2)


def test_no_walk_is_not_read_as_a_large_one() -> None:
    log = synth_log(seed=4, duration_s=1200.0, imu=ImuErrors(accel_noise_mps2=0.3),
                    gps=GpsErrors(alt_noise_m=0.3, vel_noise_mps=0.1))
    rw = identify_log(log.samples).accel_bias_rw_mps2_sqrt_s
    assert rw is None or rw < 1e-3  # the floor of what 20 minutes can show, against 3e-3..3e-2 above


def test_a_short_flight_says_it_cannot_tell() -> None:
    log = synth_log(seed=5, duration_s=60.0, imu=ImuErrors(accel_noise_mps2=0.3, accel_bias_walk_mps2_per_rts=0.01))
    found = identify_log(log.samples)
    assert found.accel_bias_rw_mps2_sqrt_s is None
    assert any("bias walk" in n for n in found.notes)


def test_the_allan_model_fit_inverts_its_own_curve() -> None:
    # AVAR(τ) = N²/τ + 3σv²/τ² + K²τ/3 sampled exactly: the fit gives back N, σv and K
    taus = np.array([2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0])
    n, sv, k = 0.05, 0.1, 0.01
    avar = n * n / taus + 3 * sv * sv / taus**2 + k * k * taus / 3
    assert fit_avar(taus, avar, np.full(taus.size, 1000.0)) == pytest.approx((n, sv, k), rel=1e-6)


def test_pooled_avar_skips_runs_too_short_for_a_cluster() -> None:
    rng = np.random.default_rng(0)
    white = rng.normal(0.0, 0.1, 4000)
    taus, avar, pairs = pooled_avar([white, white[:10]])
    assert taus[0] == 2.0 and np.all(pairs >= 8)
    # white blocks of σ: AVAR(τ) = σ²/m at m blocks per cluster
    assert avar[0] == pytest.approx(0.01 / 2, rel=0.1)
    assert fit_bias_walk([white]).rw_mps2_sqrt_s is None or fit_bias_walk([white]).rw_mps2_sqrt_s < 2e-3


def test_runs_of_cuts_at_every_break() -> None:
    from hilnav.calib.biaswalk import runs_of

    x = np.arange(10.0)
    ok = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1, 0], dtype=bool)
    assert [r.tolist() for r in runs_of(x, ok)] == [[0.0, 1.0], [3.0], [6.0, 7.0, 8.0]]
    assert runs_of(x, np.ones(10, dtype=bool))[0].tolist() == x.tolist()
    assert runs_of(x, np.zeros(10, dtype=bool)) == []
