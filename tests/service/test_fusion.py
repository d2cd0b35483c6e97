"""Fusion: what the service logs when navigation starts."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest

from hilnav.nav import Estimator, NavConfig
from hilnav.service.builder import Parts
from tests.service.fakes import report_of


def test_the_aligned_line_says_how_navigation_started(caplog: pytest.LogCaptureFixture) -> None:
    """A vehicle that was never still (the simulator's armed-board vibration, a restart in flight) starts
    without a gyro bias and with a large 1σ: the log says so instead of implying a static alignment."""
    report = report_of(Parts())
    notes: list[tuple[str, ...]] = []
    report.notifier = SimpleNamespace(notify=lambda *a: notes.append(a))
    est = Estimator(NavConfig())
    caplog.set_level(logging.INFO, "hilnav")
    for how, words in (("static", "(static alignment, 10 s still: tilt and gyro bias from the means)"),
                       ("forced", "(no still 10 s in 60 s: tilt from the mean specific force, no gyro bias)"),
                       ("in flight", "(in-flight alignment, the vehicle not still: tilt from 2 s of specific "
                                     "force, 1σ ≥ 5 m to start, no gyro bias)"),
                       ("reinitialised", "(re-initialised from the aiding)")):
        est.aligned_by = how
        report.on_aligned(est)
        assert words in caplog.records[-1].getMessage()
    assert len(notes) == 4 and notes[-1][0] == "READY=1"
