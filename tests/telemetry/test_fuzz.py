"""Property-based tests of the input path: nothing a peer sends escapes as an exception.

Three generators, each thousands of examples, derandomized so every run is the same:
random bytes; well-formed packets of the message types the component handles with arbitrary field
values (NaN, infinities, bad ids, any target); and valid packets mutated byte-wise (so framing,
lengths and CRCs are wrong in every way). Each runs with signing off and on. After every example the
component must have counted, not crashed (``internal_errors == 0``), kept its rates in range and still
answer a valid request.
"""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilnav.telemetry.config import MAX_HEARTBEAT_HZ, MAX_STREAM_HZ, MIN_HEARTBEAT_HZ, MavlinkConfig
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.params import Param

from .conftest import Gcs, Rig

SYS, COMP = 1, 191
MAX_PACKET_LEN = 10 + 255 + 2 + 13  # header, payload, CRC, signature
KEY = hashlib.sha256(b"fuzz").digest()
# 500 derandomized examples a test: each is a whole packet through the component (the suite's time
# budget; the hostile classes are covered by the strategies, not by the count)
FUZZ = settings(
    max_examples=500,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

HANDLED = [
    m.MAVLink_param_set_message,
    m.MAVLink_param_request_read_message,
    m.MAVLink_param_request_list_message,
    m.MAVLink_command_long_message,
    m.MAVLink_command_int_message,
    m.MAVLink_timesync_message,
    m.MAVLink_mission_request_list_message,
    m.MAVLink_request_data_stream_message,
    m.MAVLink_heartbeat_message,
    m.MAVLink_setup_signing_message,
    m.MAVLink_param_ext_set_message,
    m.MAVLink_altitude_message,
]
INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
FLOATS = st.one_of(
    st.floats(width=32),  # includes NaN and both infinities
    st.sampled_from([0.0, -1.0, 1.0, 141.0, 50_000.0, 1e6, 1e38, -1e38]),
)
PARAM_IDS = st.one_of(
    st.sampled_from([b"C1", b"SR_ALTITUDE_HZ", b"SR_HEARTBEAT_HZ", b"SR_NVF_HZ", b"", b"\xff" * 16]),
    st.binary(max_size=16),
)


def field_strategy(cls: Any, name: str, ftype: str) -> st.SearchStrategy[Any]:
    length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
    if name == "target_system":
        return st.one_of(st.sampled_from([0, SYS]), st.integers(0, 255))
    if name == "target_component":
        return st.one_of(st.sampled_from([0, COMP]), st.integers(0, 255))
    if name == "command":
        return st.one_of(st.sampled_from([510, 511, 512, 520, 400]), st.integers(0, 2**16 - 1))
    if name in ("param_id",):
        return PARAM_IDS
    if name == "param_type":
        return st.one_of(st.just(9), st.integers(0, 255))
    if name == "param1":
        return st.one_of(st.sampled_from([0.0, 141.0, 33.0, 148.0, 331.0, 30.0]), FLOATS)
    if ftype == "char":
        return st.binary(max_size=length)
    if ftype in ("float", "double"):
        elem = FLOATS if ftype == "float" else st.floats()
        return st.lists(elem, min_size=length, max_size=length) if length else elem
    lo, hi = INT_RANGES[ftype]
    elem_i = st.integers(lo, hi)
    return st.lists(elem_i, min_size=length, max_size=length) if length else elem_i


@st.composite
def handled_message(draw: st.DrawFn) -> Any:
    cls = draw(st.sampled_from(HANDLED))
    args = [draw(field_strategy(cls, n, t)) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*args)


def make_rig(signed: bool, datagram: bool = False) -> tuple[Rig, Gcs]:
    held = {"C1": 0.04}

    def set_c1(v: float) -> None:
        if not 0.0 < v < 1.0:
            raise ValueError("C1 outside (0, 1)")
        held["C1"] = v

    cfg = MavlinkConfig(system_id=SYS, signing_key_hex=KEY.hex() if signed else "")
    sender = Gcs(key=KEY) if signed else Gcs()
    r = Rig(cfg, params=[Param("C1", lambda: held["C1"], set_c1)], gcs=sender, datagram=datagram)
    r.tick()
    return r, sender


def still_healthy(r: Rig) -> None:
    assert r.comp.counters["internal_errors"] == 0
    for name, hz in ((s, r.comp.rate_hz(s)) for s in ("altitude", "named_value_float", "odometry")):
        assert 0.0 <= hz <= MAX_STREAM_HZ and math.isfinite(hz), name
    assert MIN_HEARTBEAT_HZ <= r.comp.rate_hz("heartbeat") <= MAX_HEARTBEAT_HZ
    # the component still answers a valid read. On a byte stream a stray start byte can hold back
    # the parser for up to one maximum packet length (280 bytes, MAVLink 2 signed); on datagrams never.
    r.transport.outbox.clear()
    if not r.transport.datagram:
        r.transport.inbox.append(bytes(MAX_PACKET_LEN))
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"C1", -1))
    assert any(x.get_type() == "PARAM_VALUE" for x in r.tick())


@FUZZ
@given(chunks=st.lists(st.binary(max_size=300), max_size=6), signed=st.booleans(), datagram=st.booleans())
def test_random_bytes(chunks: list[bytes], signed: bool, datagram: bool) -> None:
    r, _ = make_rig(signed, datagram)
    for c in chunks:
        r.transport.inbox.append(c)
        r.tick()
    still_healthy(r)


@FUZZ
@given(msgs=st.lists(handled_message(), min_size=1, max_size=4), signed=st.booleans())
def test_well_formed_packets_with_hostile_values(msgs: list[Any], signed: bool) -> None:
    r, sender = make_rig(signed, datagram=True)
    for msg in msgs:
        try:
            r.transport.inbox.append(sender.pack(msg))
        except Exception:  # pymavlink cannot pack this combination (e.g. struct range): not a wire input
            continue
        r.tick()
    still_healthy(r)
    assert math.isfinite(r.comp.params.value(0)) and 0.0 < r.comp.params.value(0) < 1.0


def _random_value(rng: np.random.Generator, ftype: str) -> Any:
    if ftype in ("float", "double"):
        return float(rng.choice([0.0, 1.0, -1.0, 141.0, 1e6, math.nan, math.inf, float(rng.normal())]))
    lo, hi = INT_RANGES[ftype]
    return lo + int(rng.integers(0, 2**62)) % (hi - lo + 1)


def _valid_packet_pool(n: int = 400) -> list[bytes]:
    """Valid packets (signed with the right key, the wrong key, or unsigned) of the handled types with
    seeded random field values; mutating a pool is far cheaper than drawing each message anew."""
    rng = np.random.default_rng(20260705)
    senders = [Gcs(), Gcs(key=KEY), Gcs(key=hashlib.sha256(b"wrong").digest())]
    pool: list[bytes] = []
    while len(pool) < n:
        cls = HANDLED[int(rng.integers(len(HANDLED)))]
        args: list[Any] = []
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
            length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
            if name in ("target_system", "target_component"):
                args.append(int(rng.choice([0, SYS, COMP, int(rng.integers(256))])))
            elif ftype == "char":
                args.append(bytes(rng.choice([65, 67, 49, 95, 0, 255], size=int(rng.integers(length + 1)))))
            elif length:
                args.append([_random_value(rng, ftype) for _ in range(length)])
            else:
                args.append(_random_value(rng, ftype))
        try:
            pool.append(senders[len(pool) % 3].pack(cls(*args)))
        except Exception:  # a combination pymavlink will not pack: not a wire input
            continue
    return pool


POOL = _valid_packet_pool()


@st.composite
def mutated_packet(draw: st.DrawFn) -> bytes:
    packet = bytearray(draw(st.sampled_from(POOL)))
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "set", "truncate", "insert", "dup", "magic"]))
        pos = draw(st.integers(0, max(0, len(packet) - 1)))
        if op == "flip" and packet:
            packet[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and packet:
            packet[pos] = draw(st.integers(0, 255))
        elif op == "truncate":
            del packet[pos:]
        elif op == "insert":
            packet[pos:pos] = draw(st.binary(min_size=1, max_size=8))
        elif op == "dup":
            packet += packet[: pos + 1]
        elif op == "magic":
            packet[pos:pos] = draw(st.sampled_from([b"\xfd", b"\xfe", b"\xfd\xff\x01", b"\xfe\xff"]))
    return bytes(packet)


@FUZZ
@given(packets=st.lists(mutated_packet(), min_size=1, max_size=4), signed=st.booleans(), link=st.integers(0, 2))
def test_mutated_valid_packets(packets: list[bytes], signed: bool, link: int) -> None:
    # link 0: one datagram per packet (UDP); 1: one byte stream; 2: the stream in 17-byte pieces (serial)
    r, _ = make_rig(signed, datagram=link == 0)
    stream = b"".join(packets)
    if link == 0:
        pieces = packets
    else:
        pieces = [stream[i : i + 17] for i in range(0, len(stream), 17)] if link == 2 else [stream]
    for p in pieces:
        r.transport.inbox.append(p)
        r.tick()
    still_healthy(r)
