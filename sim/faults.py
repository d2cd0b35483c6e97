"""Fault injection: what can go wrong on each simulated device, and how often.

One frozen dataclass per device, all fields defaulting to "no fault", loadable from TOML with
``hilnav.configload.from_mapping`` (a ValueError from ``__post_init__`` names the field)::

    I2cFaults(error_rate=0.0, nack_rate=0.0, burst_every_s=0.0, burst_len_s=0.0,
              burst_errno="eio", absent_windows=())
    MpuFaults(silent_reset_every_s=0.0, silent_reset_at_s=(), fifo_flood_every_s=0.0, spike_rate=0.0)
    BaroFaults(prom_crc_bad=False, adc_zero_rate=0.0, adc_saturate_rate=0.0, spike_rate=0.0,
               spike_m=20.0)
    GpsFaults(garbage_rate=0.0, garbage_len=32, bad_checksum_rate=0.0, truncate_rate=0.0,
              merge_rate=0.0, nan_rate=0.0, jump_every_s=0.0, jump_len_s=1.0, jump_m=30.0,
              no_fix_windows=(), silent_windows=(), disconnect_windows=())

Rates are probabilities per opportunity (per transaction, per sample, per sentence, per epoch, as
each field says). ``*_every_s`` events happen at t = k * every_s for k = 1, 2, ... on the device's
clock; windows are ``(start_s, length_s)`` pairs on the same clock.

``SPEC_GPS_OUTAGES`` are SPEC section 7's outage windows (150-210 s, 420-480 s), ready for
``GpsFaults(no_fix_windows=SPEC_GPS_OUTAGES)``.

Every simulator keeps ``injected``, a ``collections.Counter`` of the faults it actually injected
(keys listed in each device's docstring), so a test or the soak run can compare "injected" with
what the drivers and the estimator "detected"; ``injected_summary(bus=..., mpu=..., baro=..., gps=...)``
flattens them all into one dict.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, fields
from typing import Literal

Window = tuple[float, float]

#: SPEC section 7: GPS outages 150-210 s and 420-480 s, each covering a manoeuvre
SPEC_GPS_OUTAGES: tuple[Window, ...] = ((150.0, 60.0), (420.0, 60.0))


def _validate(obj: object) -> None:
    """Range checks shared by every fault table: rates in [0, 1], durations and sizes >= 0."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        name = f"{type(obj).__name__}.{f.name}"
        if isinstance(v, bool | str):
            continue
        if isinstance(v, int | float):
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
            if f.name.endswith("_rate") and v > 1.0:
                raise ValueError(f"{name} is a probability and must be in [0, 1], got {v!r}")
        elif isinstance(v, tuple):
            for item in v:
                pair = item if isinstance(item, tuple) else (item,)
                for x in pair:
                    if not isinstance(x, int | float) or not math.isfinite(x) or x < 0:
                        raise ValueError(f"{name}: times must be finite numbers >= 0, got {item!r}")
                if f.name.endswith("_windows") and len(pair) != 2:
                    raise ValueError(f"{name}: each window is [start_s, length_s], got {item!r}")


def in_windows(t_s: float, windows: tuple[Window, ...]) -> bool:
    """True while ``t_s`` lies in one of the ``(start_s, length_s)`` windows (start inclusive)."""
    return any(start <= t_s < start + length for start, length in windows)


def in_periodic_burst(t_s: float, every_s: float, len_s: float) -> bool:
    """True during the bursts that start at k * every_s (k >= 1) and last len_s."""
    if every_s <= 0.0 or len_s <= 0.0 or t_s < every_s:
        return False
    return (t_s % every_s) < len_s


def periodic_events(t0_s: float, t1_s: float, every_s: float) -> int:
    """How many of the instants k * every_s (k >= 1) fall in (t0_s, t1_s]."""
    if every_s <= 0.0 or t1_s <= t0_s:
        return 0
    return max(0, math.floor(t1_s / every_s)) - max(0, math.floor(t0_s / every_s))


@dataclass(frozen=True)
class I2cFaults:
    """Bus-level faults of one attached device (``SimBus.attach(addr, dev, faults=...)``).

    error_rate: probability per transaction of ``OSError(EIO)``; nack_rate: of ``OSError(121)``
    (NACK). During a burst every transaction fails with ``burst_errno``. In an absent window the
    device does not answer at all (NACK), then comes back with its registers as they were.
    A failed transaction never reaches the device. Counter keys: ``eio``, ``nack``, ``burst``,
    ``absent``.
    """

    error_rate: float = 0.0
    nack_rate: float = 0.0
    burst_every_s: float = 0.0
    burst_len_s: float = 0.0
    burst_errno: Literal["eio", "nack"] = "eio"
    absent_windows: tuple[Window, ...] = ()

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class MpuFaults:
    """MPU-6050 faults.

    silent_reset_*: the chip resets itself without telling anyone: every register back to its reset
    value (SLEEP set, FIFO off and empty), so samples stop until the driver re-initialises it.
    fifo_flood_every_s: the FIFO is filled past 1024 bytes at once (what a reader stall does), so it
    overflows and the packet boundaries are lost. spike_rate: probability per sample that one
    axis reads full scale (int16 saturated). Counter keys: ``silent_reset``, ``fifo_flood``,
    ``spike``.
    """

    silent_reset_every_s: float = 0.0
    silent_reset_at_s: tuple[float, ...] = ()
    fifo_flood_every_s: float = 0.0
    spike_rate: float = 0.0

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class BaroFaults:
    """MS5611 faults.

    prom_crc_bad: one PROM word carries a flipped bit, so the CRC-4 (AN520) fails. adc_zero_rate /
    adc_saturate_rate: probability per ADC read of a finished conversion that it returns 0 /
    0xFFFFFF instead. spike_rate: probability per pressure conversion of a spike of +-spike_m of
    altitude. Counter keys: ``prom_crc``, ``adc_zero``, ``adc_saturate``, ``spike``.
    """

    prom_crc_bad: bool = False
    adc_zero_rate: float = 0.0
    adc_saturate_rate: float = 0.0
    spike_rate: float = 0.0
    spike_m: float = 20.0

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class GpsFaults:
    """GPS receiver and link faults.

    garbage_rate: probability per epoch of ``garbage_len`` random bytes before the epoch's output;
    bad_checksum_rate / truncate_rate: per sentence (wrong ``*hh``; cut short with no CRLF);
    merge_rate: per sentence, it swallows the next one under one valid checksum (the Garmin case
    in drivers.md section 3); nan_rate: per epoch, the altitude field reads ``nan``;
    jumps: from k * jump_every_s for jump_len_s the position is off by jump_m (up or down, and as
    much north); no_fix_windows: the receiver reports no fix; silent_windows: it sends nothing;
    disconnect_windows: the serial device disappears (pty closed, published path removed) and comes
    back as a new pty at the same path (needs ``link_path``).
    Counter keys: ``garbage``, ``bad_checksum``, ``truncate``, ``merge``, ``nan``, ``jump`` (epochs),
    ``no_fix`` (epochs), ``silent`` (epochs), ``disconnect`` (events).
    """

    garbage_rate: float = 0.0
    garbage_len: int = 32
    bad_checksum_rate: float = 0.0
    truncate_rate: float = 0.0
    merge_rate: float = 0.0
    nan_rate: float = 0.0
    jump_every_s: float = 0.0
    jump_len_s: float = 1.0
    jump_m: float = 30.0
    no_fix_windows: tuple[Window, ...] = ()
    silent_windows: tuple[Window, ...] = ()
    disconnect_windows: tuple[Window, ...] = ()

    def __post_init__(self) -> None:
        _validate(self)


def new_counter() -> Counter[str]:
    """The one kind of fault counter every simulator exposes as ``.injected``."""
    return Counter()


def injected_summary(**sources: object) -> dict[str, int]:
    """Every fault injected so far, flat: ``{"mpu.silent_reset": 2, "bus.0x68.eio": 7, ...}``.

    Pass the simulators by name (``injected_summary(bus=bus, mpu=mpu, baro=baro, gps=gps)``): a bus
    reports per address (``injected_all``), a device its ``injected`` counter. Zero counts are left out.
    """
    out: dict[str, int] = {}
    for name, src in sources.items():
        per_address = getattr(src, "injected_all", None)
        if callable(per_address):
            for address, counter in per_address().items():
                out.update({f"{name}.{address:#04x}.{k}": v for k, v in counter.items() if v})
            continue
        counter = getattr(src, "injected", None)
        if not isinstance(counter, Counter):
            raise TypeError(f"injected_summary: {name} has no 'injected' counter (not a simulator?)")
        out.update({f"{name}.{k}": v for k, v in counter.items() if v})
    return out
