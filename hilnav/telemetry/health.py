"""Sensor and navigation health as the daemon reports it, and what MAVLink makes of it.

The daemon fills a :class:`Health` each second and on every change; the component turns it into the
HEARTBEAT ``system_status`` and the SYS_STATUS sensor bitmaps (reference/mavlink.md §1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hilnav.telemetry.mav import mavlink

# MAV_STATE values used (common.xml)
MAV_STATE_BOOT = mavlink.MAV_STATE_BOOT
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL = mavlink.MAV_STATE_CRITICAL

# MAV_SYS_STATUS_SENSOR bits per sensor: the MPU-6050 is gyro + accelerometer, the MS5611 absolute pressure
SENSOR_BITS_IMU = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_BITS_BARO = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSOR_BITS_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
# the estimator itself is reported as the AHRS subsystem: present and enabled always, healthy when navigating
SENSOR_BITS_NAV = mavlink.MAV_SYS_STATUS_AHRS


@dataclass(frozen=True)
class SensorHealth:
    """One sensor: fitted (present), in use (enabled), delivering fresh plausible data (healthy)."""

    present: bool = False
    enabled: bool = False
    healthy: bool = False
    error_count: int = 0

    @property
    def lost(self) -> bool:
        """An enabled sensor that is gone or unhealthy."""
        return self.enabled and not (self.present and self.healthy)


@dataclass(frozen=True)
class Health:
    """Everything the component says about the system's state. The default is a system still booting."""

    imu: SensorHealth = field(default_factory=SensorHealth)
    baro: SensorHealth = field(default_factory=SensorHealth)
    gps: SensorHealth = field(default_factory=SensorHealth)
    navigating: bool = False
    booting: bool = True
    # why the navigation solution is withheld; empty when it is fine
    nav_lost_reason: str = ""

    @property
    def system_status(self) -> int:
        """MAV_STATE: BOOT while booting, CRITICAL when a sensor is lost or the solution withheld, else ACTIVE."""
        if self.booting:
            return MAV_STATE_BOOT
        if self.imu.lost or self.baro.lost or self.gps.lost or not self.navigating or self.nav_lost_reason:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE

    def sensor_bitmaps(self) -> tuple[int, int, int]:
        """(present, enabled, health) bitmaps of SYS_STATUS. A ground station reads the system as healthy
        when ``enabled & health == enabled`` (QGC, mavlink.md §1)."""
        present = enabled = healthy = 0
        for sensor, bits in ((self.imu, SENSOR_BITS_IMU), (self.baro, SENSOR_BITS_BARO), (self.gps, SENSOR_BITS_GPS)):
            if sensor.present:
                present |= bits
            if sensor.enabled:
                enabled |= bits
            if sensor.present and sensor.healthy:
                healthy |= bits
        present |= SENSOR_BITS_NAV
        enabled |= SENSOR_BITS_NAV
        if self.navigating and not self.nav_lost_reason:
            healthy |= SENSOR_BITS_NAV
        return present, enabled, healthy
