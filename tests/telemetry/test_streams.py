"""hilnav.telemetry.streams: the output grid, the auto rates by identity and profile, and the schedule:
clock-paced streams on the clock, position streams on the solutions' own time, home and its reset counter."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hilnav.samples import BaroSample
from hilnav.telemetry.config import PROFILE_NAV_HZ, MavlinkConfig, StreamRates
from hilnav.telemetry.streams import (
    BENCH_HUD_HZ,
    StreamSchedule,
    default_rates_hz,
    next_output_instant_s,
)
from tests.telemetry.conftest import solution


def test_the_next_output_instant_is_the_next_grid_point() -> None:
    assert next_output_instant_s(0.0, 0.05) == pytest.approx(0.05)
    assert next_output_instant_s(1.23, 0.05) == pytest.approx(1.25)
    assert next_output_instant_s(1.25, 0.05) == pytest.approx(1.30)  # strictly after


def test_auto_rates_follow_the_identity_and_the_profile() -> None:
    gcs = default_rates_hz(MavlinkConfig())
    assert gcs["odometry"] == gcs["global_position_int"] == gcs["vision_position_estimate"] == 0.0
    assert gcs["altitude"] == 20.0 and gcs["heartbeat"] == 1.0
    bench = default_rates_hz(MavlinkConfig(identity="bench"))
    assert bench["global_position_int"] == bench["vfr_hud"] == BENCH_HUD_HZ
    px4 = default_rates_hz(MavlinkConfig(profile="px4"))
    assert px4["odometry"] == PROFILE_NAV_HZ and px4["vision_position_estimate"] == 0.0
    vpe = default_rates_hz(MavlinkConfig(profile="ardupilot", ardupilot_message="vision_position_estimate"))
    assert vpe["vision_position_estimate"] == PROFILE_NAV_HZ and vpe["odometry"] == 0.0
    set_by_hand = default_rates_hz(MavlinkConfig(profile="px4", rates=StreamRates(odometry=50.0)))
    assert set_by_hand["odometry"] == 50.0


def schedule(**kw: Any) -> tuple[StreamSchedule, list[int]]:
    rezeros: list[int] = []
    counters = {"bad_crc": 0, "malformed": 0}
    return StreamSchedule(MavlinkConfig(**kw), counters, 7, rezeros.append), rezeros


def names(out: list[tuple[str, list[Any]]]) -> list[str]:
    return [n for n, _ in out]


def test_clock_paced_streams_go_out_at_their_rate() -> None:
    s, _ = schedule()
    beats = [t for t in (k * 0.1 for k in range(31)) if "heartbeat" in names(s.due(t, s.build))]
    assert beats == pytest.approx([0.0, 1.0, 2.0, 3.0])
    assert s.next_due_s(3.05) == pytest.approx(3.5)  # estimator_status at 2 Hz comes first


def test_position_streams_follow_the_solutions_time_not_the_clock() -> None:
    s, _ = schedule()
    sent = []
    for k in range(40):  # solutions 10 ms apart of sample time, all handed over at one tick of the clock
        s.publish(solution(t_s=10.003 + 0.01 * k))  # 3 ms off the 50 ms grid: no tie at a grid point
        if "altitude" in names(s.due(5.0, s.build)):
            sent.append(round(0.01 * k, 2))
    assert sent == [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35]  # 20 Hz of sample time


def test_a_solution_is_sent_once() -> None:
    s, _ = schedule()
    s.publish(solution(t_s=10.0))
    assert "altitude" in names(s.due(0.0, s.build))
    assert "altitude" not in names(s.due(1.0, s.build))  # nothing new: nothing sent, whatever the clock says


def test_home_is_the_first_navigating_solution_and_each_new_one_counts() -> None:
    s, rezeros = schedule()
    s.publish(solution(t_s=10.0, alt_m=512.0))
    s.publish(solution(t_s=10.1, alt_m=513.0))
    assert s.home_alt_m == 512.0 and rezeros == [8] and s.reset_counter == 8
    s.rezero()
    s.publish(solution(t_s=10.2, alt_m=530.0))
    assert s.home_alt_m == 530.0 and rezeros == [8, 9]


def test_raw_samples_and_rates_are_checked() -> None:
    s, _ = schedule(rates=StreamRates(scaled_pressure=5.0))
    s.publish_raw(BaroSample(t_s=1.0, pressure_pa=95000.0, temp_c=20.0, alt_m=540.0))
    assert "scaled_pressure" in names(s.due(1.0, s.build))
    with pytest.raises(TypeError, match="publish_raw takes ImuSample, BaroSample or GpsFix, not str"):
        s.publish_raw("nope")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="no stream 'fast'"):
        s.set_rate_hz("fast", 1.0)
    s.set_rate_hz("altitude", 50.0)
    assert s.output_period_s() == pytest.approx(1.0 / 100.0)  # 20 Hz LOCAL_POSITION_NED and 50 Hz: 100 Hz grid
    assert math.isinf(s.next_stale_s())  # the gcs profile sends no ODOMETRY to go stale
