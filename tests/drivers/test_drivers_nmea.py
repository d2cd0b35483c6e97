"""NMEA 0183 decoding: drivers.md vectors, a corpus of good and bad sentences, pynmeagps as an oracle."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pynmeagps import NMEAParseError, NMEAReader

from drivers.nmea import (
    KNOTS_TO_MPS,
    Gga,
    Gsa,
    NmeaError,
    OtherSentence,
    PmtkAck,
    Rmc,
    Vtg,
    checksum,
    decode,
    frame,
    parse,
)

DATA = Path(__file__).parent / "data"


def _corpus(name: str) -> list[tuple[str, str]]:
    """(comment, line) pairs of a corpus file."""
    out: list[tuple[str, str]] = []
    why = ""
    for raw in (DATA / name).read_text(encoding="ascii").splitlines():
        if raw.startswith("# "):
            why = raw[2:]
        elif raw and not raw.startswith("#"):
            out.append((why, raw))
    return out


GOOD = _corpus("nmea_good.txt")
BAD = [(why, *line.split(" | ", 1)) for why, line in _corpus("nmea_bad.txt")]


def test_corpus_is_not_empty() -> None:
    assert len(GOOD) >= 20 and len(BAD) >= 20
    assert {k for _, k, _ in BAD} == {"checksum", "malformed"}


def test_gga_vector() -> None:
    s = decode("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47")
    assert isinstance(s, Gga)
    assert s.utc_time_s == 12 * 3600 + 35 * 60 + 19
    assert s.lat_deg == pytest.approx(48.1173) and s.lon_deg == pytest.approx(11.516667, abs=1e-6)
    assert (s.quality, s.num_sv, s.hdop, s.alt_msl_m, s.geoid_sep_m) == (1, 8, 0.9, 545.4, 46.9)
    assert math.isnan(s.dgps_age_s)


def test_rmc_vtg_gsa_vectors() -> None:
    rmc = decode("$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A")
    assert isinstance(rmc, Rmc) and rmc.valid and rmc.date == (1994, 3, 23)
    assert rmc.speed_mps == pytest.approx(22.4 * 0.514444, rel=1e-5) and rmc.course_deg == 84.4
    vtg = decode("$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48")
    assert isinstance(vtg, Vtg) and vtg.course_deg == 54.7 and vtg.speed_mps == pytest.approx(5.5 * KNOTS_TO_MPS)
    gsa = decode("$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*39")
    assert isinstance(gsa, Gsa) and gsa.fix_dim == 3 and gsa.prns == (4, 5, 9, 12, 24)
    assert (gsa.pdop, gsa.hdop, gsa.vdop) == (2.5, 1.3, 2.1)


def test_void_rmc_and_mtk_sentences() -> None:
    rmc = decode("$GPRMC,194812.00,V,,,,,,,290317,,,N*74")
    assert isinstance(rmc, Rmc) and not rmc.valid and math.isnan(rmc.lat_deg) and rmc.mode == "N"
    assert decode("$PMTK001,220,3*30") == PmtkAck(220, 3)
    assert decode("$PMTK011,MTKGPS*08") == OtherSentence("PMTK011", ("MTKGPS",))


def test_talker_change_flips_checksum_by_0x1e() -> None:
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    assert checksum(body) ^ checksum("GN" + body[2:]) == 0x1E
    s = decode(frame("GN" + body[2:]))
    assert isinstance(s, Gga) and s.talker == "GN"


@pytest.mark.parametrize(("why", "line"), GOOD, ids=[w for w, _ in GOOD])
def test_good_corpus_decodes(why: str, line: str) -> None:
    assert parse(line) is not None
    # repr: nan fields compare unequal
    assert repr(parse(line + "\r\n")) == repr(parse(line))
    assert repr(parse(line.encode("ascii") + b"\r\n")) == repr(parse(line))


@pytest.mark.parametrize(("why", "kind", "line"), BAD, ids=[w for w, _, _ in BAD])
def test_bad_corpus_is_refused_with_its_kind(why: str, kind: str, line: str) -> None:
    assert parse(line) is None
    with pytest.raises(NmeaError) as info:
        decode(line)
    assert info.value.kind == kind, str(info.value)


@pytest.mark.parametrize(
    "junk", [b"", b"\x00\xff\xb5b", b"$", b"$*", "$GPGGA,\u00e9*00", b"$GPGGA\xff*00", 12345, None]
)
def test_parse_never_raises(junk: object) -> None:
    assert parse(junk) is None  # type: ignore[arg-type]


@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.binary(max_size=140))
def test_decode_raises_only_nmea_error_on_random_bytes(data: bytes) -> None:
    for line in (data, b"$GPGGA," + data, b"$GPRMC," + data):
        with contextlib.suppress(NmeaError):
            decode(line)
        parse(line)


_FIELD = st.text(alphabet="0123456789.,-NSEWAVMTKnan", max_size=12)


@settings(max_examples=600, deadline=None, derandomize=True)
@given(kind=st.sampled_from(["GPGGA", "GNRMC", "GPVTG", "GNGSA", "PMTK001"]), fields=st.lists(_FIELD, max_size=20))
def test_decode_of_well_framed_random_fields_raises_only_nmea_error(kind: str, fields: list[str]) -> None:
    """Random field contents under a valid checksum reach every field decoder."""
    line = frame(",".join([kind, *fields]))
    try:
        decode(line)
    except NmeaError as exc:
        assert exc.kind == "malformed" or len(line) > 120


def _oracle(line: str) -> object:
    return NMEAReader.parse(line + "\r\n")


@pytest.mark.parametrize(("why", "line"), [g for g in GOOD if g[1][1:6] in ("GPGGA", "GNGGA", "GLGGA")])
def test_gga_fields_agree_with_pynmeagps(why: str, line: str) -> None:
    ours = decode(line)
    ref = _oracle(line)
    assert isinstance(ours, Gga)

    def num(v: object) -> float:
        return math.nan if v in ("", None) else float(v)  # type: ignore[arg-type]

    for mine, theirs in [
        (ours.lat_deg, num(ref.lat)),  # type: ignore[attr-defined]
        (ours.lon_deg, num(ref.lon)),  # type: ignore[attr-defined]
        (ours.alt_msl_m, num(ref.alt)),  # type: ignore[attr-defined]
        (ours.hdop, num(ref.HDOP)),  # type: ignore[attr-defined]
        (float(ours.num_sv), num(ref.numSV) if ref.numSV != "" else 0.0),  # type: ignore[attr-defined]
        (float(ours.quality), num(ref.quality) if ref.quality != "" else 0.0),  # type: ignore[attr-defined]
    ]:
        assert (math.isnan(mine) and math.isnan(theirs)) or mine == pytest.approx(theirs, abs=1e-7)


@pytest.mark.parametrize(("why", "line"), [g for g in GOOD if g[1][3:6] == "RMC"])
def test_rmc_fields_agree_with_pynmeagps(why: str, line: str) -> None:
    ours = decode(line)
    ref = _oracle(line)
    assert isinstance(ours, Rmc)
    assert ours.valid == (ref.status == "A")  # type: ignore[attr-defined]
    if ref.spd != "":  # type: ignore[attr-defined]
        assert ours.speed_mps == pytest.approx(float(ref.spd) * KNOTS_TO_MPS)  # type: ignore[attr-defined]
    if ref.date != "":  # type: ignore[attr-defined]
        d = ref.date  # type: ignore[attr-defined]
        assert ours.date == (d.year, d.month, d.day)


@pytest.mark.parametrize(
    ("why", "kind", "line"),
    [b for b in BAD if b[1] == "checksum" and "lower-case" not in b[0]],
    ids=[b[0] for b in BAD if b[1] == "checksum" and "lower-case" not in b[0]],
)
def test_checksum_verdicts_agree_with_pynmeagps(why: str, kind: str, line: str) -> None:
    """pynmeagps raises on a wrong checksum and returns None for a missing one; both are bad for us.
    (Deliberate difference: pynmeagps accepts lower-case checksum digits, which NMEA 0183 does not.)"""
    try:
        ref = _oracle(line)
    except NMEAParseError:
        ref = None
    assert ref is None


@pytest.mark.parametrize(("why", "line"), GOOD, ids=[w for w, _ in GOOD])
def test_good_checksums_agree_with_pynmeagps(why: str, line: str) -> None:
    """Every good line's checksum is valid for the oracle too (its parse does not raise on it)."""
    try:
        _oracle(line)
    except NMEAParseError as exc:
        assert "checksum" not in str(exc).lower(), exc
