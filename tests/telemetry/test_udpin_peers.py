"""udpin on 127.0.0.1: peers only after a valid packet, configured ground stations never evicted, an
allow-list, oversize datagrams dropped, and the work of one poll bounded."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from typing import Any

import pytest

from hilnav.telemetry.budget import SHARED
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.config import MavlinkConfig
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.receive import REPLY_BURST
from tests.netwait import wait_readable
from tests.telemetry.test_links import recv_all


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sock(addr: str = "127.0.0.1") -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((addr, 0))
    return s


@pytest.fixture
def sockets() -> Iterator[list[socket.socket]]:
    made: list[socket.socket] = []
    yield made
    for s in made:
        s.close()


def component(**kw: Any) -> tuple[MavlinkComponent, int, list[float]]:
    port = free_port()
    now = [0.0]
    comp = MavlinkComponent(MavlinkConfig(system_id=1, outputs=[f"udpin:127.0.0.1:{port}"], **kw), [], lambda: now[0])
    comp.open()
    return comp, port, now


def settle(comp: MavlinkComponent, now: list[float], ticks: int = 3) -> None:
    for _ in range(ticks):
        wait_readable(comp.filenos(), 0.01)  # the datagrams sent are in the component's socket
        now[0] += 0.01
        comp.tick(now[0])


HB = m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_garbage_never_makes_a_peer_and_cannot_evict_the_ground_station(sockets: Any, gcs_cls: Any) -> None:
    comp, port, now = component()
    try:
        gcs = sock()
        sockets.append(gcs)
        gcs.sendto(gcs_cls().pack(HB), ("127.0.0.1", port))
        settle(comp, now)
        attackers = [sock() for _ in range(12)]
        sockets.extend(attackers)
        for a in attackers:
            a.sendto(b"\xfe\x09garbage that is not mavlink", ("127.0.0.1", port))
        settle(comp, now)
        recv_all(gcs, 0.05)
        now[0] += 1.1  # heartbeat due
        comp.tick(now[0])
        assert any(x.get_type() == "HEARTBEAT" for x in gcs_cls().parse(recv_all(gcs)))
        for a in attackers:
            a.setblocking(False)
            with pytest.raises(BlockingIOError):
                a.recv(65535)
        assert comp.links[0].transport.peers == [gcs.getsockname()]  # type: ignore[union-attr]
    finally:
        comp.close()


def test_configured_ground_station_streams_at_once_and_is_never_evicted(sockets: Any, gcs_cls: Any) -> None:
    station = sock()
    sockets.append(station)
    host, sport = station.getsockname()
    comp, port, now = component(ground_stations=[f"{host}:{sport}"])
    try:
        comp.tick(0.0)
        assert any(x.get_type() == "HEARTBEAT" for x in gcs_cls().parse(recv_all(station)))
        others = [sock() for _ in range(10)]  # valid peers, more than the 8 admitted places
        sockets.extend(others)
        for o in others:
            o.sendto(gcs_cls().pack(HB), ("127.0.0.1", port))
        settle(comp, now)
        peers = comp.links[0].transport.peers  # type: ignore[union-attr]
        assert peers[0] == (host, sport) and len(peers) == 9
        assert comp.counters["peers_evicted"] == 2
    finally:
        comp.close()


def test_allow_from_refuses_other_senders(sockets: Any, gcs_cls: Any) -> None:
    comp, port, now = component(allow_from=["127.0.0.1"])
    try:
        try:
            stranger = sock("127.0.0.2")
        except OSError:
            pytest.skip("no 127.0.0.2 on this host's loopback")
        sockets.append(stranger)
        stranger.sendto(gcs_cls().pack(HB), ("127.0.0.1", port))
        settle(comp, now)
        assert comp.counters["peer_refused"] == 1 and comp.counters["received"] == 0
    finally:
        comp.close()


def test_oversize_datagram_and_a_packed_flood_are_bounded(sockets: Any, gcs_cls: Any) -> None:
    comp, port, now = component()
    try:
        s = sock()
        sockets.append(s)
        g = gcs_cls()
        cmd = m.MAVLink_command_long_message(1, 191, 31000, 0, 0, 0, 0, 0, 0, 0, 0)  # unknown: UNSUPPORTED
        one = g.pack(cmd)
        s.sendto(one * (60000 // len(one)), ("127.0.0.1", port))  # a 60 KB datagram of COMMAND_LONGs
        settle(comp, now, 2)
        assert comp.counters["oversize_datagrams"] == 1 and comp.counters["received"] == 0
        packed = b"".join(g.pack(cmd) for _ in range(4000 // len(one)))  # fits: 4 KB, ~100 commands
        s.sendto(packed, ("127.0.0.1", port))
        settle(comp, now, 1)
        # an unsigned sender is not trusted: the shared pool's messages of one poll are handled
        assert comp.counters["received"] == SHARED.per_poll and comp.counters["input_dropped"] >= 1
        acks = [x for x in gcs_cls().parse(recv_all(s)) if x.get_type() == "COMMAND_ACK"]
        assert len(acks) == min(REPLY_BURST, SHARED.per_poll), comp.counters
        assert comp.counters["replies_limited"] == max(0, SHARED.per_poll - REPLY_BURST)
    finally:
        comp.close()


def test_a_new_source_id_per_packet_does_not_escape_the_reply_limit(rig: Any) -> None:
    """Each spoofed (sysid, compid) gets a bucket of its own, but the link's budget bounds them all."""
    from hilnav.telemetry.receive import LINK_REPLY_BURST
    from tests.telemetry.conftest import Gcs

    r = rig(MavlinkConfig(system_id=1))
    acks = 0
    for i in range(400):
        g = Gcs(system_id=1 + i % 250, component_id=1 + i // 250)
        r.transport.inbox.append(g.pack(m.MAVLink_command_long_message(1, 191, 31000, 0, 0, 0, 0, 0, 0, 0, 0)))
        if len(r.transport.inbox) == 50:
            acks += len([x for x in r.tick(0.001) if x.get_type() == "COMMAND_ACK"])
    acks += len([x for x in r.tick(0.001) if x.get_type() == "COMMAND_ACK"])
    assert acks <= LINK_REPLY_BURST + 1 and r.comp.counters["replies_limited"] >= 400 - acks - 64
