"""Fakes and helpers shared by the service's test modules."""

from __future__ import annotations

from hilnav import config as hconfig
from hilnav.service.builder import Parts, build_core
from hilnav.service.report import Report


class FakeSource:
    name = "fake"
    sensors = ("imu",)

    def __init__(self) -> None:
        self.closed = False

    def counters(self) -> dict[str, dict[str, int]]:
        return {"i2c": {"i2c_loops": 7}, "mpu6050": {"samples": 3}}

    def error_count(self, sensor: str) -> int:
        return 2 if sensor == "imu" else 0

    def close(self) -> None:
        self.closed = True


def report_of(parts: Parts) -> Report:
    cfg = hconfig.from_dict({}, "test")
    health, watchdog, fusion = build_core(cfg, parts, None, lambda fn: None)
    return Report(cfg, fusion, parts, health, watchdog, None)
