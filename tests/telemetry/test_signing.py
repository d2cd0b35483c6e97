"""MAVLink 2 signing: outgoing packets signed, unsigned changes ignored and counted, signed accepted."""

from __future__ import annotations

import hashlib
import time
from typing import Any

import pytest

from hilnav.telemetry.config import MavlinkConfig
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.signing import NEW_STREAM_LIMIT, SigningState, signing_timestamp

SYS, COMP = 3, 191
KEY = hashlib.sha256(b"hilnav test key").digest()


def signed_cfg() -> MavlinkConfig:
    return MavlinkConfig(system_id=SYS, signing_passphrase="hilnav test key")


def param_set(value: float) -> Any:
    return m.MAVLink_param_set_message(SYS, COMP, b"SR_ALTITUDE_HZ", value, m.MAV_PARAM_TYPE_REAL32)


def test_outgoing_packets_are_signed_with_the_key(rig: Any, gcs_cls: Any, pick: Any) -> None:
    r = rig(signed_cfg(), gcs=gcs_cls(key=KEY))
    r.now_s += 0.01
    r.comp.tick(r.now_s)
    assert len(r.transport.outbox) == 1  # the tick's messages leave in one write
    packets = split_frames(r.transport.outbox[0])
    assert len(packets) >= 2 and all(p[0] == 0xFD and p[2] & 0x01 for p in packets)  # MAVLink 2, IFLAG_SIGNED
    out = r.gcs.parse(packets)
    assert len(out) == len(packets) and all(msg._signed for msg in out)  # verified with the same key


def split_frames(buf: bytes) -> list[bytes]:
    """The MAVLink 2 frames one after another in ``buf``: header 10, payload, CRC 2, signature 13."""
    out = []
    while buf:
        assert buf[0] == 0xFD, buf[:12]
        n = 10 + buf[1] + 2 + (13 if buf[2] & 0x01 else 0)
        out.append(buf[:n])
        buf = buf[n:]
    return out


def test_unsigned_param_set_and_command_ignored_and_counted(rig: Any, pick: Any) -> None:
    r = rig(signed_cfg())  # the default Gcs has no key
    r.send(param_set(5.0))
    r.send(m.MAVLink_command_long_message(SYS, COMP, 511, 0, 141, 1e6, 0, 0, 0, 0, 0))
    out = r.tick()
    assert pick(out, "PARAM_VALUE") == [] and pick(out, "COMMAND_ACK") == []
    assert r.comp.rate_hz("altitude") == 20.0
    assert r.comp.counters["unsigned_rejected"] == 2
    # an unsigned read is not answered either: only RADIO_STATUS is accepted unsigned (no reflector)
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"SR_ALTITUDE_HZ", -1))
    assert pick(r.tick(), "PARAM_VALUE") == []
    assert r.comp.counters["unsigned_rejected"] == 3


def test_signed_param_set_accepted(rig: Any, gcs_cls: Any, pick: Any) -> None:
    r = rig(signed_cfg(), gcs=gcs_cls(key=KEY))
    r.send(param_set(5.0))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert pv.param_value == 5.0 and r.comp.rate_hz("altitude") == 5.0
    assert r.comp.counters["unsigned_rejected"] == 0 and r.comp.counters["bad_signature"] == 0


def test_wrong_key_and_replay_rejected(rig: Any, gcs_cls: Any, pick: Any) -> None:
    r = rig(signed_cfg(), gcs=gcs_cls(key=hashlib.sha256(b"other").digest()))
    r.send(param_set(5.0))
    assert pick(r.tick(), "PARAM_VALUE") == []
    assert r.comp.counters["bad_signature"] == 1 and r.comp.counters["unsigned_rejected"] == 0
    good = gcs_cls(key=KEY)
    packet = good.pack(param_set(7.0))
    r.transport.inbox.append(packet)
    r.tick()
    assert r.comp.rate_hz("altitude") == 7.0
    r.comp.set_rate_hz("altitude", 20.0)
    r.transport.inbox.append(packet)  # the same packet again: its timestamp is not newer
    r.tick()
    assert r.comp.rate_hz("altitude") == 20.0
    assert r.comp.counters["bad_signature"] == 2


def test_forged_future_timestamp_does_not_lock_out_the_real_sender(rig: Any, gcs_cls: Any) -> None:
    r = rig(signed_cfg())
    forger = gcs_cls(key=hashlib.sha256(b"not the key").digest())
    forger.mav.signing.link_id = 7  # same stream as the real ground station
    forger.mav.signing.timestamp = signing_timestamp(time.time()) + 10**12
    r.transport.inbox.append(forger.pack(param_set(1.0)))
    r.tick()
    real = gcs_cls(key=KEY)
    r.transport.inbox.append(real.pack(param_set(9.0)))
    r.tick()
    assert r.comp.rate_hz("altitude") == 9.0


def test_stale_new_stream_rejected_and_own_timestamp_follows_wall_clock(rig: Any, gcs_cls: Any) -> None:
    wall = [1.9e9]
    r = rig(signed_cfg())
    r.comp = type(r.comp)(signed_cfg(), [], clock=lambda: r.now_s, wall_clock=lambda: wall[0],
                          opener=lambda url: r.transport)
    r.comp.open()
    old = gcs_cls(key=KEY)
    old.mav.signing.timestamp = signing_timestamp(wall[0]) - NEW_STREAM_LIMIT - 100
    r.transport.inbox.append(old.pack(param_set(4.0)))
    r.tick()
    assert r.comp.rate_hz("altitude") == 20.0 and r.comp.counters["bad_signature"] == 1
    # after an idle hour the outgoing timestamp is lifted to the wall clock, not left behind
    wall[0] += 3600.0
    r.tick()
    assert r.comp.links[0].mav.signing.timestamp >= signing_timestamp(wall[0])


def test_signing_mavlink_rejects_short_keys() -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        SigningState(b"short", 0, time.time())
