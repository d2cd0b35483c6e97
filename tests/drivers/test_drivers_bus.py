"""drivers.bus: opening /dev/i2c-N, with errors that say what to do (the absent bus is the real smbus2's)."""

from __future__ import annotations

import os
from typing import Any

import pytest
import smbus2

from drivers.bus import bus_path, open_bus


def test_an_absent_bus_names_the_device_and_how_to_enable_it() -> None:
    n = 250
    assert not os.path.exists(bus_path(n))
    with pytest.raises(OSError, match=r"/dev/i2c-250 does not exist: enable I2C .*ls /dev/i2c-\*"):
        open_bus(n)  # smbus2 itself raises FileNotFoundError here


def test_a_forbidden_bus_says_which_group_to_join(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(number: int) -> Any:
        raise PermissionError(13, "Permission denied", bus_path(number))

    monkeypatch.setattr(smbus2, "SMBus", forbidden)
    with pytest.raises(OSError, match=rf"/dev/i2c-1: permission denied for uid {os.getuid()}: .*i2c group"):
        open_bus(1)


def test_an_opened_bus_carries_its_path(monkeypatch: pytest.MonkeyPatch) -> None:
    class Opened:
        def __init__(self, number: int) -> None:
            self.number = number

    monkeypatch.setattr(smbus2, "SMBus", Opened)
    bus = open_bus(3)
    assert isinstance(bus, Opened) and bus.number == 3 and bus.bus_name == "/dev/i2c-3"  # type: ignore[attr-defined]
