"""The service learns its baro and GPS noise from its alignment period (issue 13) and keeps it after a
fault; `[service] noise = "config"` (and --preset) keeps the config's."""

from __future__ import annotations

import dataclasses

from hilnav.nav import Estimator, NavConfig
from hilnav.service.noiselearn import AlignmentNoise, Learnt
from tests.faults.conftest import virtual_service


def _aligned_cfg(overrides: dict) -> tuple[NavConfig, NavConfig, AlignmentNoise | None]:
    with virtual_service(overrides) as svc:
        svc.advance_virtual(30.0)
        assert svc.fusion.estimator.phase == "nav"
        return svc.cfg.nav, svc.fusion.estimator.cfg, svc.fusion.noise


def test_the_baro_noise_of_the_board_is_learnt_during_alignment_and_gains_designed_from_it():
    # a board whose baro is 4x noisier than the [nav] default says
    configured, used, learner = _aligned_cfg({"sim": {"errors": {"baro": {"noise_m": 0.44}}}})
    assert learner is not None and learner.done
    assert configured.baro_noise_m == NavConfig().baro_noise_m
    assert 0.44 * 0.8 < used.baro_noise_m < 0.44 * 1.25, used.baro_noise_m
    # the gains are designed from what was learnt (the noise and the sensors' rates), not the configured ones
    assert (used.c1, used.c2, used.c3) != (configured.c1, configured.c2, configured.c3)


def test_a_fault_after_learning_restarts_from_what_was_learnt():
    with virtual_service({"sim": {"errors": {"baro": {"noise_m": 0.44}}}}) as svc:
        svc.advance_virtual(30.0)
        learnt = svc.fusion.estimator.cfg
        svc.fusion._estimator_fault(svc.clock.now(), "test", None)
        assert svc.fusion.estimator.cfg == learnt


def test_noise_config_keeps_the_configured_model():
    configured, used, learner = _aligned_cfg({"service": {"noise": "config"},
                                              "sim": {"errors": {"baro": {"noise_m": 0.44}}}})
    assert learner is None
    assert used.baro_noise_m == configured.baro_noise_m and used.c1 == configured.c1


def test_a_parameter_set_while_the_noise_job_runs_is_kept():
    base = NavConfig()
    learnt = Learnt(base, dataclasses.replace(base, baro_noise_m=0.4, gps_alt_noise_m=1.1))
    est = Estimator(base)
    # PARAM_SET during the job: one field the job did not touch, one it did
    est.reconfigure(dataclasses.replace(base, mode="tanh", gps_alt_noise_m=2.0))
    used = AlignmentNoise(base).apply(est, learnt)
    assert used is est.cfg
    assert (used.mode, used.gps_alt_noise_m, used.baro_noise_m) == ("tanh", 2.0, 0.4)
    # ...and with nothing changed meanwhile, the learnt config as it is
    est2 = Estimator(base)
    assert AlignmentNoise(base).apply(est2, learnt) is learnt.nav and est2.cfg is learnt.nav
