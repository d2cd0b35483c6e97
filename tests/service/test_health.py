"""The health timeouts: the GPS timeout from the devices rate, not the simulator."""

from __future__ import annotations

import pytest

from hilnav.config import DevicesConfig, ServiceConfig
from hilnav.service.health import HealthTimeouts


def test_gps_timeout_from_the_devices_rate_not_the_simulator() -> None:
    svc = ServiceConfig(sensor_timeout_s=0.5)
    mtk5 = DevicesConfig(gps_mtk_setup=True, gps_rate_hz=5.0)
    assert HealthTimeouts.from_config(svc, mtk5).gps_s == pytest.approx(3.0 / 5.0)
    # rate left alone: the source's promise (NMEA default 1 Hz on a board, 10 Hz simulated)
    assert HealthTimeouts.from_config(svc, DevicesConfig()).gps_s == pytest.approx(3.0)
    assert HealthTimeouts.from_config(svc, DevicesConfig(), source_gps_rate_hz=10.0).gps_s == pytest.approx(0.5)
    t = HealthTimeouts.from_config(svc, mtk5, speed=20.0)  # host jitter, multiplied by the speed
    assert t.imu_s == pytest.approx(0.5 + 0.05 * 20.0) and t.gps_s == t.imu_s
    with pytest.raises(ValueError, match="rate"):
        HealthTimeouts.from_config(svc, DevicesConfig(), source_gps_rate_hz=0.0)
