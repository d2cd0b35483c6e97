"""The I2C seam: what a driver needs of a bus, the errors it raises, and one retrying transfer helper.

A driver talks to its chip only through :class:`I2CDevice` (the ArduPilot ``AP_HAL::Device`` idea):
the device knows its bus, address and a human name for both, retries a transient ``OSError`` a
bounded number of times, counts every failed attempt in ``bus_errors`` and finally raises a
:class:`DeviceError` whose message names the bus and the address, so the daemon can catch one class
and the user can read where the fault is.

Any object with the smbus2 ``SMBus`` methods of :class:`SMBusLike` is a bus: ``smbus2.SMBus(1)`` on
a board, the simulator's bus in tests. The driver cannot tell them apart.
"""

from __future__ import annotations

import errno
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

from smbus2 import i2c_msg

#: smbus2's ``read_i2c_block_data`` refuses more than this (SMBus I2C_SMBUS_BLOCK_MAX)
SMBUS_BLOCK_MAX = 32
#: i2c-dev I2C_RDWR refuses a message longer than this (drivers/i2c/i2c-dev.c)
I2C_RDWR_MAX_LEN = 8192

T = TypeVar("T")


class SMBusLike(Protocol):
    """The subset of ``smbus2.SMBus`` that the drivers use."""

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int: ...

    def write_byte_data(
        self, i2c_addr: int, register: int, value: int, force: bool | None = None
    ) -> None: ...

    def write_byte(self, i2c_addr: int, value: int, force: bool | None = None) -> None: ...

    def read_i2c_block_data(
        self, i2c_addr: int, register: int, length: int, force: bool | None = None
    ) -> list[int]: ...

    def i2c_rdwr(self, *i2c_msgs: Any) -> None: ...


class DeviceError(RuntimeError):
    """A device on a bus that cannot be used (absent, wrong chip, failing transfers, bad PROM).

    The message names the device, bus and address and says what to check. ``device`` is the
    human name (e.g. ``"MPU-6050"``), ``address`` the 7-bit address.
    """

    def __init__(self, device: str, bus_name: str, address: int, problem: str) -> None:
        self.device = device
        self.bus_name = bus_name
        self.address = address
        self.problem = problem
        super().__init__(f"{device} at 0x{address:02x} on {bus_name}: {problem}")


class DeviceNotFound(DeviceError):
    """Nothing acknowledges the address (I2C NACK, errno EREMOTEIO)."""


def bus_display_name(bus: object, bus_name: str | None) -> str:
    """The name to print for a bus: the caller's, else the bus object's ``bus_name``, else ``I2C bus``."""
    if bus_name:
        return bus_name
    attr = getattr(bus, "bus_name", None)
    return attr if isinstance(attr, str) and attr else "I2C bus"


def is_nack(exc: OSError) -> bool:
    """True for the i2c-dev error of an unacknowledged address (EREMOTEIO=121; some adapters ENXIO)."""
    return exc.errno in (errno.EREMOTEIO, errno.ENXIO)


class I2CDevice:
    """One chip on one bus: register/command transfers with bounded retries and counted errors."""

    def __init__(
        self,
        bus: SMBusLike,
        address: int,
        device: str,
        bus_name: str | None = None,
        retries: int = 3,
    ) -> None:
        if not 0x03 <= address <= 0x77:
            raise ValueError(f"{device}: I2C address 0x{address:02x} is outside the 7-bit range 0x03..0x77")
        if retries < 0:
            raise ValueError(f"{device}: retries must be >= 0, got {retries}")
        self.bus = bus
        self.address = address
        self.device = device
        self.bus_name = bus_display_name(bus, bus_name)
        self.retries = retries
        #: failed transfer attempts (each retry counts once)
        self.bus_errors = 0

    def error(self, problem: str) -> DeviceError:
        return DeviceError(self.device, self.bus_name, self.address, problem)

    def _transfer(self, what: str, fn: Callable[[], T], retry: bool = True) -> T:
        attempts = 1 + (self.retries if retry else 0)
        last: OSError | None = None
        for _ in range(attempts):
            try:
                return fn()
            except OSError as exc:
                self.bus_errors += 1
                last = exc
        assert last is not None
        if is_nack(last):
            raise DeviceNotFound(
                self.device, self.bus_name, self.address, f"not found (I2C NACK) during {what}"
            ) from last
        raise self.error(f"bus error during {what} after {attempts} attempt(s): {last}") from last

    # --- register-style chips (MPU-6050) -------------------------------------------------------
    def read_u8(self, register: int) -> int:
        return self._transfer(
            f"read of register 0x{register:02x}",
            lambda: self.bus.read_byte_data(self.address, register),
        )

    def write_u8(self, register: int, value: int) -> None:
        self._transfer(
            f"write of register 0x{register:02x}",
            lambda: self.bus.write_byte_data(self.address, register, value & 0xFF),
        )

    def read_block(self, register: int, length: int) -> bytes:
        """``length`` bytes starting at ``register``; above 32 bytes through one I2C_RDWR transfer.

        A read is retried as a whole, so a retry never splits one FIFO burst into two sample instants.
        """
        if length <= 0:
            raise ValueError(f"{self.device}: block length must be positive, got {length}")
        if length <= SMBUS_BLOCK_MAX:
            return bytes(
                self._transfer(
                    f"{length}-byte read at 0x{register:02x}",
                    lambda: self.bus.read_i2c_block_data(self.address, register, length),
                )
            )
        if length > I2C_RDWR_MAX_LEN:
            raise ValueError(
                f"{self.device}: block length {length} exceeds the i2c-dev limit {I2C_RDWR_MAX_LEN}"
            )

        def rdwr() -> bytes:
            wr = i2c_msg.write(self.address, [register])
            rd = i2c_msg.read(self.address, length)
            self.bus.i2c_rdwr(wr, rd)
            return bytes(rd)

        return self._transfer(f"{length}-byte burst read at 0x{register:02x}", rdwr)

    # --- command-style chips (MS5611) ----------------------------------------------------------
    def command(self, cmd: int, retry: bool = True) -> None:
        """A one-byte command without data (MS5611 reset / start conversion)."""
        self._transfer(f"command 0x{cmd:02x}", lambda: self.bus.write_byte(self.address, cmd), retry=retry)

    def command_read(self, cmd: int, length: int) -> bytes:
        """A command byte followed by a ``length``-byte read (MS5611 ADC read, PROM read)."""
        return bytes(
            self._transfer(
                f"{length}-byte read after command 0x{cmd:02x}",
                lambda: self.bus.read_i2c_block_data(self.address, cmd, length),
            )
        )


def be_u16(data: Sequence[int] | bytes, offset: int = 0) -> int:
    """Big-endian unsigned 16 bits (the MS5611 PROM word, the MPU FIFO count)."""
    return (data[offset] << 8) | data[offset + 1]


class BusDevice:
    """What every chip driver exposes of its :class:`I2CDevice` (``self.dev``)."""

    dev: I2CDevice

    @property
    def bus_errors(self) -> int:
        return self.dev.bus_errors

    @property
    def address(self) -> int:
        return self.dev.address

    def rebind(self, bus: SMBusLike) -> None:
        """Talk through ``bus`` from now on (a reopened /dev/i2c-N: the old handle is closed). The chip
        keeps its state and the driver its counters; nothing is sent."""
        self.dev.bus = bus

