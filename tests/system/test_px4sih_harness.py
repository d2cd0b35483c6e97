"""The PX4 SIH harness's own logic (tests/system/px4sih.py), without PX4: where PX4's timesync reset, and
which failed flights are flown again."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from . import px4sih


def _flight(lag_ms: list[float], log: str = "", stall: bool = False) -> dict[str, Any]:
    """A flight's vehicle_visual_odometry at 10 Hz from PX4 time 1 s (arrival - stamp per sample, 0: stamped
    at arrival) and a timesync_status whose PX4 clock runs 2 % slower than hilnav's (``stall``: a second of
    PX4's that took 1.62 s of hilnav's, 62 % slower)."""
    t = 1_000_000 + 100_000 * np.arange(len(lag_ms), dtype=np.uint64)
    vo = {"timestamp": t, "timestamp_sample": (t.astype(np.int64) - np.round(np.array(lag_ms) * 1e3)).astype(np.uint64)}
    ts_t = 1_000_000 * np.arange(1, 6, dtype=np.uint64)
    rem = ts_t.astype(float) * 1.02
    if stall:
        rem[3:] += 0.6e6
    ts = {"timestamp": ts_t, "remote_timestamp": rem.astype(np.uint64)}
    return {"vehicle_visual_odometry": vo, "timesync_status": ts, "log": log}


def test_a_reset_is_where_stamps_on_hilnavs_time_step_back_to_arrival() -> None:
    # unsynchronised at first (not a reset), synchronised from 0.3 s, reset at 0.6 s 80 ms ahead, again at 1.0 s
    f = _flight([0, 0, 0, 5, -40, -80, 0, 0, 3, 2, 0])
    vo = f["vehicle_visual_odometry"]
    assert px4sih.timesync_resets(vo, 0, 1e12) == [(0.6, -80.0), (1.0, 2.0)]
    # only those within the PX4 times asked for
    assert px4sih.timesync_resets(vo, vo["timestamp"][0] + 0.8e6, 1e12) == [(1.0, 2.0)]
    assert px4sih.timesync_resets(_flight([0, 0, 4, 4])["vehicle_visual_odometry"], 0, 1e12) == []


def test_the_clock_report_gives_the_slip_and_the_resets_pxs_log_names() -> None:
    f = _flight([0], log="INFO x\nWARN  [timesync] time jump detected. Resetting time synchroniser.\n")
    assert px4sih.clock_report(f["timesync_status"], f["log"]) == (
        "PX4's clock ran 2.0 % slower than hilnav's (worst second 2.0 %); 1 timesync resets in PX4's log")


def _run(flights: list[dict[str, Any]], fails: list[bool], tmp_path: Path) -> list[str]:
    flown: list[str] = []

    def fly(root: Path) -> dict[str, Any]:
        flown.append(root.name)
        return flights[len(flown) - 1]

    def judge(f: dict[str, Any]) -> None:
        assert not fails[len(flown) - 1], "PX4 z off the truth"

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            px4sih.judge_flights(fly, judge, 0.0, tmp_path)
        finally:
            # every flight but the last flown was flown again, and says so in a warning naming it
            warned = [str(w.message).split(" not judged")[0] for w in caught
                      if w.category is px4sih.HarnessClockWarning]
            assert warned == [f"PX4 SIH flight {k}" for k in range(1, len(flown))]
    return flown


def test_a_failed_flight_is_flown_again_only_after_a_timesync_reset(tmp_path: Path) -> None:
    reset, steady = _flight([0, 4, 4, 0, 0]), _flight([0, 4, 4, 4, 4])
    assert _run([steady], [False], tmp_path) == ["flight1"]
    assert _run([reset, steady], [True, False], tmp_path) == ["flight1", "flight2"]
    assert _run([reset], [False], tmp_path) == ["flight1"]  # a reset alone is not a failure
    # a failure with no reset is hilnav's to answer for: no second flight, and the clock is in the message
    with pytest.raises(AssertionError, match=r"(?s)flight 1: PX4 z off the truth.*2.0 % slower.*resets from 0 s"):
        _run([steady, steady], [True, False], tmp_path)
    # a second in which PX4's clock fell behind by more than SLIP_FAULT_PCT is PX4's too
    stalled = _flight([0, 4, 4, 4, 4], stall=True)
    assert px4sih.clock_slip(stalled["timesync_status"])[1] > px4sih.SLIP_FAULT_PCT  # type: ignore[index]
    assert _run([stalled, steady], [True, False], tmp_path) == ["flight1", "flight2"]
    # the last flight is judged whatever its clock did
    with pytest.raises(AssertionError, match=r"(?s)flight 3: PX4 z off the truth.*\(0\.3, 4\.0\)"):
        _run([reset, stalled, reset, steady], [True, True, True, False], tmp_path)


def test_the_cpu_wait_is_a_share_of_the_span_or_none_where_the_host_does_not_say() -> None:
    from .conftest import cpu_wait_mark, cpu_wait_pct, cpu_wait_s

    assert cpu_wait_pct((0.0, None)) is None
    if cpu_wait_s() is None:
        pytest.skip("this kernel gives no /proc/pressure/cpu")
    pct = cpu_wait_pct(cpu_wait_mark())
    assert pct is not None and pct >= 0.0
