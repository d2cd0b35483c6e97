"""Sample gating and the time base (hilnav.nav.gating): the sensors' ranges, the IMU clock's window, the
aiding's order and measured rates with the timeouts that follow them, and the clock-reset detection."""

import math

from hilnav.nav.gating import (
    BARO_INTERVAL_MAX_S,
    CLOCK_RUN,
    GPS_TIMEOUT_MAX_S,
    MAX_LAG_S,
    MAX_LEAD_S,
    AidingClock,
    ClockWatch,
    Period,
    baro_ok,
    gps_fix_ok,
    on_imu_clock,
)
from hilnav.samples import GpsFix


def _fix(t: float, **kw: float) -> GpsFix:
    base = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_msl_m": 100.0, "vn_mps": 0.0, "ve_mps": 0.0, "vz_down_mps": 0.0}
    base.update(kw)
    return GpsFix(t, 3, base["lat_deg"], base["lon_deg"], base["alt_msl_m"], base["vn_mps"], base["ve_mps"],
                  base["vz_down_mps"])


def test_aiding_times_must_be_on_the_imu_clock():
    assert on_imu_clock(5.0, None)  # before the first IMU sample: any finite time
    assert not on_imu_clock(math.nan, None) and not on_imu_clock(math.inf, 1.0)
    assert on_imu_clock(10.0 + MAX_LEAD_S, 10.0) and not on_imu_clock(10.0 + MAX_LEAD_S + 0.01, 10.0)
    assert on_imu_clock(10.0 - MAX_LAG_S, 10.0) and not on_imu_clock(10.0 - MAX_LAG_S - 0.01, 10.0)


def test_values_outside_what_the_sensors_report_are_refused():
    assert baro_ok(120.0, 1.0, 1.0) and not baro_ok(40000.0, 1.0, 1.0) and not baro_ok(math.nan, 1.0, 1.0)
    assert gps_fix_ok(_fix(1.0), 1.0)
    assert gps_fix_ok(_fix(1.0, lat_deg=math.nan, vn_mps=math.nan), 1.0)  # not given: allowed
    assert not gps_fix_ok(_fix(1.0, lat_deg=91.0), 1.0)
    assert not gps_fix_ok(_fix(1.0, vz_down_mps=600.0), 1.0)
    assert not gps_fix_ok(_fix(1.0, alt_msl_m=math.inf), 1.0)
    assert not gps_fix_ok(_fix(9.0), 1.0)  # ahead of the IMU


def test_period_is_the_median_of_the_last_intervals_without_dropouts():
    p = Period(max_s=1.0)
    d, changed = p.add(0.0)
    assert math.isnan(d) and not changed
    for k in range(1, 12):
        p.add(k * 0.1)
    assert abs(p.period_s - 0.1) < 1e-12
    p.add(5.0)  # a dropout: not an interval of the rate
    assert abs(p.period_s - 0.1) < 1e-12


def test_aiding_clock_orders_samples_and_follows_the_measured_rates():
    c = AidingClock(gps_timeout_s=0.3, max_baro_interval_s=0.2)
    assert c.take_gps(0.0)  # the first fix follows an "outage"
    assert c.take_gps(1.0)  # 1 s is beyond the configured 0.3 s: until the rate is measured, an outage
    for k in range(2, 12):
        assert not c.take_gps(k * 1.0)  # a 1 Hz receiver: its fixes are 1 s apart
    assert c.gps_timeout_s == 2.5  # 2.5 measured periods, above the configured floor
    assert c.gps_valid_until == 11.0 + 2.5
    assert not c.gps_in_order(11.0) and c.gps_in_order(11.5)
    for k in range(12):
        c.take_baro(k * 1.0)
    assert c.baro_cap_s == BARO_INTERVAL_MAX_S  # capped
    c.set_floors(gps_timeout_s=10.0, max_baro_interval_s=0.2)
    assert c.gps_timeout_s == 10.0  # the floor wins over 2.5 periods (capped at GPS_TIMEOUT_MAX_S otherwise)
    assert GPS_TIMEOUT_MAX_S < 10.0
    c.void()
    assert c.t_gps is None and c.t_baro is None and c.gps_valid_until == -math.inf
    assert c.gps_in_order(0.0)
    assert c.take_baro(0.0) is not None and c.take_baro(0.0) is None  # a duplicate: refused


def test_clock_watch_needs_a_consecutive_run_at_imu_rate():
    w = ClockWatch()
    n = 100
    for k in range(CLOCK_RUN - 1):
        assert not w.refused(k * 0.01, n + k, 0.1)
    assert w.refused((CLOCK_RUN - 1) * 0.01, n + CLOCK_RUN - 1, 0.1)
    w = ClockWatch()
    for k in range(CLOCK_RUN * 2):  # a sample accepted in between (n jumps by 2) breaks every run
        assert not w.refused(k * 0.01, 2 * k, 0.1)
    w = ClockWatch()
    for k in range(CLOCK_RUN * 2):  # samples that jump by more than max_gap_s among themselves: no time base
        assert not w.refused(k * 1.0, k, 0.1)
