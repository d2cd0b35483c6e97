"""The service on a virtual clock (Service.open_virtual): deterministic, faster than real time, in-process."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from hilnav import config as hconfig
from hilnav.daemon import Service
from hilnav.service.publish_gate import GateState
from hilnav.telemetry.health import MAV_STATE_CRITICAL
from sim.clock import VirtualClock
from sim.faults import I2cFaults


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def build_cfg(overrides: dict[str, Any] | None = None, port: int | None = None) -> hconfig.HilnavConfig:
    """Defaults plus ``overrides`` (nested tables, as in the TOML); MAVLink to a port nobody uses."""
    data: dict[str, Any] = {"mavlink": {"outputs": [f"udpout:127.0.0.1:{port or free_udp_port()}"]}}
    for table, values in (overrides or {}).items():
        data.setdefault(table, {})
        _merge(data[table], values)
    return hconfig.from_dict(data, "test")


def _merge(into: dict[str, Any], values: dict[str, Any]) -> None:
    for k, v in values.items():
        if isinstance(v, dict):
            _merge(into.setdefault(k, {}), v)
        else:
            into[k] = v


@contextmanager
def virtual_service(overrides: dict[str, Any] | None = None, *, mpu_bus: I2cFaults | None = None,
                    baro_bus: I2cFaults | None = None, port: int | None = None) -> Iterator[Service]:
    per_device = {k: v for k, v in (("mpu", mpu_bus), ("baro", baro_bus)) if v is not None}
    svc = Service(build_cfg(overrides, port), sim=True, device_i2c_faults=per_device)
    svc.open_virtual(VirtualClock())
    try:
        yield svc
    finally:
        svc.close_virtual()


class RecordingNotifier:
    """sd_notify stand-in: a watchdog every 0.2 s of service time; each pet recorded with what was reported."""

    watchdog_interval_s = 0.2

    def __init__(self) -> None:
        self.svc: Service | None = None
        self.pets: list[tuple[float, GateState, int, bool]] = []

    def notify(self, *fields: str) -> None:
        if "WATCHDOG=1" in fields and self.svc is not None:
            f = self.svc.fusion
            h = f.last_health
            self.pets.append((self.svc.clock.now(), f.gate.state, h.system_status if h else -1, f._published))

    def close(self) -> None:
        pass


@contextmanager
def recorded_service(t0_s: float = 0.0) -> Iterator[tuple[Service, RecordingNotifier]]:
    """The simulated service on a virtual clock from ``t0_s`` into its profile, its watchdog recorded."""
    notifier = RecordingNotifier()
    svc = Service(build_cfg(), sim=True, notifier=notifier)
    notifier.svc = svc
    svc.open_virtual(VirtualClock(t0_s))
    try:
        yield svc, notifier
    finally:
        svc.close_virtual()


def honest_pet(pet: tuple[float, GateState, int, bool]) -> bool:
    """A pet is honest when a solution went out, or HEARTBEAT said CRITICAL, or the service was aligning."""
    _, state, status, published = pet
    return published or status == MAV_STATE_CRITICAL or state is GateState.ALIGNING


def alt_error_m(svc: Service) -> float:
    """The current solution's altitude error against the simulator's truth."""
    sol = svc.estimator.solution()
    return float(sol.alt_m - svc.sim_world.altitude_m(sol.t_s))
