"""hilnav.telemetry.floodbench: what each flood sends, and the counters it reads from the service's log. The
measurement itself (2 minutes of real time) is ``hilnav bench --what flood``, not a test."""

from __future__ import annotations

import random

import pytest

from hilnav.telemetry.floodbench import KINDS, _flood_datagrams, _mavlink_counters
from hilnav.telemetry.mav import mavlink


def parsed(data: bytes) -> list[object]:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(data) or []


@pytest.mark.parametrize("kind", KINDS)
def test_each_flood_kind_sends_what_it_says(kind: str) -> None:
    rounds = _flood_datagrams(kind, random.Random(1))
    msgs = [parsed(data) for _, data in rounds]
    if kind == "packed":  # datagrams packed full of COMMAND_LONGs, up to a 60 kB one
        assert all(m and all(x.get_type() == "COMMAND_LONG" for x in m) for m in msgs)
        assert max(len(d) for _, d in rounds) > 50_000
    elif kind == "garbage":
        assert len(rounds) == 64 and all(1 <= len(d) <= 280 for _, d in rounds)
    elif kind == "half":
        assert msgs == [[]] and rounds[0][1]  # half a packet: bytes, no message
    elif kind == "empty":
        assert rounds == [(0, b"")]
    else:  # 40 sources, one heartbeat each, from 40 system ids
        assert [who for who, _ in rounds] == list(range(40))
        assert sorted(m[0].get_srcSystem() for m in msgs) == list(range(100, 140))  # type: ignore[attr-defined]


def test_the_counters_come_from_the_last_counters_line() -> None:
    log = ("hilnav: started\n"
           "hilnav: counters: {'mavlink': {'input_dropped': 3, 'bad_crc': 0}, 'i2c': {}}\n"
           "hilnav: counters: {'mavlink': {'input_dropped': 12, 'bad_crc': 1}}\n")
    assert _mavlink_counters(log) == {"input_dropped": 12, "bad_crc": 1}  # zeros left out
    assert _mavlink_counters("hilnav: counters: {not python\n") == {} and _mavlink_counters("") == {}
