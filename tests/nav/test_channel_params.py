"""The channel's parameters (frozen, a Law enum), what a batch refuses, the bias walk's adaptation as
channel state, and a live reconfiguration that carries the estimate on."""

import dataclasses

import numpy as np
import pytest

from hilnav.nav import NavConfig, VerticalChannel
from hilnav.nav.channel_params import ChannelParams
from hilnav.nav.gravity import GravityModel
from hilnav.nav.laws import Law
from hilnav.nav.vertical import BatchChannel


def test_params_are_frozen_and_carry_the_law_as_an_enum():
    p = ChannelParams.of(NavConfig(mode="tanh"))
    assert p.law is Law.TANH and p.kalman is False and p.exact_linear is False
    k = ChannelParams.of(NavConfig(mode="kalman"))
    assert k.law is Law.CONSTANT and k.kalman is True and k.exact_linear is True
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.c1 = 1.0  # type: ignore[misc]


def test_batch_holds_per_element_laws_and_never_takes_the_exact_linear_shortcut():
    cfgs = [NavConfig(mode=m) for m in ("constant", "tanh", "sinh", "kalman")]
    b = VerticalChannel.batch(cfgs, np.zeros(4), np.zeros(4))
    assert isinstance(b, BatchChannel)
    assert list(b.p.law) == [Law.CONSTANT, Law.TANH, Law.SINH, Law.CONSTANT]
    assert list(b.p.kalman) == [False, False, False, True]
    assert b.p.exact_linear is False
    assert type(VerticalChannel.single(cfgs[0])) is VerticalChannel


@pytest.mark.parametrize("field", ["noise_adapt_n", "accel_bias_adapt_n"])
def test_batch_refuses_the_online_adaptations(field: str):
    cfgs = [NavConfig(), NavConfig(**{field: 5})]
    with pytest.raises(ValueError, match=f"config 1 has .*{field.split('_n')[0]}"):
        VerticalChannel.batch(cfgs, np.zeros(2), np.zeros(2))
    VerticalChannel.single(cfgs[1])  # one filter runs it


def test_batch_refuses_configs_that_do_not_share_the_noise_model():
    with pytest.raises(ValueError, match="must share r_baro"):
        VerticalChannel.batch([NavConfig(), NavConfig(baro_noise_m=2.0)], np.zeros(2), np.zeros(2))


def _run_with_bias_walk(cfg: NavConfig, seconds: float) -> VerticalChannel:
    rng = np.random.default_rng(3)
    vc = VerticalChannel.single(cfg, 100.0)
    g = GravityModel.at(45.0).g(100.0)
    for k in range(int(seconds * 100)):
        vc.propagate(g + 0.05 + rng.normal(0, 0.3), 0.01)  # a 0.05 m/s² bias to learn
        if k % 10 == 9:
            vc.baro_update(100.0 + rng.normal(0, 0.5), 0.1, True)
            vc.gps_update(100.0 + rng.normal(0, 0.3), rng.normal(0, 0.05))
    return vc


def test_bias_walk_adaptation_is_channel_state_bounded_around_the_configured_walk():
    cfg = NavConfig(accel_bias_adapt_n=10, accel_bias_adapt_bound=10.0)
    vc = _run_with_bias_walk(cfg, 30.0)
    q0 = cfg.accel_bias_rw_mps2_sqrt_s**2
    assert vc.p.qab == q0  # the parameter stays what was configured
    assert vc.qab != q0 and q0 / 100.0 <= vc.qab <= q0 * 100.0
    off = _run_with_bias_walk(NavConfig(), 30.0)
    assert off.qab == q0  # off: the configured walk throughout


def test_reconfigured_carries_state_runs_and_counts_and_takes_the_new_parameters():
    vc = _run_with_bias_walk(NavConfig(accel_bias_adapt_n=10), 20.0)
    new = vc.reconfigured(NavConfig(mode="tanh"))
    assert (new.h, new.v, new.ab, new.bb, new.t_s, new.t_cov_s) == (vc.h, vc.v, vc.ab, vc.bb, vc.t_s, vc.t_cov_s)
    assert new.P == vc.P and new.P is not vc.P
    assert new.counts is vc.counts and new.counts["gps_updates"] > 0
    assert new.p.law is Law.TANH and new.qab == new.p.qab  # the adapted walk does not carry over
    assert new.lat_deg == vc.lat_deg and new.c0 == vc.c0
