"""One tick's messages leave each link in one write (a datagram, a serial write), never over BATCH_MAX_B."""

from __future__ import annotations

from typing import Any

from hilnav.telemetry.config import MavlinkConfig, StreamRates
from hilnav.telemetry.links import BATCH_MAX_B


def test_a_tick_writes_its_messages_once_per_link(rig: Any, sol: Any, pick: Any) -> None:
    r = rig(MavlinkConfig(system_id=1), datagram=True)
    r.comp.publish(sol(t_s=0.05))
    r.now_s = 0.05
    r.comp.tick(r.now_s)
    assert len(r.transport.outbox) == 1
    out = r.gcs.parse(r.transport.outbox)
    kinds = {msg.get_type() for msg in out}
    assert {"HEARTBEAT", "SYS_STATUS", "ALTITUDE", "LOCAL_POSITION_NED"} <= kinds
    assert r.comp.counters["sent"] == len(out)  # counted per message, not per write


def test_a_batch_over_the_mtu_is_split_and_nothing_is_lost(rig: Any) -> None:
    r = rig(MavlinkConfig(system_id=1), datagram=True)
    link = r.comp.links[0]
    packets = [bytes([0xFD, 25]) + bytes([i]) * 35 for i in range(60)]  # 37 bytes, like a PARAM_VALUE
    link.begin_batch()
    for p in packets:
        link.write(p)
    link.flush()
    writes = r.transport.outbox
    assert len(writes) == -(-60 * 37 // (BATCH_MAX_B // 37 * 37))  # as few as fit, each one whole packets
    assert all(len(w) <= BATCH_MAX_B and len(w) % 37 == 0 for w in writes)
    assert b"".join(writes) == b"".join(packets)
    assert r.comp.counters["sent"] == 60


def test_a_refused_write_drops_every_message_it_held(rig: Any, sol: Any) -> None:
    r = rig(MavlinkConfig(system_id=1, rates=StreamRates(estimator_status=0.0, named_value_float=0.0)))
    r.transport.accept = False  # the kernel's buffer is full: the whole write is dropped
    r.comp.publish(sol(t_s=0.05))
    r.comp.tick(0.05)
    assert r.comp.counters["sent"] == 0
    assert r.comp.counters["dropped"] == 4  # HEARTBEAT, SYS_STATUS, ALTITUDE, LOCAL_POSITION_NED


def test_a_link_that_fails_mid_batch_counts_what_it_held_as_dropped(rig: Any, sol: Any) -> None:
    r = rig(MavlinkConfig(system_id=1))
    link = r.comp.links[0]
    link.begin_batch()
    link.write(b"\xfd" + bytes(20))
    link.write(b"\xfd" + bytes(20))
    link.fail(1.0, OSError("gone"))
    link.flush()
    assert r.comp.counters["dropped"] == 2 and r.comp.counters["sent"] == 0
    assert r.transport.outbox == []
