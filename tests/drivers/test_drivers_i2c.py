"""drivers.i2c: I2CDevice's bounded retries, counted errors, NACK as DeviceNotFound, the SMBus/I2C_RDWR
split of block reads and their limits; a bus that fails as i2c-dev does (OSError errno 121 and 5)."""

from __future__ import annotations

import ctypes
import errno
from typing import Any

import pytest

from drivers.i2c import (
    I2C_RDWR_MAX_LEN,
    SMBUS_BLOCK_MAX,
    BusDevice,
    DeviceError,
    DeviceNotFound,
    I2CDevice,
    be_u16,
    bus_display_name,
    is_nack,
)


class FlakyBus:
    """Registers 0..255 (value = register), failing the next transfers with the errnos queued in ``fail``."""

    def __init__(self, *fail: int) -> None:
        self.fail = list(fail)
        self.calls: list[str] = []
        self.regs = bytearray(range(256))

    def _maybe_fail(self, what: str) -> None:
        self.calls.append(what)
        if self.fail:
            code = self.fail.pop(0)
            raise OSError(code, errno.errorcode[code])

    def read_byte_data(self, i2c_addr: int, register: int, force: Any = None) -> int:
        self._maybe_fail("read_byte")
        return self.regs[register]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: Any = None) -> None:
        self._maybe_fail("write_byte_data")
        self.regs[register] = value

    def write_byte(self, i2c_addr: int, value: int, force: Any = None) -> None:
        self._maybe_fail("write_byte")

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force: Any = None) -> list[int]:
        self._maybe_fail("block")
        assert length <= SMBUS_BLOCK_MAX  # smbus2 refuses more
        return list(self.regs[register : register + length])

    def i2c_rdwr(self, *msgs: Any) -> None:
        self._maybe_fail("rdwr")
        wr, rd = msgs
        start = next(iter(wr))
        ctypes.memmove(rd.buf, bytes(self.regs[start : start + rd.len]), rd.len)  # as i2c-dev's copy_to_user


def test_a_transient_error_is_retried_and_counted() -> None:
    bus = FlakyBus(errno.EIO, errno.EIO)
    dev = I2CDevice(bus, 0x68, "MPU-6050", "/dev/i2c-1", retries=3)
    assert dev.read_u8(0x75) == 0x75
    assert dev.bus_errors == 2 and bus.calls == ["read_byte"] * 3


def test_errors_past_the_retries_name_the_device_bus_and_address() -> None:
    dev = I2CDevice(FlakyBus(*[errno.EIO] * 4), 0x77, "MS5611", "/dev/i2c-1", retries=3)
    with pytest.raises(DeviceError, match=r"MS5611 at 0x77 on /dev/i2c-1: bus error during write of "
                                          r"register 0x1e after 4 attempt\(s\)") as info:
        dev.write_u8(0x1E, 0x1FF)
    assert not isinstance(info.value, DeviceNotFound) and dev.bus_errors == 4
    assert (info.value.device, info.value.address) == ("MS5611", 0x77)


def test_a_nack_is_device_not_found() -> None:
    dev = I2CDevice(FlakyBus(*[errno.EREMOTEIO] * 2), 0x68, "MPU-6050", retries=1)
    with pytest.raises(DeviceNotFound, match=r"MPU-6050 at 0x68 on I2C bus: not found \(I2C NACK\)"):
        dev.read_u8(0x75)
    assert is_nack(OSError(errno.ENXIO, "")) and not is_nack(OSError(errno.EIO, ""))


def test_a_command_without_retry_fails_at_once() -> None:
    bus = FlakyBus(errno.EIO)
    dev = I2CDevice(bus, 0x77, "MS5611", retries=3)
    with pytest.raises(DeviceError):
        dev.command(0x1E, retry=False)  # a reset is not repeated: the chip may have taken it
    assert bus.calls == ["write_byte"] and dev.bus_errors == 1


def test_block_reads_take_smbus_up_to_32_bytes_and_i2c_rdwr_above() -> None:
    bus = FlakyBus()
    dev = I2CDevice(bus, 0x68, "MPU-6050")
    assert dev.read_block(0x10, SMBUS_BLOCK_MAX) == bytes(range(0x10, 0x30))
    assert dev.read_block(0x10, 100) == bytes(range(0x10, 0x74))
    assert bus.calls == ["block", "rdwr"]
    assert dev.command_read(0xA2, 2) == bytes([0xA2, 0xA3])
    bus.fail = [errno.EIO]
    assert dev.read_block(0x00, 64) == bytes(range(64))  # a burst is retried whole
    assert bus.calls[-2:] == ["rdwr", "rdwr"]


def test_bad_arguments_are_refused_by_name() -> None:
    bus = FlakyBus()
    with pytest.raises(ValueError, match="MPU-6050: I2C address 0x78 is outside"):
        I2CDevice(bus, 0x78, "MPU-6050")
    with pytest.raises(ValueError, match="retries must be >= 0"):
        I2CDevice(bus, 0x68, "MPU-6050", retries=-1)
    dev = I2CDevice(bus, 0x68, "MPU-6050")
    with pytest.raises(ValueError, match="block length must be positive"):
        dev.read_block(0x00, 0)
    with pytest.raises(ValueError, match=f"exceeds the i2c-dev limit {I2C_RDWR_MAX_LEN}"):
        dev.read_block(0x00, I2C_RDWR_MAX_LEN + 1)
    assert bus.calls == []


def test_the_bus_name_and_rebind() -> None:
    bus = FlakyBus()
    bus.bus_name = "/dev/i2c-7"  # type: ignore[attr-defined]
    assert bus_display_name(bus, None) == "/dev/i2c-7" and bus_display_name(bus, "sim") == "sim"
    assert bus_display_name(object(), None) == "I2C bus"

    class Chip(BusDevice):
        def __init__(self, b: Any) -> None:
            self.dev = I2CDevice(b, 0x69, "chip", retries=0)

    chip = Chip(FlakyBus(errno.EIO))
    with pytest.raises(DeviceError):
        chip.dev.read_u8(0)
    new = FlakyBus()
    chip.rebind(new)  # a reopened bus: the counters stay, nothing is sent
    assert chip.bus_errors == 1 and chip.address == 0x69 and new.calls == []
    assert chip.dev.read_u8(5) == 5 and new.calls == ["read_byte"]


def test_be_u16() -> None:
    assert be_u16(b"\x12\x34\x56", 1) == 0x3456 and be_u16([0xFF, 0xFE]) == 0xFFFE
