"""A simulated I2C bus with the smbus2 ``SMBus`` surface, devices attached by address.

Constructors (the contract other packages build against)::

    SimBus(clock, bus_number=1, *, rng=None)   # rng: numpy Generator for random I2C faults
    bus.attach(address, device, faults=I2cFaults())
    bus.detach(address)
    Msg.write(address, data) / Msg.read(address, length)   # stand-in for smbus2.i2c_msg

Methods as smbus2 0.6 has them (``force`` accepted and ignored): ``write_quick``, ``read_byte``,
``write_byte``, ``read_byte_data``, ``write_byte_data``, ``read_word_data``, ``write_word_data``
(SMBus word = low byte first), ``read_i2c_block_data(addr, reg, n)`` (n > 32 -> ValueError, as
smbus2), ``write_i2c_block_data``, ``i2c_rdwr(*msgs)``, ``close()``, context manager.

``i2c_rdwr`` takes smbus2 ``i2c_msg`` objects by duck type: ``addr``, ``flags`` (I2C_M_RD = 1),
``len``, ``buf``; a write yields its bytes as ints through ``iter``; a read is filled with
``msg.buf[i] = bytes([v])``, exactly what smbus2's ctypes buffer accepts. Limits of Linux i2c-dev
(drivers/i2c/i2c-dev.c): at most 42 messages, at most 8192 bytes each, zero length refused (EINVAL).

A device sees what a real I2C slave sees, one call per transaction: ``write(data: bytes)`` for a
write and ``read(n) -> bytes`` for a read (:class:`I2cDevice`). ``read_byte_data(a, r)`` is a
write of ``[r]`` followed by a read of 1 byte (repeated start), and so on.

Errors are what Linux returns: an absent address -> ``OSError(121, 'Remote I/O error')`` (NACK);
an injected bus error -> ``OSError(5, 'Input/output error')``. A closed handle fails as smbus2's does:
``close()`` sets its ``fd`` to None, and every transfer then reaches ``fcntl.ioctl(None, ...)``, which
raises ``TypeError('argument must be an int, or have a fileno() method.')`` — not an OSError; the
SMBus length checks (ValueError) still come first, as in smbus2. ``open(bus)`` makes it usable again;
:meth:`SimBus.reopened` is a new handle on the same wires (what ``SMBus(n)`` gives after a close).
A failed transaction never reaches the device. ``injected_for(address)`` counts the injected faults
(keys in ``I2cFaults``); ``transactions`` and ``bytes_moved`` count the traffic (for bus-load estimates).
"""

from __future__ import annotations

import ctypes
import errno
import os
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sim.clock import Clock
from sim.faults import I2cFaults, in_periodic_burst, in_windows, new_counter

I2C_M_RD = 0x0001
#: smbus2 refuses longer SMBus block transfers (I2C_SMBUS_BLOCK_MAX)
SMBUS_BLOCK_MAX = 32
#: drivers/i2c/i2c-dev.c: I2C_RDWR_IOCTL_MAX_MSGS and the per-message length limit
RDWR_MAX_MSGS = 42
RDWR_MAX_LEN = 8192
NACK_ERRNO = errno.EREMOTEIO  # 121 on Linux
#: what fcntl.ioctl(None, ...) raises: the error of every transfer on a closed smbus2.SMBus
CLOSED_HANDLE_ERROR = "argument must be an int, or have a fileno() method."


class I2cDevice(Protocol):
    """What a simulated chip implements: one call per I2C transaction, as the slave sees it. A chip may
    also have ``write_read(data, n) -> bytes`` for a combined transaction (the bus uses it when present)."""

    def write(self, data: bytes) -> None: ...

    def read(self, n: int) -> bytes: ...


def _oserror(code: int) -> OSError:
    return OSError(code, os.strerror(code))


class _Buf:
    """A byte buffer that takes ``buf[i] = bytes([v])`` like a ctypes c_char pointer."""

    def __init__(self, data: bytes) -> None:
        self._data = bytearray(data)

    def __getitem__(self, i: int) -> bytes:
        return bytes(self._data[i : i + 1])

    def __setitem__(self, i: int, v: bytes | int) -> None:
        self._data[i] = v if isinstance(v, int) else v[0]

    def raw(self) -> bytes:
        return bytes(self._data)

    def fill(self, data: bytes) -> None:
        self._data[: len(data)] = data


class Msg:
    """A minimal smbus2 ``i2c_msg`` look-alike for tests that must not import smbus2."""

    def __init__(self, addr: int, flags: int, data: bytes) -> None:
        self.addr = addr
        self.flags = flags
        self.len = len(data)
        self.buf = _Buf(data)

    @staticmethod
    def write(address: int, data: Iterable[int] | bytes) -> Msg:
        return Msg(address, 0, bytes(data))

    @staticmethod
    def read(address: int, length: int) -> Msg:
        return Msg(address, I2C_M_RD, bytes(length))

    def __iter__(self) -> Iterator[int]:
        return iter(self.buf.raw()[: self.len])

    def __len__(self) -> int:
        return self.len

    def __bytes__(self) -> bytes:
        return self.buf.raw()[: self.len]

    def __repr__(self) -> str:
        return f"Msg({self.addr:#04x}, {self.flags}, {bytes(self)!r})"


@dataclass
class _Slot:
    device: I2cDevice
    faults: I2cFaults
    injected: Counter[str] = field(default_factory=new_counter)
    #: no bus fault is configured for this device: every transaction reaches it (the common case,
    #: decided once here rather than at each of the few hundred transactions a second)
    quiet: bool = False

    def __post_init__(self) -> None:
        f = self.faults
        self.quiet = not (f.absent_windows or (f.burst_every_s > 0.0 and f.burst_len_s > 0.0)
                          or f.nack_rate > 0.0 or f.error_rate > 0.0)


def _check_byte(value: int, what: str) -> int:
    if not isinstance(value, int) or not 0 <= value <= 0xFF:
        raise ValueError(f"{what} must be an integer 0..255, got {value!r}")
    return value


class SimBus:
    """An I2C bus (``/dev/i2c-<bus_number>`` in spirit) holding simulated devices by address."""

    def __init__(self, clock: Clock, bus_number: int = 1, *, rng: np.random.Generator | None = None) -> None:
        self.clock = clock
        self.bus_number = bus_number
        # faults need random draws; a fixed seed keeps a bus made without one deterministic
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._slots: dict[int, _Slot] = {}
        #: like smbus2's SMBus.fd: None once closed
        self.fd: int | None = bus_number
        self.transactions = 0
        self.bytes_moved = 0

    # --- wiring -----------------------------------------------------------------------------
    def attach(self, address: int, device: I2cDevice, faults: I2cFaults | None = None) -> None:
        """Put ``device`` on the bus at 7-bit ``address`` (0x03..0x77)."""
        if not isinstance(address, int) or not 0x03 <= address <= 0x77:
            raise ValueError(f"I2C address must be a 7-bit address 0x03..0x77, got {address!r}")
        if address in self._slots:
            raise ValueError(f"I2C address {address:#04x} is already taken on sim bus {self.bus_number}")
        self._slots[address] = _Slot(device, faults or I2cFaults())

    def detach(self, address: int) -> I2cDevice:
        """Take the device off the bus (it NACKs from now on); returns it."""
        try:
            return self._slots.pop(address).device
        except KeyError:
            raise KeyError(f"no device at {address:#04x} on sim bus {self.bus_number}") from None

    def injected_all(self) -> dict[int, Counter[str]]:
        """The bus faults injected so far, per attached address."""
        return {a: s.injected for a, s in sorted(self._slots.items())}

    def injected_for(self, address: int) -> Counter[str]:
        """The bus faults injected on transactions to ``address`` so far."""
        slot = self._slots.get(address)
        return slot.injected if slot else new_counter()

    # --- the gate every transaction passes ------------------------------------------------------
    def _device(self, address: int) -> I2cDevice:
        if self.fd is None:
            # smbus2 passes its fd to fcntl.ioctl; after close() that is None (SMBus.close, _set_address)
            raise TypeError(CLOSED_HANDLE_ERROR)
        slot = self._slots.get(address)
        if slot is None:
            raise _oserror(NACK_ERRNO)
        if slot.quiet:
            self.transactions += 1
            return slot.device
        f = slot.faults
        t = self.clock.now()
        if f.absent_windows and in_windows(t, f.absent_windows):
            slot.injected["absent"] += 1
            raise _oserror(NACK_ERRNO)
        if in_periodic_burst(t, f.burst_every_s, f.burst_len_s):
            slot.injected["burst"] += 1
            raise _oserror(errno.EIO if f.burst_errno == "eio" else NACK_ERRNO)
        if f.nack_rate > 0.0 and self.rng.random() < f.nack_rate:
            slot.injected["nack"] += 1
            raise _oserror(NACK_ERRNO)
        if f.error_rate > 0.0 and self.rng.random() < f.error_rate:
            slot.injected["eio"] += 1
            raise _oserror(errno.EIO)
        self.transactions += 1
        return slot.device

    def _write(self, address: int, data: bytes) -> None:
        self._device(address).write(data)
        self.bytes_moved += len(data) + 1

    def _write_read(self, address: int, data: bytes, n: int) -> bytes:
        # one combined transaction (repeated start): the fault gate is passed once
        dev = self._device(address)
        combined = getattr(dev, "write_read", None)  # a model that can take both halves at one instant
        if combined is not None:
            out = combined(data, n)
        else:
            dev.write(data)
            out = dev.read(n)
        if len(out) != n:  # pragma: no cover - a device model bug, not a bus condition
            raise RuntimeError(f"sim device at {address:#04x} returned {len(out)} bytes for a read of {n}")
        self.bytes_moved += len(data) + n + 2
        return out

    # --- the smbus2 surface ---------------------------------------------------------------------
    def write_quick(self, i2c_addr: int, force: Any = None) -> None:
        self._device(i2c_addr)

    def read_byte(self, i2c_addr: int, force: Any = None) -> int:
        out = self._device(i2c_addr).read(1)
        self.bytes_moved += 2
        return out[0]

    def write_byte(self, i2c_addr: int, value: int, force: Any = None) -> None:
        self._write(i2c_addr, bytes([_check_byte(value, "write_byte value")]))

    def read_byte_data(self, i2c_addr: int, register: int, force: Any = None) -> int:
        return self._write_read(i2c_addr, bytes([_check_byte(register, "register")]), 1)[0]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: Any = None) -> None:
        self._write(i2c_addr, bytes([_check_byte(register, "register"), _check_byte(value, "value")]))

    def read_word_data(self, i2c_addr: int, register: int, force: Any = None) -> int:
        b = self._write_read(i2c_addr, bytes([_check_byte(register, "register")]), 2)
        return b[0] | (b[1] << 8)  # SMBus words travel low byte first

    def write_word_data(self, i2c_addr: int, register: int, value: int, force: Any = None) -> None:
        if not isinstance(value, int) or not 0 <= value <= 0xFFFF:
            raise ValueError(f"word value must be an integer 0..65535, got {value!r}")
        self._write(i2c_addr, bytes([_check_byte(register, "register"), value & 0xFF, value >> 8]))

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force: Any = None) -> list[int]:
        if length > SMBUS_BLOCK_MAX:
            raise ValueError(f"Desired block length over {SMBUS_BLOCK_MAX} bytes")
        if length < 0:
            raise ValueError(f"block length must be >= 0, got {length}")
        return list(self._write_read(i2c_addr, bytes([_check_byte(register, "register")]), length))

    def write_i2c_block_data(
        self, i2c_addr: int, register: int, data: Iterable[int], force: Any = None
    ) -> None:
        payload = [_check_byte(v, "data byte") for v in data]
        if len(payload) > SMBUS_BLOCK_MAX:
            raise ValueError(f"Data length cannot exceed {SMBUS_BLOCK_MAX} bytes")
        self._write(i2c_addr, bytes([_check_byte(register, "register"), *payload]))

    def i2c_rdwr(self, *i2c_msgs: Any) -> None:
        """Combined transfer: each message is one transaction segment, in order, repeated starts."""
        if self.fd is None:
            raise TypeError(CLOSED_HANDLE_ERROR)
        if len(i2c_msgs) > RDWR_MAX_MSGS:
            raise _oserror(errno.EINVAL)
        for m in i2c_msgs:
            if m.len == 0 or m.len > RDWR_MAX_LEN:
                raise _oserror(errno.EINVAL)
        for m in i2c_msgs:
            dev = self._device(m.addr)
            if m.flags & I2C_M_RD:
                data = dev.read(m.len)
                if isinstance(m.buf, _Buf):
                    m.buf.fill(data)
                else:  # smbus2's ctypes buffer: one copy, as i2c-dev's copy_to_user
                    ctypes.memmove(m.buf, data, len(data))
            else:
                dev.write(bytes(m))
            self.bytes_moved += m.len + 1

    # --- lifetime ---------------------------------------------------------------------------
    def open(self, bus: int | str) -> None:
        if not isinstance(bus, (int, str)):
            raise TypeError(f"Unexpected type(bus)={type(bus)}")  # smbus2's message
        self.fd = self.bus_number

    def close(self) -> None:
        self.fd = None

    def reopened(self) -> SimBus:
        """A new handle on the same bus (what ``smbus2.SMBus(n)`` returns after this one was closed):
        the same devices, faults and fault counters; its own traffic counters."""
        other = SimBus(self.clock, self.bus_number, rng=self.rng)
        other._slots = self._slots
        return other

    def __enter__(self) -> SimBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        devs = ", ".join(f"{a:#04x}: {type(s.device).__name__}" for a, s in sorted(self._slots.items()))
        return f"SimBus({self.bus_number}, {{{devs}}})"
