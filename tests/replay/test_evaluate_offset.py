"""The loop modes' baro offset that follows GPS ([H] house extension, baro_offset_tau_s), as the
evaluation shows it: a baro that drifts against GPS no longer turns a GPS loss into a jump."""

from __future__ import annotations

import pytest

from hilnav.presets import PAPER
from hilnav.replay.evaluate import EvalSettings, evaluate_log
from sim.errmodels import BaroErrors
from tests.calib.synthlog import synth_log


@pytest.mark.parametrize("mode", ["constant", "sinh"])
def test_offset_following_gps_removes_the_jump_at_gps_loss(mode: str) -> None:
    # a baro bias that wanders by metres within minutes (a real board), white noise small
    log = synth_log(seed=11, duration_s=200.0, baro=BaroErrors(noise_m=0.1, bias_m=3.0, bias_tau_s=300.0))
    # a loop fast enough to pull the altitude onto the baro within the window (C1 = 3/τ, τ = 10 s)
    nav = PAPER.apply().with_(gain_source="tau", tau_s=10.0, gps_alt_noise_m=0.3, gps_vel_noise_mps=0.1)
    windows = ((100.0, 125.0), (150.0, 175.0))
    off = evaluate_log(log, EvalSettings(nav=nav, modes=(mode,), windows=windows))
    on = evaluate_log(log, EvalSettings(nav=nav.with_(baro_offset_tau_s=10.0), modes=(mode,), windows=windows))
    for w_off, w_on in zip(off.windows, on.windows, strict=True):
        a_off, a_on = w_off.modes[mode]["alt_rms_m"], w_on.modes[mode]["alt_rms_m"]
        base = w_on.baselines["baro_offset"]["alt_rms_m"]
        assert a_on < 0.8 * a_off
        assert a_on < 1.2 * base  # about as good as baro + the offset learnt before the window


def test_the_paper_preset_keeps_the_papers_loop() -> None:
    assert PAPER.apply().baro_offset_tau_s == 0.0


def test_covariance_matching_estimates_the_baro_noise_within_its_bounds() -> None:
    # [H] noise_adapt_n: a baro noisier than configured (0.18 m against 0.11 m) is matched; one far
    # noisier (0.5 m) stops at the bound, 4 × the configured variance
    import numpy as np

    from hilnav.nav import NavConfig
    from hilnav.nav.vertical import VerticalChannel

    def matched(n: int, sigma_m: float) -> float:
        rng = np.random.default_rng(5)
        cfg = NavConfig().with_(mode="kalman", noise_adapt_n=n)
        vc = VerticalChannel.single(cfg, 0.0, 0.0)
        for k in range(3000):
            vc.propagate(9.80665 + rng.normal(0, 0.3), 0.02)
            if k % 5 == 0:
                vc.baro_update(rng.normal(0, sigma_m), 0.1, True)
        return float(vc._matched_r("baro", cfg.baro_noise_m**2))

    r0 = NavConfig().baro_noise_m ** 2
    assert matched(0, 0.18) == r0  # off: the configured noise
    assert 0.7 * 0.18**2 <= matched(200, 0.18) <= 1.3 * 0.18**2
    assert matched(200, 0.5) == 4.0 * r0
