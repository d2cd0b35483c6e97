"""Test doubles for the driver tests that do not need a full simulator.

``ScriptedBus`` answers a driver's transfers from scripts and records them, so a test can check the
exact command sequence and its timing on a virtual clock; the register-level behaviour of the chips
is tested against ``sim/`` in test_against_sim.py.
"""

from __future__ import annotations

import errno
from collections import deque
from collections.abc import Callable
from typing import Any


class ManualClock:
    """A clock for the drivers' ``clock``/``sleep`` parameters: sleep advances it."""

    def __init__(self, t0: float = 100.0) -> None:
        self.t_s = t0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t_s

    def sleep(self, dt: float) -> None:
        assert dt >= 0.0
        self.sleeps.append(dt)
        self.t_s += dt


class ScriptedMS5611Bus:
    """An MS5611 command interface: PROM words, ADC results from a queue, commands logged with times."""

    def __init__(self, clock: ManualClock, prom: list[int], adc: list[int] | None = None) -> None:
        self.clock = clock
        self.prom = prom
        self.adc: deque[int] = deque(adc or [])
        self.log: list[tuple[float, str, int]] = []
        self.fail_next: list[int] = []  # errno values to raise on the next transfers

    def _maybe_fail(self) -> None:
        if self.fail_next:
            code = self.fail_next.pop(0)
            raise OSError(code, "scripted failure")

    def write_byte(self, i2c_addr: int, value: int, force: Any = None) -> None:
        self._maybe_fail()
        self.log.append((self.clock.now(), "cmd", value))

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force: Any = None) -> list[int]:
        self._maybe_fail()
        self.log.append((self.clock.now(), "read", register))
        if 0xA0 <= register <= 0xAE:
            w = self.prom[(register - 0xA0) // 2]
            return [w >> 8, w & 0xFF]
        assert register == 0x00 and length == 3
        v = self.adc.popleft() if self.adc else 0
        return [(v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF]

    def read_byte_data(self, i2c_addr: int, register: int, force: Any = None) -> int:
        raise AssertionError("MS5611 has no registers")

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: Any = None) -> None:
        raise AssertionError("MS5611 has no registers")

    def i2c_rdwr(self, *msgs: Any) -> None:
        raise AssertionError("MS5611 needs no I2C_RDWR")


class AbsentBus:
    """Every transfer NACKs (nothing at the address), or fails with ``code``."""

    def __init__(self, code: int = errno.EREMOTEIO) -> None:
        self.code = code
        self.calls = 0

    def _fail(self, *a: Any, **k: Any) -> Any:
        self.calls += 1
        raise OSError(self.code, "scripted")

    read_byte_data: Callable[..., Any] = _fail
    write_byte_data: Callable[..., Any] = _fail
    write_byte: Callable[..., Any] = _fail
    read_i2c_block_data: Callable[..., Any] = _fail
    i2c_rdwr: Callable[..., Any] = _fail


#: the datasheet's example coefficients with factory word 0 and CRC word 7 (reference/drivers.md §2)
DS_PROM = [0x0000, 0x9CBF, 0x903C, 0x5B15, 0x5AF2, 0x82B8, 0x6E98, 0x0103]
