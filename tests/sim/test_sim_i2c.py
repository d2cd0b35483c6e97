"""sim.i2c: the smbus2 surface, smbus2's own i2c_msg, NACK and injected bus faults."""

from __future__ import annotations

import errno
from typing import Any

import numpy as np
import pytest
from smbus2 import i2c_msg

from sim.clock import VirtualClock
from sim.faults import I2cFaults
from sim.i2c import Msg, SimBus


class Recorder:
    """A device that records its transactions and reads back a counter."""

    def __init__(self) -> None:
        self.log: list[tuple[str, bytes | int]] = []
        self.next_value = 0

    def write(self, data: bytes) -> None:
        self.log.append(("w", data))

    def read(self, n: int) -> bytes:
        self.log.append(("r", n))
        out = bytes((self.next_value + i) & 0xFF for i in range(n))
        self.next_value += n
        return out


def make_bus(**faults: object) -> tuple[SimBus, Recorder, VirtualClock]:
    clock = VirtualClock()
    bus = SimBus(clock, rng=np.random.default_rng(7))
    dev = Recorder()
    bus.attach(0x50, dev, faults=I2cFaults(**faults))  # type: ignore[arg-type]
    return bus, dev, clock


def test_smbus_methods_map_to_slave_transactions() -> None:
    bus, dev, _ = make_bus()
    bus.write_byte(0x50, 0x1E)
    bus.write_byte_data(0x50, 0x6B, 0x80)
    assert bus.read_byte_data(0x50, 0x75) == 0
    bus.write_word_data(0x50, 0x10, 0xABCD)
    assert bus.read_word_data(0x50, 0x20) == 0x0201  # bytes 1, 2 arrive low first
    assert bus.read_i2c_block_data(0x50, 0x3B, 4) == [3, 4, 5, 6]
    bus.write_i2c_block_data(0x50, 0x19, [1, 2, 3])
    assert bus.read_byte(0x50) == 7
    assert dev.log == [
        ("w", b"\x1e"), ("w", b"\x6b\x80"), ("w", b"\x75"), ("r", 1), ("w", b"\x10\xcd\xab"),
        ("w", b"\x20"), ("r", 2), ("w", b"\x3b"), ("r", 4), ("w", b"\x19\x01\x02\x03"), ("r", 1),
    ]


def test_block_limit_like_smbus2() -> None:
    bus, _, _ = make_bus()
    with pytest.raises(ValueError, match="over 32"):
        bus.read_i2c_block_data(0x50, 0x74, 33)
    with pytest.raises(ValueError, match="exceed 32"):
        bus.write_i2c_block_data(0x50, 0x00, list(range(33)))
    with pytest.raises(ValueError, match=r"0\.\.255"):
        bus.write_byte_data(0x50, 0x6B, 256)


@pytest.mark.parametrize("msg_type", [i2c_msg, Msg], ids=["smbus2.i2c_msg", "sim.Msg"])
def test_i2c_rdwr_fills_reads_in_place(msg_type: type) -> None:
    bus, dev, _ = make_bus()
    dev.next_value = 0x40
    w = msg_type.write(0x50, [0x74])
    r = msg_type.read(0x50, 40)  # beyond the SMBus 32-byte limit, as drivers.md suggests for FIFO reads
    bus.i2c_rdwr(w, r)
    assert list(r) == [(0x40 + i) & 0xFF for i in range(40)]
    assert dev.log == [("w", b"\x74"), ("r", 40)]


def test_i2c_rdwr_limits_of_i2c_dev() -> None:
    bus, _, _ = make_bus()
    with pytest.raises(OSError) as exc:
        bus.i2c_rdwr(*[Msg.write(0x50, [0]) for _ in range(43)])
    assert exc.value.errno == errno.EINVAL
    with pytest.raises(OSError) as exc:
        bus.i2c_rdwr(Msg.read(0x50, 0))
    assert exc.value.errno == errno.EINVAL


def test_absent_address_nacks_with_121() -> None:
    bus, _, _ = make_bus()
    for call in (lambda: bus.read_byte_data(0x68, 0x75), lambda: bus.write_byte(0x77, 0x1E),
                 lambda: bus.i2c_rdwr(i2c_msg.write(0x69, [0x75]))):
        with pytest.raises(OSError) as exc:
            call()
        assert exc.value.errno == 121 and "Remote I/O" in str(exc.value)
    bus.detach(0x50)
    with pytest.raises(OSError):
        bus.write_quick(0x50)


def test_attach_refuses_a_bad_or_taken_address() -> None:
    bus, dev, _ = make_bus()
    with pytest.raises(ValueError, match="already taken"):
        bus.attach(0x50, dev)
    with pytest.raises(ValueError, match="7-bit"):
        bus.attach(0x80, dev)


CALLS = [
    ("write_quick", (0x50,)), ("read_byte", (0x50,)), ("write_byte", (0x50, 1)), ("read_byte_data", (0x50, 0)),
    ("write_byte_data", (0x50, 0, 1)), ("read_word_data", (0x50, 0)), ("write_word_data", (0x50, 0, 1)),
    ("read_i2c_block_data", (0x50, 0, 4)), ("read_i2c_block_data", (0x50, 0, 33)),
    ("write_i2c_block_data", (0x50, 0, [1, 2])),
]


def _outcome(fn: Any, *args: Any) -> tuple[type, str]:
    try:
        fn(*args)
    except Exception as exc:
        return type(exc), str(exc)
    return type(None), ""


@pytest.mark.parametrize(("method", "args"), CALLS)
def test_a_closed_bus_fails_exactly_as_a_closed_smbus2_handle(method: str, args: tuple[Any, ...]) -> None:
    # smbus2.SMBus() with no bus number opens nothing: its fd is None, as after close(); every transfer
    # then reaches fcntl.ioctl(None, ...) -> TypeError (not OSError), after the length checks
    import smbus2

    real = smbus2.SMBus()
    bus, _, _ = make_bus()
    with bus:
        bus.write_byte(0x50, 1)
    assert bus.fd is None
    assert _outcome(getattr(bus, method), *args) == _outcome(getattr(real, method), *args)


def test_closed_bus_rdwr_and_reopen() -> None:
    import smbus2

    bus, _, _ = make_bus()
    bus.close()
    msg = smbus2.i2c_msg.read(0x50, 2)
    assert _outcome(bus.i2c_rdwr, msg) == _outcome(smbus2.SMBus().i2c_rdwr, msg)
    bus.open(1)
    bus.write_byte(0x50, 1)
    other = bus.reopened()  # a new handle on the same wires
    other.write_byte(0x50, 2)
    bus.close()
    other.write_byte(0x50, 3)  # closing one handle leaves the other open
    with pytest.raises(TypeError):
        bus.write_byte(0x50, 4)


def test_random_errors_at_their_rate_and_counted() -> None:
    bus, dev, _ = make_bus(error_rate=0.05, nack_rate=0.02)
    n = 20000
    seen = {errno.EIO: 0, 121: 0}
    for _ in range(n):
        try:
            bus.write_byte(0x50, 0)
        except OSError as exc:
            seen[exc.errno] += 1
    injected = bus.injected_for(0x50)
    assert injected["eio"] == seen[errno.EIO] and injected["nack"] == seen[121]
    # binomial: 5 sigma bounds (nack is drawn first, eio only on the remaining transactions)
    for count, p in ((seen[121], 0.02), (seen[errno.EIO], 0.05 * 0.98)):
        assert abs(count - n * p) < 5 * np.sqrt(n * p * (1 - p))
    assert sum(1 for kind, _ in dev.log if kind == "w") == n - seen[121] - seen[errno.EIO]


def test_bursts_and_absence_follow_the_clock() -> None:
    bus, _, clock = make_bus(burst_every_s=10.0, burst_len_s=0.5, absent_windows=((30.0, 2.0),))
    bus.write_byte(0x50, 0)  # t = 0: no burst yet
    clock.advance(10.2)
    with pytest.raises(OSError) as exc:
        bus.write_byte(0x50, 0)
    assert exc.value.errno == errno.EIO
    clock.advance(0.5)  # t = 10.7: the burst is over
    bus.write_byte(0x50, 0)
    clock.advance(20.0)  # t = 30.7: the device is gone...
    with pytest.raises(OSError) as exc:
        bus.write_byte(0x50, 0)
    assert exc.value.errno == 121
    clock.advance(2.0)  # ...and back at 32.7
    bus.write_byte(0x50, 0)
    assert bus.injected_for(0x50) == {"burst": 1, "absent": 1}
