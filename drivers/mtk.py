"""MediaTek (MTK3329/3339 and compatibles) PMTK configuration sentences.

Command numbers from the MTK NMEA packet manual as used by Adafruit_GPS ``Adafruit_PMTK.h``
(reference/drivers.md §3): 220 fix output interval, 251 baud rate, 314 sentence output selection;
the receiver acknowledges with ``$PMTK001,<cmd>,<flag>`` (3 = success). PMTK251 is not acknowledged
at the old baud rate: the receiver switches at once.
"""

from __future__ import annotations

from drivers.nmea import frame

CMD_SET_RATE = 220
CMD_SET_BAUD = 251
CMD_SET_OUTPUT = 314
BAUD_RATES = (4800, 9600, 14400, 19200, 38400, 57600, 115200)
#: PMTK220 refuses intervals below 100 ms (10 Hz is the MT3339 maximum)
MIN_INTERVAL_MS = 100
#: 19 fields of PMTK314, in order; we use the first six
OUTPUT_FIELDS = ("GLL", "RMC", "VTG", "GGA", "GSA", "GSV")
ACK_FLAGS = {0: "invalid command", 1: "unsupported command", 2: "valid command but action failed", 3: "ok"}


def set_rate(rate_hz: float) -> str:
    """``$PMTK220,<ms>*hh``: one fix every 1000/rate_hz ms."""
    if not rate_hz > 0:
        raise ValueError(f"MTK rate_hz must be positive, got {rate_hz!r}")
    interval_ms = round(1000.0 / rate_hz)
    if interval_ms < MIN_INTERVAL_MS:
        raise ValueError(f"MTK rate_hz={rate_hz!r} is above the 10 Hz the chip supports")
    return frame(f"PMTK{CMD_SET_RATE},{interval_ms}")


def set_baud(baudrate: int) -> str:
    """``$PMTK251,<baud>*hh``."""
    if baudrate not in BAUD_RATES:
        raise ValueError(f"MTK baud rate {baudrate!r} is not one of {BAUD_RATES}")
    return frame(f"PMTK{CMD_SET_BAUD},{baudrate}")


def set_output(*, gll: int = 0, rmc: int = 1, vtg: int = 1, gga: int = 1, gsa: int = 1, gsv: int = 0) -> str:
    """``$PMTK314,...*hh``: each sentence every N-th fix (0 = off). Default RMC, VTG, GGA, GSA each fix."""
    rates = (gll, rmc, vtg, gga, gsa, gsv)
    if any(not 0 <= r <= 5 for r in rates):
        raise ValueError(f"PMTK314 rates must be 0..5 fixes, got {dict(zip(OUTPUT_FIELDS, rates))}")
    fields = [*rates, *([0] * 13)]
    return frame("PMTK314," + ",".join(str(v) for v in fields))


def required_baud(sentence_chars_per_fix: int, rate_hz: float) -> int:
    """The smallest standard baud rate that carries ``sentence_chars_per_fix`` at ``rate_hz`` (8N1: 10 bits/char)."""
    need_bps = sentence_chars_per_fix * rate_hz * 10
    for b in BAUD_RATES:
        if b >= need_bps * 1.25:  # 25 % headroom for the receiver's bursty output
            return b
    raise ValueError(f"{sentence_chars_per_fix} characters at {rate_hz} Hz exceed {BAUD_RATES[-1]} baud")


__all__ = ["ACK_FLAGS", "required_baud", "set_baud", "set_output", "set_rate"]
