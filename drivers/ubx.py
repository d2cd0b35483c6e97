"""u-blox UBX protocol: frame checksum, NAV-PVT decoding, the few messages we send.

Frame (u-blox 8/M8 interface description §32.2): ``B5 62 class id length(LE u16) payload CK_A CK_B``,
the checksum an 8-bit Fletcher sum over class, id, length and payload. NAV-PVT (0x01 0x07, 92 bytes,
little-endian) is the one navigation message we use: it is the only common receiver output with a
vertical velocity (velD) and its accuracies (vAcc, sAcc), which standard NMEA does not carry.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

SYNC = b"\xb5\x62"
CLS_NAV = 0x01
ID_NAV_PVT = 0x07
CLS_CFG = 0x06
ID_CFG_MSG = 0x01
NAV_PVT_LEN = 92
#: the largest payload we are prepared to buffer; anything longer is a false sync in garbage
MAX_PAYLOAD = 1024

# iTOW U4, year U2, month..sec U1x5, valid X1, tAcc U4, nano I4, fixType U1, flags X1, flags2 X1,
# numSV U1, lon I4, lat I4, height I4, hMSL I4, hAcc U4, vAcc U4, velN I4, velE I4, velD I4,
# gSpeed I4, headMot I4, sAcc U4, headAcc U4, pDOP U2 (offsets as reference/drivers.md §3)
_NAV_PVT = struct.Struct("<IHBBBBBBIiBBBBiiiiIIiiiiiIIH")


def fletcher8(data: bytes) -> tuple[int, int]:
    """(CK_A, CK_B) over class, id, length and payload."""
    a = b = 0
    for byte in data:
        a = (a + byte) & 0xFF
        b = (b + a) & 0xFF
    return a, b


def encode(cls: int, msg_id: int, payload: bytes = b"") -> bytes:
    """One UBX frame."""
    body = bytes([cls, msg_id]) + struct.pack("<H", len(payload)) + payload
    ck_a, ck_b = fletcher8(body)
    return SYNC + body + bytes([ck_a, ck_b])


def poll_nav_pvt() -> bytes:
    """The NAV-PVT poll request (an empty payload), ``B5 62 01 07 00 00 08 19``."""
    return encode(CLS_NAV, ID_NAV_PVT)


def cfg_msg_rate(cls: int, msg_id: int, rate: int) -> bytes:
    """CFG-MSG, short form: output message ``cls/msg_id`` every ``rate`` epochs on the current port."""
    if not 0 <= rate <= 255:
        raise ValueError(f"UBX CFG-MSG rate must be 0..255 epochs, got {rate}")
    return encode(CLS_CFG, ID_CFG_MSG, bytes([cls, msg_id, rate]))


@dataclass(frozen=True, slots=True)
class NavPvt:
    """NAV-PVT in SI units."""

    itow_ms: int
    fix_type: int  # 0 none, 1 dead reckoning, 2 2-D, 3 3-D, 4 GNSS + DR, 5 time only
    gnss_fix_ok: bool
    num_sv: int
    lat_deg: float
    lon_deg: float
    height_m: float  # above the ellipsoid
    alt_msl_m: float
    h_acc_m: float
    v_acc_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    s_acc_mps: float
    pdop: float


def decode_nav_pvt(payload: bytes) -> NavPvt:
    """Decode a NAV-PVT payload; ValueError if it is not 92 bytes."""
    if len(payload) != NAV_PVT_LEN:
        raise ValueError(f"NAV-PVT payload is {len(payload)} bytes, expected {NAV_PVT_LEN}")
    f = _NAV_PVT.unpack_from(payload)
    (itow, _y, _mo, _d, _h, _mi, _s, _valid, _tacc, _nano, fix_type, flags, _flags2, num_sv,
     lon, lat, height, hmsl, hacc, vacc, veln, vele, veld, _gspeed, _headmot, sacc, _headacc, pdop) = f  # fmt: skip
    return NavPvt(
        itow_ms=itow,
        fix_type=fix_type,
        gnss_fix_ok=bool(flags & 0x01),
        num_sv=num_sv,
        lat_deg=lat * 1e-7,
        lon_deg=lon * 1e-7,
        height_m=height * 1e-3,
        alt_msl_m=hmsl * 1e-3,
        h_acc_m=hacc * 1e-3,
        v_acc_m=vacc * 1e-3,
        vn_mps=veln * 1e-3,
        ve_mps=vele * 1e-3,
        vd_mps=veld * 1e-3,
        s_acc_mps=sacc * 1e-3,
        pdop=pdop * 0.01,
    )


__all__ = ["NavPvt", "cfg_msg_rate", "decode_nav_pvt", "encode", "fletcher8", "poll_nav_pvt"]
