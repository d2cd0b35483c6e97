"""drivers.mtk: the PMTK sentences against pynmeagps (an independent checksum), their ranges, and the baud a
sentence load needs."""

from __future__ import annotations

import pytest
from pynmeagps import NMEAReader

from drivers import mtk


def fields(sentence: str) -> list[str]:
    msg = NMEAReader.parse(sentence.encode("ascii") + b"\r\n", validate=1)  # raises on a wrong checksum
    assert (msg.talker, msg.msgID) == ("P", sentence[2:8])
    return sentence[1 : sentence.index("*")].split(",")


def test_set_rate_writes_the_fix_interval_in_ms() -> None:
    assert mtk.set_rate(10.0) == "$PMTK220,100*2F"  # the sentence the MTK manual gives for 10 Hz
    assert fields(mtk.set_rate(5.0)) == ["PMTK220", "200"]
    assert fields(mtk.set_rate(0.5)) == ["PMTK220", "2000"]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), 11.0])
def test_set_rate_refuses_what_the_chip_cannot(bad: float) -> None:
    with pytest.raises(ValueError, match="MTK rate_hz"):
        mtk.set_rate(bad)


def test_set_baud_accepts_only_the_receivers_rates() -> None:
    assert fields(mtk.set_baud(115200)) == ["PMTK251", "115200"]
    with pytest.raises(ValueError, match="MTK baud rate 12345"):
        mtk.set_baud(12345)


def test_set_output_lays_out_the_19_fields() -> None:
    f = fields(mtk.set_output())
    assert f[0] == "PMTK314" and len(f) == 20
    assert dict(zip(mtk.OUTPUT_FIELDS, map(int, f[1:7]), strict=True)) == {
        "GLL": 0, "RMC": 1, "VTG": 1, "GGA": 1, "GSA": 1, "GSV": 0}
    assert f[7:] == ["0"] * 13
    assert fields(mtk.set_output(gga=5, rmc=0, vtg=0, gsa=0))[1:7] == ["0", "0", "0", "5", "0", "0"]
    with pytest.raises(ValueError, match=r"PMTK314 rates must be 0\.\.5"):
        mtk.set_output(gga=6)


def test_required_baud_keeps_a_quarter_of_headroom() -> None:
    # GGA + RMC + VTG + GSA is about 300 characters: 10 Hz needs 30 000 Bd, with headroom 37 500 -> 38 400
    assert mtk.required_baud(300, 10.0) == 38400
    assert mtk.required_baud(72, 1.0) == 4800
    assert mtk.required_baud(3000, 3.0) == 115200
    with pytest.raises(ValueError, match="exceed 115200 baud"):
        mtk.required_baud(3000, 10.0)
