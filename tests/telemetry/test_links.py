"""Real links: UDP on 127.0.0.1 with ephemeral ports, serial on a pseudo-terminal; failures never block."""

from __future__ import annotations

import itertools
import os
import select
import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest

from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.config import MavlinkConfig, StreamRates
from hilnav.telemetry.links import RETRY_MAX_S, open_transport
from hilnav.telemetry.mav import mavlink as m


def recv_all(sock: socket.socket, wait_s: float = 0.5) -> list[bytes]:
    """Datagrams that arrive within wait_s (stops early once something came and the socket is quiet)."""
    out: list[bytes] = []
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([sock], [], [], 0.005 if out else deadline - time.monotonic())
        if not ready:
            if out:
                break
            continue
        out.append(sock.recv(65535))
    return out


@pytest.fixture
def ground() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


class Clock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def test_udpout_streams_and_answers_replies(ground: socket.socket, gcs_cls: Any) -> None:
    port = ground.getsockname()[1]
    clock = Clock()
    comp = MavlinkComponent(MavlinkConfig(system_id=9, outputs=[f"udpout:127.0.0.1:{port}"]), [], clock)
    comp.open()
    try:
        comp.tick(0.0)
        gcs = gcs_cls()
        got = gcs.parse(recv_all(ground))
        assert [x.get_type() for x in got][:2] == ["HEARTBEAT", "SYS_STATUS"]
        assert got[0].get_srcSystem() == 9
        # the ground station answers to the port the stream comes from
        ground.sendto(gcs.pack(m.MAVLink_param_request_list_message(9, 191)), comp_addr(comp))
        values: list[Any] = []
        for i in range(50):
            comp.tick(0.02 + 0.01 * i)
            values += [x for x in gcs.parse(recv_all(ground, 0.02)) if x.get_type() == "PARAM_VALUE"]
            if len(values) == comp.params.count:
                break
        assert len(values) == comp.params.count
        assert comp.filenos() and comp.counters["link_errors"] == 0
    finally:
        comp.close()


def comp_addr(comp: MavlinkComponent) -> tuple[str, int]:
    transport: Any = comp.links[0].transport
    return ("127.0.0.1", transport._sock.getsockname()[1])


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)


def test_udpin_sends_only_to_peers_heard(ground: socket.socket, gcs_cls: Any) -> None:
    port = free_port()
    comp = MavlinkComponent(MavlinkConfig(outputs=[f"udpin:127.0.0.1:{port}"]), [], Clock())
    comp.open()
    try:
        comp.tick(0.0)
        assert comp.counters["sent"] == 0 and comp.counters["dropped"] == 2  # nobody to send to yet
        gcs = gcs_cls()
        ground.sendto(gcs.pack(m.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), ("127.0.0.1", port))
        assert select.select(comp.filenos(), [], [], 5.0)[0]  # the datagram is there: no sleep to guess it
        comp.tick(1.0)
        assert next(x.get_type() for x in gcs.parse(recv_all(ground))) == "HEARTBEAT"
        assert comp.peers[(255, 190)][0] == 6
    finally:
        comp.close()


def test_unopenable_link_retries_with_backoff_and_never_blocks(ground: socket.socket) -> None:
    attempts: list[float] = []
    clock = Clock()

    def opener(url: str) -> Any:
        if url.startswith("/dev/"):
            attempts.append(clock.now_s)
        return open_transport(url)

    port = ground.getsockname()[1]
    outputs = ["/dev/ttyHILNAV_NOT_THERE,57600", f"udpout:127.0.0.1:{port}"]
    comp = MavlinkComponent(MavlinkConfig(outputs=outputs), [], clock, opener=opener)
    comp.open()
    try:
        for i in range(6000):  # 60 s of virtual time at 100 Hz
            clock.now_s = i * 0.01
            comp.tick(clock.now_s)
        assert comp.links[1].up and not comp.links[0].up
        gaps = [b - a for a, b in itertools.pairwise(attempts)]
        assert gaps[:4] == pytest.approx([1.0, 2.0, 4.0, 8.0], abs=0.011)
        assert max(gaps) <= RETRY_MAX_S + 0.011
        assert comp.counters["link_errors"] == len(attempts)
        assert "NOT_THERE" in comp.links[0].last_error
        assert comp.counters["sent"] > 0
        # the dead link costs nothing per tick: it is tried only at its back-off times (0, 1, 3, 7, 15 and
        # 31 s: doubling from 1 s, capped at RETRY_MAX_S), not at each of the 6000 ticks
        assert attempts == pytest.approx([0.0, 1.0, 3.0, 7.0, 15.0, 31.0], abs=0.011)
    finally:
        comp.close()


def read_quiet(fd: int, first_wait_s: float = 0.5) -> bytes:
    """Everything the fd yields until it has been quiet for 20 ms."""
    data = b""
    wait = first_wait_s
    while select.select([fd], [], [], wait)[0]:
        data += os.read(fd, 4096)
        wait = 0.02
    return data


def test_serial_link_on_a_pty_survives_the_device_going_away(gcs_cls: Any) -> None:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    os.close(slave)
    clock = Clock()
    comp = MavlinkComponent(MavlinkConfig(outputs=[f"{name},115200"]), [], clock)
    comp.open()
    try:
        assert comp.links[0].up
        comp.tick(0.0)
        gcs = gcs_cls()
        assert [x.get_type() for x in gcs.parse([read_quiet(master)])][:2] == ["HEARTBEAT", "SYS_STATUS"]
        # the ground station talks back over the same wire
        os.write(master, gcs_cls().pack(m.MAVLink_param_request_read_message(1, 191, b"SR_HEARTBEAT_HZ", -1)))
        assert select.select(comp.filenos(), [], [], 5.0)[0]  # delivered through the pty: no sleep to guess it
        comp.tick(0.5)
        assert [x.get_type() for x in gcs.parse([read_quiet(master)])] == ["PARAM_VALUE"]
        os.close(master)
        master = -1
        for i in range(1, 300):  # 3 s virtual: the dead port is closed, reopening fails and is retried
            comp.tick(0.5 + 0.01 * i)
        assert not comp.links[0].up
        assert comp.counters["link_errors"] >= 2
        assert comp.counters["internal_errors"] == 0
    finally:
        if master >= 0:
            os.close(master)
        comp.close()


def test_asyncio_reader_drives_poll(ground: socket.socket, gcs_cls: Any) -> None:
    import asyncio

    port = ground.getsockname()[1]
    comp = MavlinkComponent(MavlinkConfig(outputs=[f"udpout:127.0.0.1:{port}"]), [], time.monotonic)
    comp.open()
    gcs = gcs_cls()

    async def scenario() -> list[Any]:
        loop = asyncio.get_running_loop()
        for fd in comp.filenos():
            loop.add_reader(fd, comp.poll)
        ground.sendto(gcs.pack(m.MAVLink_param_request_read_message(1, 191, b"SR_NVF_HZ", -1)), comp_addr(comp))
        replied = asyncio.Event()  # the reply goes out from poll(), no tick needed
        loop.add_reader(ground.fileno(), replied.set)
        try:
            await asyncio.wait_for(replied.wait(), 2.0)
        finally:
            loop.remove_reader(ground.fileno())
            for fd in comp.filenos():
                loop.remove_reader(fd)
        return gcs.parse(recv_all(ground, 0.01))

    try:
        got = asyncio.run(scenario())
    finally:
        comp.close()
    assert [(x.get_type(), x.param_id, x.param_value) for x in got] == [("PARAM_VALUE", "SR_NVF_HZ", 2.0)]


def test_serial_link_nobody_reads_drops_instead_of_blocking(sol: Any) -> None:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    os.close(slave)
    rates = StreamRates(altitude=100, local_position_ned=100, odometry=100, named_value_float=100)
    comp = MavlinkComponent(MavlinkConfig(outputs=[f"{name},9600"], rates=rates), [], Clock())
    comp.open()
    try:
        worst = 0.0
        for i in range(300):  # ~1.4 MB/s of streams into a port whose far end never reads
            t = i * 0.01
            comp.publish(sol(t_s=t))
            t0 = time.perf_counter()
            comp.tick(t)
            worst = max(worst, time.perf_counter() - t0)
        assert comp.counters["dropped"] > 0 and comp.counters["sent"] > 0
        assert comp.links[0].up  # a full buffer is not a dead link
        assert worst < 0.25  # never waits for the wire
    finally:
        os.close(master)
        comp.close()


def test_full_transport_counts_drops(rig: Any, sol: Any) -> None:
    r = rig(MavlinkConfig())
    r.transport.accept = False
    r.comp.publish(sol())
    r.tick()
    assert r.comp.counters["sent"] == 0 and r.comp.counters["dropped"] > 0
    r.transport.accept = True
    r.comp.publish(sol(t_s=11.0))
    r.tick(0.1)
    assert r.comp.counters["sent"] > 0
