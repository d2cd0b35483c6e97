"""Opening a Linux I2C bus (/dev/i2c-N) with smbus2, with an error a user can act on."""

from __future__ import annotations

import os

import smbus2


def bus_path(number: int) -> str:
    return f"/dev/i2c-{number}"


def open_bus(number: int) -> smbus2.SMBus:
    """``smbus2.SMBus(number)``; an absent or forbidden /dev/i2c-N raises OSError naming the fix.

    The bus carries its path as ``bus_name``, which the drivers use in their messages.
    """
    path = bus_path(number)
    try:
        bus = smbus2.SMBus(number)
    except FileNotFoundError:
        raise OSError(f"{path} does not exist: enable I2C (raspi-config → Interface Options → I2C, or "
                      f"dtparam=i2c_arm=on in config.txt) and check the bus number (ls /dev/i2c-*)") from None
    except PermissionError:
        raise OSError(f"{path}: permission denied for uid {os.getuid()}: add the user to the i2c group "
                      "(sudo usermod -aG i2c $USER) or run the systemd unit, which does") from None
    bus.bus_name = path  # type: ignore[attr-defined]
    return bus


__all__ = ["bus_path", "open_bus"]
