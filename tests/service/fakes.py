"""Fakes and helpers shared by the service's test modules."""

from __future__ import annotations

from hilnav import config as hconfig
from hilnav.service.board import Board
from hilnav.service.builder import Parts, build_fusion, health_monitor
from hilnav.service.fusion import EstimatorSlot
from hilnav.service.health import Watchdog
from hilnav.service.report import Report
from hilnav.service.runtime import VirtualRuntime
from sim.clock import VirtualClock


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
    """The report over ``parts`` (on a board that opened nothing, unless they name a platform)."""
    cfg = hconfig.from_dict({}, "test")
    if parts.platform is None:
        parts.platform = Board(cfg)  # its constructor does no I/O
    clock = VirtualClock()
    health = health_monitor(cfg, parts)
    watchdog = Watchdog(None, clock.now, parts.progress)
    rt = VirtualRuntime(clock, cfg.service.i2c_period_s)
    fusion = build_fusion(parts, cfg, EstimatorSlot(cfg.nav), rt, health, watchdog)
    return Report(cfg, fusion, parts, health, watchdog, rt)
