"""UBX framing and NAV-PVT decoding against pyubx2; the mixed NMEA/UBX stream framer."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyubx2 import GET, POLL, SET, UBXMessage, UBXReader

from drivers import ubx
from drivers.gps import StreamFramer, nav_pvt_fix
from hilnav.samples import FIX_2D, FIX_3D, FIX_NONE

GGA = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"


def _pvt(**kw: object) -> bytes:
    fields: dict[str, object] = dict(
        iTOW=123000, fixType=3, gnssFixOk=1, numSV=12, lon=11.5166667, lat=48.1173, height=592000,
        hMSL=545400, hAcc=1500, vAcc=2500, velN=1000, velE=-2000, velD=-350, sAcc=120, pDOP=1.5,
    )  # fmt: skip
    fields.update(kw)
    return UBXMessage("NAV", "NAV-PVT", GET, **fields).serialize()  # type: ignore[no-any-return]


def test_poll_and_cfg_frames_match_pyubx2() -> None:
    assert ubx.poll_nav_pvt() == bytes.fromhex("b562010700000819")
    assert ubx.poll_nav_pvt() == UBXMessage("NAV", "NAV-PVT", POLL).serialize()
    ours = ubx.cfg_msg_rate(ubx.CLS_NAV, ubx.ID_NAV_PVT, 1)
    parsed = UBXReader.parse(ours, msgmode=SET)
    assert parsed.identity == "CFG-MSG" and (parsed.msgClass, parsed.msgID) == (1, 7)


def test_encode_roundtrips_through_pyubx2() -> None:
    frame = ubx.encode(ubx.CLS_NAV, ubx.ID_NAV_PVT, _pvt()[6:-2])
    assert frame == _pvt()


def test_nav_pvt_decodes_as_pyubx2() -> None:
    raw = _pvt()
    ref = UBXReader.parse(raw)
    p = ubx.decode_nav_pvt(raw[6:-2])
    assert p.itow_ms == ref.iTOW if isinstance(ref.iTOW, int) else True
    assert p.lat_deg == pytest.approx(ref.lat, abs=1e-7) and p.lon_deg == pytest.approx(ref.lon, abs=1e-7)
    assert p.alt_msl_m == pytest.approx(ref.hMSL / 1000) and p.height_m == pytest.approx(ref.height / 1000)
    assert (p.vn_mps, p.ve_mps, p.vd_mps) == pytest.approx((1.0, -2.0, -0.35))
    assert (p.h_acc_m, p.v_acc_m, p.s_acc_mps) == pytest.approx((1.5, 2.5, 0.12))
    assert p.fix_type == 3 and p.gnss_fix_ok and p.num_sv == 12 and p.pdop == pytest.approx(1.5)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    vel=st.tuples(*[st.integers(-50_000, 50_000)] * 3),
    hmsl=st.integers(-400_000, 9_000_000),
    vacc=st.integers(0, 100_000),
)
def test_nav_pvt_fields_agree_with_pyubx2_property(vel: tuple[int, int, int], hmsl: int, vacc: int) -> None:
    raw = _pvt(velN=vel[0], velE=vel[1], velD=vel[2], hMSL=hmsl, vAcc=vacc)
    ref = UBXReader.parse(raw)
    p = ubx.decode_nav_pvt(raw[6:-2])
    assert (p.vn_mps, p.ve_mps, p.vd_mps) == pytest.approx((ref.velN / 1e3, ref.velE / 1e3, ref.velD / 1e3))
    assert p.alt_msl_m == pytest.approx(ref.hMSL / 1e3) and p.v_acc_m == pytest.approx(ref.vAcc / 1e3)


def test_nav_pvt_wrong_length_refused() -> None:
    with pytest.raises(ValueError, match="92"):
        ubx.decode_nav_pvt(b"\x00" * 90)


@pytest.mark.parametrize(
    ("fix_type", "ok", "expect"), [(3, 1, FIX_3D), (4, 1, FIX_3D), (2, 1, FIX_2D), (3, 0, FIX_NONE), (5, 1, FIX_NONE)]
)
def test_nav_pvt_fix_mapping(fix_type: int, ok: int, expect: int) -> None:
    p = ubx.decode_nav_pvt(_pvt(fixType=fix_type, gnssFixOk=ok)[6:-2])
    fix = nav_pvt_fix(p, 5.0)
    assert fix.fix_type == expect and fix.t_s == 5.0
    assert fix.vz_down_mps == pytest.approx(-0.35) and fix.vz_std_mps == pytest.approx(0.12)
    assert fix.alt_std_m == pytest.approx(2.5) and math.isnan(fix.hdop)


def test_framer_splits_mixed_stream_and_counts_garbage() -> None:
    f = StreamFramer()
    stream = b"\x00\x13" + GGA + _pvt() + b"xyz" + GGA
    items = f.feed(stream)
    assert [k for k, _ in items] == ["nmea", "ubx", "nmea"]
    assert items[0][1] == GGA and items[1][1][:2] == (1, 7) and len(items[1][1][2]) == 92
    assert f.bytes_garbage == 5


def test_framer_handles_any_split_of_the_stream() -> None:
    stream = GGA + _pvt() + GGA
    whole = StreamFramer().feed(stream)
    for cut in range(1, len(stream)):
        f = StreamFramer()
        assert f.feed(stream[:cut]) + f.feed(stream[cut:]) == whole, cut
        assert f.bytes_garbage == 0


def test_framer_cuts_a_truncated_sentence_at_the_next_start() -> None:
    f = StreamFramer()
    items = f.feed(GGA[:30] + GGA)
    assert [i for _, i in items] == [GGA[:30], GGA]


def test_framer_rejects_corrupt_ubx_and_resyncs() -> None:
    bad = bytearray(_pvt())
    bad[40] ^= 0xFF
    f = StreamFramer()
    items = f.feed(bytes(bad) + _pvt())
    assert [k for k, _ in items] == ["ubx"]
    assert f.ubx_checksum_errors == 1


def test_framer_oversize_line_is_handed_on_for_rejection() -> None:
    f = StreamFramer()
    items = f.feed(b"$" + b"A" * 300)
    assert items and all(len(i) <= 122 for _, i in items)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=600), st.integers(1, 50))
def test_framer_never_raises_and_recovers_after_garbage(junk: bytes, chunk: int) -> None:
    f = StreamFramer()
    stream = junk + b"\r\n" + GGA + _pvt()
    items = []
    for i in range(0, len(stream), chunk):
        items.extend(f.feed(stream[i : i + chunk]))
    if b"\xb5" not in junk:
        # junk without a UBX sync cannot swallow what follows: a '$' in it costs only its own line
        assert ("nmea", GGA) in items
        assert [k for k, _ in items][-1] == "ubx"
        assert f.bytes_garbage <= len(junk)
