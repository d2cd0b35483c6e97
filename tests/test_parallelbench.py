"""The cores' yardstick of ``hilnav bench`` (hilnav.parallelbench.core_speedup): what it measures, not how
fast (speed is the bench's, never a test's)."""

from __future__ import annotations

import math

from hilnav import parallelbench


def test_one_job_is_one_core_without_a_measurement() -> None:
    assert parallelbench.core_speedup(1) == {"jobs": 1, "speedup": 1.0, "rounds": 0, "alone_s": None,
                                             "together_s": None}


def test_the_yardstick_runs_its_loop_alone_and_on_every_worker_at_once() -> None:
    r = parallelbench.core_speedup(2, rounds=2, n=20_000)
    assert r["jobs"] == 2 and r["rounds"] == 2
    assert r["alone_s"] > 0.0 and r["together_s"] > 0.0
    # a ratio of two timings on a host whose speed moves: no bound but its sign is sure
    assert math.isfinite(r["speedup"]) and r["speedup"] > 0.0


def test_the_loop_reports_its_span_on_the_shared_clock() -> None:
    t0, t1 = parallelbench._spin(1000)
    assert 0.0 < t0 <= t1
