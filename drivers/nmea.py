"""NMEA 0183 sentences: framing with a mandatory checksum, and the GGA, RMC, VTG, GSA and PMTK001 types.

Framing (NMEA 0183 §5.3): ``$`` + address (talker 2 + type 3, or ``P`` + vendor for proprietary
sentences) + ``,fields`` + ``*hh`` + CRLF, ``hh`` the XOR of every character between ``$`` and ``*``
in upper-case hex. A sentence without a checksum is refused: on a serial line at the wrong baud,
or after a lost byte, an unchecked sentence is exactly the corrupt data the checksum is there to
stop. The standard allows 82 characters; real receivers exceed it (Trimble 91-character GGA,
Skytraq 100-character PSTI), so up to :data:`MAX_SENTENCE_LEN` are accepted.

:func:`decode` raises :class:`NmeaError` (with ``kind`` "checksum" or "malformed") so a reader can
count the two apart; :func:`parse` is the never-raising form that returns None for a bad sentence.
Sentence types that are framed correctly but not decoded here come back as :class:`OtherSentence`.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable
from dataclasses import dataclass

NAN = math.nan
#: longest accepted sentence, ``$`` to checksum, without CR LF (reference/drivers.md §3: >= 102)
MAX_SENTENCE_LEN = 120
KNOTS_TO_MPS = 1852.0 / 3600.0
KMH_TO_MPS = 1.0 / 3.6
_HEX_UPPER = "0123456789ABCDEF"
#: talkers whose position sentences we decode (GP GPS, GL GLONASS, GA Galileo, GB/BD BeiDou,
#: GQ QZSS, GI NavIC, GN combined)
POSITION_TALKERS = frozenset({"GP", "GL", "GA", "GB", "BD", "GQ", "GI", "GN"})


class NmeaError(ValueError):
    """A sentence that cannot be used. ``kind`` is "checksum" (missing or wrong) or "malformed"."""

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


@dataclass(frozen=True, slots=True)
class Gga:
    """Fix data. ``utc_time_s`` is seconds since midnight UTC."""

    talker: str
    utc_time_s: float
    lat_deg: float
    lon_deg: float
    quality: int  # 0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning
    num_sv: int
    hdop: float
    alt_msl_m: float
    geoid_sep_m: float
    dgps_age_s: float


@dataclass(frozen=True, slots=True)
class Rmc:
    talker: str
    utc_time_s: float
    valid: bool  # status A
    lat_deg: float
    lon_deg: float
    speed_mps: float
    course_deg: float
    date: tuple[int, int, int] | None  # (year, month, day)
    mode: str  # "" before NMEA 2.3


@dataclass(frozen=True, slots=True)
class Vtg:
    talker: str
    course_deg: float
    speed_mps: float
    mode: str


@dataclass(frozen=True, slots=True)
class Gsa:
    talker: str
    auto: bool
    fix_dim: int  # 1 none, 2 2-D, 3 3-D
    prns: tuple[int, ...]
    pdop: float
    hdop: float
    vdop: float


@dataclass(frozen=True, slots=True)
class PmtkAck:
    """``$PMTK001,cmd,flag``: flag 0 invalid, 1 unsupported, 2 valid but failed, 3 success."""

    command: int
    flag: int

    @property
    def ok(self) -> bool:
        return self.flag == 3


@dataclass(frozen=True, slots=True)
class OtherSentence:
    """A correctly framed sentence of a type not decoded here (GSV, GLL, TXT, PMTK010, ...)."""

    address: str
    fields: tuple[str, ...]


Sentence = Gga | Rmc | Vtg | Gsa | PmtkAck | OtherSentence


def checksum(body: str) -> int:
    """XOR of the characters between ``$`` and ``*``."""
    if body.isascii():
        return functools.reduce(operator.xor, body.encode("ascii"), 0)
    c = 0
    for ch in body:
        c ^= ord(ch)
    return c


def frame(body: str) -> str:
    """``$body*HH`` (no CR LF): for commands we send (PMTK) and for test vectors."""
    return f"${body}*{checksum(body):02X}"


def split_frame(line: str | bytes) -> tuple[str, list[str]]:
    """Check the framing and checksum; return (address, fields). Raises NmeaError."""
    if isinstance(line, bytes | bytearray):
        try:
            text = bytes(line).decode("ascii")
        except UnicodeDecodeError:
            raise NmeaError("malformed", "non-ASCII bytes in sentence") from None
    elif isinstance(line, str):
        text = line
    else:
        raise NmeaError("malformed", f"expected str or bytes, got {type(line).__name__}")
    text = text.rstrip("\r\n")
    if not text.startswith("$"):
        raise NmeaError("malformed", "sentence does not start with '$'")
    if len(text) > MAX_SENTENCE_LEN:
        raise NmeaError("malformed", f"sentence of {len(text)} characters exceeds {MAX_SENTENCE_LEN}")
    if not (text.isascii() and text.isprintable()):  # ASCII 32..126 only
        raise NmeaError("malformed", "control or non-ASCII character in sentence")
    star = text.rfind("*")
    if star < 0:
        raise NmeaError("checksum", "no checksum ('*hh' missing)")
    body, given = text[1:star], text[star + 1 :]
    if len(given) != 2 or any(ch not in _HEX_UPPER for ch in given):
        raise NmeaError("checksum", f"checksum field {given!r} is not two upper-case hex digits")
    if "$" in body or "*" in body or "!" in body:
        # two sentences run together (a lost CR LF); the checksum may even match the tail
        raise NmeaError("malformed", "start or checksum delimiter inside the sentence")
    if int(given, 16) != checksum(body):
        raise NmeaError("checksum", f"checksum {given} != computed {checksum(body):02X}")
    parts = body.split(",")
    address = parts[0]
    if not (2 <= len(address) <= 10 and address.isascii() and address.isalnum() and address == address.upper()):
        raise NmeaError("malformed", f"bad address field {address!r}")
    return address, parts[1:]


# --- field decoders (raise NmeaError "malformed") ------------------------------------------------
def _float(s: str, what: str) -> float:
    if s == "":
        return NAN
    try:
        v = float(s)
    except ValueError:
        raise NmeaError("malformed", f"{what}: {s!r} is not a number") from None
    if not math.isfinite(v):
        raise NmeaError("malformed", f"{what}: {s!r} is not finite")
    return v


def _int(s: str, what: str, default: int = 0) -> int:
    if s == "":
        return default
    if not s.isdigit():
        raise NmeaError("malformed", f"{what}: {s!r} is not an unsigned integer")
    return int(s)


def _time(s: str) -> float:
    """hhmmss[.s...] -> seconds of day."""
    if s == "":
        return NAN
    if len(s) < 6 or not s[:6].isdigit() or (len(s) > 6 and (s[6] != "." or not s[7:].isdigit())):
        raise NmeaError("malformed", f"UTC time {s!r} is not hhmmss[.ss]")
    hh, mm, ss = int(s[0:2]), int(s[2:4]), float(s[4:])
    if hh > 23 or mm > 59 or ss >= 61.0:  # 60.x: a leap second
        raise NmeaError("malformed", f"UTC time {s!r} out of range")
    return hh * 3600.0 + mm * 60.0 + ss


def _date(s: str) -> tuple[int, int, int] | None:
    if s == "":
        return None
    if len(s) != 6 or not s.isdigit():
        raise NmeaError("malformed", f"date {s!r} is not ddmmyy")
    dd, mm, yy = int(s[0:2]), int(s[2:4]), int(s[4:6])
    if not (1 <= dd <= 31 and 1 <= mm <= 12):
        raise NmeaError("malformed", f"date {s!r} out of range")
    # two-digit year: NMEA has no century; 1980 (GPS epoch) .. 2079
    return (2000 + yy if yy < 80 else 1900 + yy, mm, dd)


def _latlon(value: str, hemi: str, deg_digits: int, what: str) -> float:
    """(d)ddmm.mmmm + N/S/E/W -> signed degrees; empty -> nan."""
    if value == "" and hemi == "":
        return NAN
    positive, negative = ("N", "S") if deg_digits == 2 else ("E", "W")
    if hemi not in (positive, negative):
        raise NmeaError("malformed", f"{what}: hemisphere {hemi!r} is not {positive}/{negative}")
    head = value.split(".", 1)[0]
    if len(head) != deg_digits + 2 or not head.isdigit():
        raise NmeaError("malformed", f"{what}: {value!r} is not {'d' * deg_digits}mm.mmmm")
    try:
        minutes = float(value[deg_digits:])
    except ValueError:
        raise NmeaError("malformed", f"{what}: {value!r} is not a number") from None
    deg = int(value[:deg_digits])
    if minutes >= 60.0 or deg + minutes / 60.0 > (90.0 if deg_digits == 2 else 180.0):
        raise NmeaError("malformed", f"{what}: {value!r} out of range")
    v = deg + minutes / 60.0
    return -v if hemi == negative else v


def _need(fields: list[str], n: int, what: str) -> None:
    if len(fields) < n:
        raise NmeaError("malformed", f"{what} has {len(fields)} fields, needs at least {n}")


def _gga(talker: str, f: list[str]) -> Gga:
    _need(f, 14, "GGA")
    alt_unit, sep_unit = f[9], f[11]
    if alt_unit not in ("M", "") or sep_unit not in ("M", ""):
        raise NmeaError("malformed", f"GGA altitude units {alt_unit!r}/{sep_unit!r} are not metres")
    return Gga(
        talker=talker,
        utc_time_s=_time(f[0]),
        lat_deg=_latlon(f[1], f[2], 2, "GGA latitude"),
        lon_deg=_latlon(f[3], f[4], 3, "GGA longitude"),
        quality=_int(f[5], "GGA quality"),
        num_sv=_int(f[6], "GGA satellites"),
        hdop=_float(f[7], "GGA HDOP"),
        alt_msl_m=_float(f[8], "GGA altitude"),
        geoid_sep_m=_float(f[10], "GGA geoid separation"),
        dgps_age_s=_float(f[12], "GGA DGPS age"),
    )


def _rmc(talker: str, f: list[str]) -> Rmc:
    _need(f, 11, "RMC")
    if f[1] not in ("A", "V"):
        raise NmeaError("malformed", f"RMC status {f[1]!r} is not A/V")
    return Rmc(
        talker=talker,
        utc_time_s=_time(f[0]),
        valid=f[1] == "A",
        lat_deg=_latlon(f[2], f[3], 2, "RMC latitude"),
        lon_deg=_latlon(f[4], f[5], 3, "RMC longitude"),
        speed_mps=_float(f[6], "RMC speed") * KNOTS_TO_MPS,
        course_deg=_float(f[7], "RMC course"),
        date=_date(f[8]),
        mode=f[11] if len(f) > 11 else "",
    )


def _vtg(talker: str, f: list[str]) -> Vtg:
    _need(f, 8, "VTG")
    knots = _float(f[4], "VTG speed (kn)")
    kmh = _float(f[6], "VTG speed (km/h)")
    return Vtg(
        talker=talker,
        course_deg=_float(f[0], "VTG course"),
        speed_mps=knots * KNOTS_TO_MPS if math.isfinite(knots) else kmh * KMH_TO_MPS,
        mode=f[8] if len(f) > 8 else "",
    )


def _gsa(talker: str, f: list[str]) -> Gsa:
    _need(f, 17, "GSA")
    if f[0] not in ("A", "M"):
        raise NmeaError("malformed", f"GSA mode {f[0]!r} is not A/M")
    dim = _int(f[1], "GSA fix type", default=1)
    if dim not in (1, 2, 3):
        raise NmeaError("malformed", f"GSA fix type {f[1]!r} is not 1/2/3")
    return Gsa(
        talker=talker,
        auto=f[0] == "A",
        fix_dim=dim,
        prns=tuple(_int(p, "GSA PRN") for p in f[2:14] if p != ""),
        pdop=_float(f[14], "GSA PDOP"),
        hdop=_float(f[15], "GSA HDOP"),
        vdop=_float(f[16], "GSA VDOP"),
    )


_DECODERS: dict[str, Callable[[str, list[str]], Sentence]] = {"GGA": _gga, "RMC": _rmc, "VTG": _vtg, "GSA": _gsa}


def decode(line: str | bytes) -> Sentence:
    """One sentence, checked and decoded. Raises :class:`NmeaError`."""
    address, fields = split_frame(line)
    if address == "PMTK001":
        _need(fields, 2, "PMTK001")
        return PmtkAck(command=_int(fields[0], "PMTK001 command"), flag=_int(fields[1], "PMTK001 flag"))
    talker, kind = address[:2], address[2:]
    if len(address) == 5 and talker in POSITION_TALKERS and kind in _DECODERS:
        return _DECODERS[kind](talker, fields)
    return OtherSentence(address=address, fields=tuple(fields))


def parse(line: str | bytes) -> Sentence | None:
    """One sentence, or None for a bad one (missing/wrong checksum, malformed field). Never raises."""
    try:
        return decode(line)
    except NmeaError:
        return None


__all__ = [
    "Gga",
    "Gsa",
    "NmeaError",
    "OtherSentence",
    "PmtkAck",
    "Rmc",
    "Sentence",
    "Vtg",
    "checksum",
    "decode",
    "frame",
    "parse",
]
