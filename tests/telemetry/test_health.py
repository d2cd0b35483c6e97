"""hilnav.telemetry.health: MAV_STATE and the SYS_STATUS sensor bitmaps a ground station reads."""

from __future__ import annotations

from hilnav.telemetry.health import (
    MAV_STATE_ACTIVE,
    MAV_STATE_BOOT,
    MAV_STATE_CRITICAL,
    SENSOR_BITS_BARO,
    SENSOR_BITS_GPS,
    SENSOR_BITS_IMU,
    SENSOR_BITS_NAV,
    Health,
    SensorHealth,
)

OK = SensorHealth(present=True, enabled=True, healthy=True)
ALL_OK = Health(imu=OK, baro=OK, gps=OK, navigating=True, booting=False)


def test_the_default_is_a_booting_system() -> None:
    assert Health().system_status == MAV_STATE_BOOT
    assert ALL_OK.system_status == MAV_STATE_ACTIVE


def test_a_lost_sensor_or_a_withheld_solution_is_critical() -> None:
    gone = SensorHealth(present=False, enabled=True, healthy=False)
    assert gone.lost and not SensorHealth().lost  # a sensor not in use is never lost
    assert Health(imu=OK, baro=gone, gps=OK, navigating=True, booting=False).system_status == MAV_STATE_CRITICAL
    assert Health(imu=OK, baro=OK, gps=OK, navigating=False, booting=False).system_status == MAV_STATE_CRITICAL
    withheld = Health(imu=OK, baro=OK, gps=OK, navigating=True, booting=False, nav_lost_reason="IMU lost")
    assert withheld.system_status == MAV_STATE_CRITICAL


def test_the_bitmaps_read_healthy_exactly_when_every_enabled_bit_is() -> None:
    present, enabled, healthy = ALL_OK.sensor_bitmaps()
    every = SENSOR_BITS_IMU | SENSOR_BITS_BARO | SENSOR_BITS_GPS | SENSOR_BITS_NAV
    assert present == enabled == healthy == every  # what QGC shows as healthy: enabled & health == enabled
    sick_gps = SensorHealth(present=True, enabled=True, healthy=False)
    _, enabled, healthy = Health(imu=OK, baro=OK, gps=sick_gps, navigating=True, booting=False).sensor_bitmaps()
    assert enabled & ~healthy == SENSOR_BITS_GPS
    no_gps = Health(imu=OK, baro=OK, gps=SensorHealth(), navigating=True, booting=False)
    present, enabled, healthy = no_gps.sensor_bitmaps()
    assert not present & SENSOR_BITS_GPS and enabled & healthy == enabled
    _, enabled, healthy = Health(imu=OK, baro=OK, gps=OK, navigating=False, booting=False).sensor_bitmaps()
    assert enabled & ~healthy == SENSOR_BITS_NAV  # the estimate itself: healthy only while navigating
