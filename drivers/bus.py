"""Opening a Linux I2C bus (/dev/i2c-N) with smbus2, with an error a user can act on."""

from __future__ import annotations

import os

import smbus2


def open_bus(number: int) -> smbus2.SMBus:
    """``smbus2.SMBus(number)``; an absent or forbidden /dev/i2c-N raises OSError naming the fix."""
    path = f"/dev/i2c-{number}"
    try:
        return smbus2.SMBus(number)
    except FileNotFoundError:
        raise OSError(f"{path} does not exist: enable I2C (raspi-config → Interface Options → I2C, or "
                      f"dtparam=i2c_arm=on in config.txt) and check the bus number (ls /dev/i2c-*)") from None
    except PermissionError:
        raise OSError(f"{path}: permission denied for uid {os.getuid()}: add the user to the i2c group "
                      "(sudo usermod -aG i2c $USER) or run the systemd unit, which does") from None
