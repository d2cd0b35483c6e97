"""Issue 25, a hostile peer's breaks, one test each (the CLI and driver ones are in tests/faults/test_hardening_cli.py
and tests/drivers/test_drivers_ms5611.py): a future timestamp, a GPS date of 2079, a replay after a crash,
tiny stream rates, a flood that starves the ground station, and eviction without signing."""

from __future__ import annotations

import hashlib
import os
import shutil
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from drivers.gps import UtcTracker
from drivers.nmea import decode, frame
from hilnav.telemetry import streams
from hilnav.telemetry.component import INSECURE_REPEAT_S, MavlinkComponent
from hilnav.telemetry.config import MIN_STREAM_HZ, MavlinkConfig
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.signing import signing_timestamp
from hilnav.telemetry.state import PersistentState
from tests.netwait import wait_readable
from tests.telemetry.conftest import Gcs, MemoryTransport, solution

SYS, COMP = 3, 191
PASS = "hilnav hardening key"
KEY = hashlib.sha256(PASS.encode()).digest()
TS_PER_S = 100_000  # signing timestamps count 10 µs
TEN_YEARS_S = 10 * 365.25 * 86400.0


def signed(**kw: Any) -> MavlinkConfig:
    return MavlinkConfig(system_id=SYS, signing_passphrase=PASS, **kw)


def memory_component(cfg: MavlinkConfig, **kw: Any) -> tuple[MavlinkComponent, MemoryTransport, list[float]]:
    transport = MemoryTransport(datagram=True)
    now = [0.0]
    comp = MavlinkComponent(cfg, [], clock=lambda: now[0], opener=lambda url: transport, **kw)
    comp.open()
    return comp, transport, now


def station(system_id: int = 255, ahead_s: float = 0.0) -> Gcs:
    g = Gcs(system_id=system_id, key=KEY)
    g.mav.signing.timestamp = signing_timestamp(time.time() + ahead_s)
    return g


def set_rate(g: Gcs, hz: float, name: bytes = b"SR_ALTITUDE_HZ") -> bytes:
    return g.pack(m.MAVLink_param_set_message(SYS, COMP, name, hz, m.MAV_PARAM_TYPE_REAL32))


# --- break 1: one authentic packet stamped 10 years ahead ----------------------------------------------


def test_break1_a_future_timestamp_cannot_lock_out_ground_stations(tmp_path: Any) -> None:
    comp, t, now = memory_component(signed(state_dir=str(tmp_path)))
    before = comp.signing.timestamp if comp.signing else 0
    t.inbox.append(set_rate(station(ahead_s=TEN_YEARS_S), 5.0))
    now[0] = 0.01
    comp.tick(now[0])
    assert comp.rate_hz("altitude") == 20.0  # refused, not acted on
    assert comp.counters["future_timestamps"] == 1
    assert comp.signing is not None and comp.signing.timestamp < before + 120 * TS_PER_S
    # a ground station that connects now, with a true clock, is accepted
    t.inbox.append(set_rate(station(system_id=250), 5.0))
    now[0] = 0.02
    comp.tick(now[0])
    assert comp.rate_hz("altitude") == 5.0
    comp.close()
    # and across a restart: the persisted value is not 10 years ahead
    assert PersistentState.load(str(tmp_path)).signing_timestamp < signing_timestamp(time.time() + 3600.0)


def test_break1_an_implausible_persisted_timestamp_is_recovered_at_start(tmp_path: Any,
                                                                         caplog: pytest.LogCaptureFixture) -> None:
    PersistentState(str(tmp_path), signing_timestamp=signing_timestamp(time.time() + TEN_YEARS_S)).save()
    comp, t, now = memory_component(signed(state_dir=str(tmp_path)))
    assert "days ahead of the wall clock" in caplog.text
    assert PersistentState.load(str(tmp_path)).signing_timestamp < signing_timestamp(time.time() + 3600.0)
    t.inbox.append(set_rate(station(), 5.0))
    now[0] = 0.01
    comp.tick(now[0])
    assert comp.rate_hz("altitude") == 5.0  # the ground station is not locked out
    comp.close()


def test_break1_keygen_reset_timestamp_rewrites_the_state(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from hilnav import cli

    PersistentState(str(tmp_path), signing_timestamp=2**47, reset_counter=7).save()
    assert cli.main(["keygen", "--reset-timestamp", "--state-dir", str(tmp_path)]) == 0
    state = PersistentState.load(str(tmp_path))
    assert abs(state.signing_timestamp - signing_timestamp(time.time())) < 60 * TS_PER_S
    assert state.reset_counter == 7 and "start the service again" in capsys.readouterr().out
    if os.geteuid() == 0:  # sudo hilnav keygen: the file stays the service user's (the directory's owner)
        os.chown(tmp_path, 4321, 4321)
        assert cli.main(["keygen", "--reset-timestamp", "--state-dir", str(tmp_path)]) == 0
        assert os.stat(tmp_path / "mavlink-state.json").st_uid == 4321


# --- break 2: a checksum-valid RMC dated 2079 ------------------------------------------------------------


def test_break2_a_gps_date_of_2079_does_not_lift_the_signing_timestamp() -> None:
    comp, t, now = memory_component(signed())
    utc = UtcTracker()
    for k in range(12):  # ten agreeing sentences make a time jump good in the tracker: the ceiling remains
        utc.note(decode(frame(f"GPRMC,1200{k:02d}.00,A,4807.038,N,01131.000,E,000.0,,010179,,,A")), float(k))
        unix_s = utc.unix_time_s(float(k))
        if unix_s is not None:
            comp.note_unix_time(unix_s)  # what hilnav.service.link_pump does with it every tick
    assert comp.signing is not None and comp.signing.timestamp < signing_timestamp(time.time() + 3600.0)
    assert comp.counters["gps_time_refused"] >= 1
    t.inbox.append(set_rate(station(), 5.0))
    now[0] = 0.01
    comp.tick(now[0])
    assert comp.rate_hz("altitude") == 5.0
    # a plausible GPS time (an hour ahead of a wall clock) still lifts it
    assert comp.signing.bump_gps(time.time() + 3600.0)
    assert comp.signing.timestamp >= signing_timestamp(time.time() + 3599.0)
    comp.close()


# --- break 3: a signed "ALTITUDE off" replayed after a SIGKILL --------------------------------------------


def test_break3_a_command_is_durable_before_it_acts_so_its_replay_after_a_crash_is_refused(tmp_path: Any) -> None:
    comp, t, now = memory_component(signed(state_dir=str(tmp_path)))
    recorded = set_rate(station(), 0.0)  # ALTITUDE off
    t.inbox.append(recorded)
    now[0] = 0.01
    comp.tick(now[0])
    assert comp.rate_hz("altitude") == 0.0
    del comp  # SIGKILL: no close, no save at exit
    again, t2, now2 = memory_component(signed(state_dir=str(tmp_path)))
    assert again.rate_hz("altitude") == 20.0
    t2.inbox.append(recorded)  # the recording, replayed
    now2[0] = 0.01
    again.tick(now2[0])
    assert again.rate_hz("altitude") == 20.0 and again.counters["bad_signature"] == 1
    again.close()


def test_break3_a_command_whose_timestamp_cannot_be_saved_is_not_acted_on(tmp_path: Any) -> None:
    state_dir = tmp_path / "state"
    comp, t, now = memory_component(signed(state_dir=str(state_dir)))
    shutil.rmtree(state_dir, ignore_errors=True)
    state_dir.write_text("not a directory")  # the state can no longer be written (even by root)
    t.inbox.append(set_rate(station(), 0.0))
    now[0] = 0.01
    comp.tick(now[0])
    assert comp.rate_hz("altitude") == 20.0 and comp.counters["commands_not_durable"] == 1
    comp.close()


# --- break 4: two in-range rates that made the output grid take seconds -------------------------------


def test_break4_tiny_rates_are_refused_and_the_worst_allowed_pairs_keep_the_loop_fast(
        monkeypatch: pytest.MonkeyPatch) -> None:
    comp, t, now = memory_component(signed())
    g = station()
    t.inbox += [set_rate(g, 1e-5), set_rate(g, 1.4142135e-5, b"SR_LPOS_NED_HZ"),
                g.pack(m.MAVLink_command_long_message(SYS, COMP, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                      m.MAVLINK_MSG_ID_ALTITUDE, 3.4e38, 0, 0, 0, 0, 0))]
    now[0] = 0.01
    comp.tick(now[0])
    replies = g.parse(t.outbox)
    assert comp.counters["param_set_rejected"] == 2 and comp.counters["commands_denied"] == 1
    assert comp.rate_hz("altitude") == 20.0 and comp.rate_hz("local_position_ned") == 20.0
    assert [a.result for a in replies if a.get_type() == "COMMAND_ACK"] == [m.MAV_RESULT_DENIED]
    # the worst pairs the floor allows: the slowest rate, and incommensurable ones
    calls = []
    real = streams.grid_hz
    monkeypatch.setattr(streams, "grid_hz", lambda rates: calls.append(rates) or real(rates))
    worst_step_s = 0.0
    for a, b in [(MIN_STREAM_HZ, MIN_STREAM_HZ * 2**0.5), (MIN_STREAM_HZ, 99.999), (0.1000001, 0.1000002)]:
        comp.set_rate_hz("altitude", a)
        comp.set_rate_hz("local_position_ned", b)
        n_calls = len(calls)
        for k in range(50):
            now[0] += 0.05
            t0 = time.perf_counter()
            comp.publish(solution(t_s=now[0]))
            comp.output_period_s()  # what the fusion step asks for every solution
            comp.tick(now[0])
            worst_step_s = max(worst_step_s, time.perf_counter() - t0)
            assert k >= 0 and len(calls) == n_calls  # never computed per solution, only at the rate change
    assert worst_step_s < 0.05, worst_step_s  # it was seconds; here well under a millisecond
    t0 = time.perf_counter()
    real([MIN_STREAM_HZ, MIN_STREAM_HZ * 2**0.5, 0.1000001, 0.1000002])
    assert time.perf_counter() - t0 < 0.05  # the grid search itself is bounded (1000 multiples)
    comp.close()


# --- break 5: an unauthenticated flood starved the ground station's signed requests -----------------------


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _packed_commands(n: int) -> bytes:
    g = Gcs(system_id=200)
    return b"".join(g.pack(m.MAVLink_command_long_message(SYS, COMP, 31000 + i, 0, 0, 0, 0, 0, 0, 0, 0))
                    for i in range(n))


HB = m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def _flood(kind: str, senders: list[socket.socket], rng_state: list[int]) -> Callable[[int], None]:
    """A sender of ``kind``: ``send(port)`` sends one burst (one poll's worth, more than the old budget)."""
    rng_state[0] = 12345
    packed = _packed_commands(22)  # ~1 KB, 22 commands a datagram
    one = _packed_commands(1)

    def garbage(n: int) -> bytes:
        out = bytearray()
        for _ in range(n):  # a seeded LCG: deterministic bytes, some of them 0xFD (MAVLink 2 magic)
            rng_state[0] = (rng_state[0] * 1103515245 + 12345) & 0x7FFFFFFF
            out.append(rng_state[0] >> 16 & 0xFF)
        return bytes(out)

    beats = [Gcs(system_id=100 + i).pack(HB) for i in range(len(senders))]

    def send(port: int) -> None:
        dest = ("127.0.0.1", port)
        if kind == "packed":
            for _ in range(40):
                senders[0].sendto(packed, dest)
        elif kind == "garbage":
            for _ in range(150):
                senders[0].sendto(garbage(100), dest)
        elif kind == "half":
            for _ in range(150):
                senders[0].sendto(one[: len(one) // 2], dest)
        elif kind == "empty":
            for _ in range(150):
                senders[0].sendto(b"", dest)
        else:  # 40 heartbeat sources
            for _ in range(4):
                for s, hb in zip(senders, beats, strict=True):
                    s.sendto(hb, dest)

    return send


@pytest.fixture
def udp_sockets() -> Iterator[list[socket.socket]]:
    made: list[socket.socket] = []
    yield made
    for s in made:
        s.close()


def _drain(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recv(65535))
        except BlockingIOError:
            return out


@pytest.mark.parametrize("kind", ["packed", "garbage", "half", "empty", "heartbeats40"])
def test_break5_a_flood_cannot_starve_the_signed_pinned_ground_station(kind: str, udp_sockets: Any) -> None:
    gs = _sock()
    udp_sockets.append(gs)
    senders = [_sock() for _ in range(40 if kind == "heartbeats40" else 1)]
    udp_sockets.extend(senders)
    port = _free_port()
    now = [0.0]
    comp = MavlinkComponent(signed(outputs=[f"udpin:127.0.0.1:{port}"],
                                   ground_stations=[f"127.0.0.1:{gs.getsockname()[1]}"]), [], lambda: now[0])
    comp.open()
    g = station()
    flood = _flood(kind, senders, [0])
    answered = 0
    try:
        for i in range(10):
            flood(port)  # the flood is ahead of the request in the socket...
            gs.sendto(g.pack(m.MAVLink_param_request_read_message(SYS, COMP, b"SR_ALTITUDE_HZ", -1)),
                      ("127.0.0.1", port))
            flood(port)  # ...and behind it
            got = []
            for _ in range(2):  # what a ground station waits for an answer: 20 ms of polls
                wait_readable(comp.filenos(), 0.005)  # the datagrams sent are in the component's socket
                now[0] += 0.01
                comp.tick(now[0])
                got += g.parse(_drain(gs))
            answered += any(x.get_type() == "PARAM_VALUE" and x.param_id == "SR_ALTITUDE_HZ" for x in got)
            assert i >= 0
    finally:
        comp.close()
    assert answered >= 9, (kind, answered, comp.counters)


# --- break 6: eviction without signing --------------------------------------------------------------------


def test_break6_heartbeat_sources_cannot_evict_a_ground_station_without_signing(udp_sockets: Any) -> None:
    gs = _sock()
    sources = [_sock() for _ in range(40)]
    udp_sockets.extend([gs, *sources])
    port = _free_port()
    now = [0.0]
    comp = MavlinkComponent(MavlinkConfig(system_id=SYS, outputs=[f"udpin:127.0.0.1:{port}"]), [], lambda: now[0])
    comp.open()
    g = Gcs()
    dest = ("127.0.0.1", port)
    beats = [Gcs(system_id=100 + i).pack(HB) for i in range(len(sources))]
    alt_rx = alt_tx = 0
    try:
        # a ground station as QGC or MAVProxy is one: it beats and asks (here: the parameter list)
        gs.sendto(g.pack(HB), dest)
        gs.sendto(g.pack(m.MAVLink_param_request_list_message(SYS, COMP)), dest)
        for k in range(100):  # 5 s at 20 Hz: 40 sources beating at 1 Hz each, 2 every tick
            if k % 20 == 0:
                gs.sendto(g.pack(HB), dest)
            for j in range(2):
                src = sources[(2 * k + j) % len(sources)]
                src.sendto(beats[(2 * k + j) % len(sources)], dest)
            wait_readable(comp.filenos(), 0.002)
            now[0] += 0.05
            comp.publish(solution(t_s=now[0]))
            comp.tick(now[0])
            alt_tx += 1
            alt_rx += sum(x.get_type() == "ALTITUDE" for x in g.parse(_drain(gs)))
    finally:
        comp.close()
    assert alt_rx >= 0.95 * alt_tx, (alt_rx, alt_tx, comp.counters)
    assert comp.counters["peers_evicted"] + comp.counters["peers_refused_full"] > 0  # the sources came


def test_break6_insecure_on_purpose_says_so_at_start_and_every_minute(caplog: pytest.LogCaptureFixture) -> None:
    comp, t, now = memory_component(MavlinkConfig(system_id=SYS, insecure=True))
    assert "signing is OFF" in caplog.text
    told_s = []
    for k in range(1, int(2.5 * INSECURE_REPEAT_S / 0.5)):
        now[0] = 0.5 * k
        comp.tick(now[0])
        texts = [x for x in Gcs().parse(t.outbox) if x.get_type() == "STATUSTEXT"]
        t.outbox.clear()
        assert all("UNSIGNED" in x.text and x.severity == m.MAV_SEVERITY_WARNING for x in texts)
        told_s += [now[0]] * len(texts)
    # at the first tick, then once a minute: a ground station that connects later hears it too
    assert told_s == [0.5, 0.5 + INSECURE_REPEAT_S, 0.5 + 2 * INSECURE_REPEAT_S]
    comp.close()
