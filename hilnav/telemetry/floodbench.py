"""``hilnav bench --what flood``: `hilnav --sim` on udpin with a signed, pinned ground station, under floods.

What issue 25 asks to measure, on 127.0.0.1 in real time: for each flood kind (packed COMMAND_LONGs,
garbage, half packets, zero-length datagrams, 40 heartbeat sources), the share of ALTITUDE's configured
rate that reaches the ground station, the longest gap between two ALTITUDEs, and how many of ten signed
PARAM_REQUEST_READs sent during the flood are answered within :data:`ANSWER_WINDOW_S`. Then, with
signing off (the ``--sim`` default), the same ground station pinned, 40 heartbeat sources: its share
of ALTITUDE. The flood is sent by a thread of this process at :data:`FLOOD_DATAGRAMS_PER_S`, so the
receive side shares this process's interpreter with it: the gaps are an upper bound on the service's own.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.signing import signing_timestamp

KINDS = ("packed", "garbage", "half", "empty", "heartbeats40")
FLOOD_S = 5.0
FLOOD_DATAGRAMS_PER_S = 2000.0
ALTITUDE_HZ = 20.0
REQUESTS = 10
ANSWER_WINDOW_S = 0.5
PASSPHRASE = "hilnav flood bench"
SYS, COMP = 1, 191


class _Station:
    """The ground station: one socket, pymavlink for packing (signed or not) and parsing."""

    def __init__(self, key: bytes | None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = signing_timestamp(time.time())
        self.altitude_rx: list[float] = []
        self.answered: dict[int, float] = {}  # param_index -> when the PARAM_VALUE came
        self._lock = threading.Lock()
        self.stop = threading.Event()

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def pack(self, msg: Any) -> bytes:
        with self._lock:
            buf = bytes(msg.pack(self.mav))
            self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def receive(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, OSError):
                continue
            t = time.monotonic()
            with self._lock:
                msgs = self.mav.parse_buffer(data) or []
            for m in msgs:
                if m.get_type() == "ALTITUDE":
                    self.altitude_rx.append(t)
                elif m.get_type() == "PARAM_VALUE":
                    self.answered.setdefault(int(m.param_index), t)


def _flood_datagrams(kind: str, rng: random.Random) -> list[tuple[int, bytes]]:
    """(sender index, datagram) of one round of ``kind``; sender 0..39 for the heartbeat sources."""
    packer = mavlink.MAVLink(None, 200, 1)

    def command(i: int) -> bytes:
        buf = bytes(mavlink.MAVLink_command_long_message(SYS, COMP, 31000 + i % 50, 0, 0, 0, 0, 0, 0, 0, 0)
                    .pack(packer))
        packer.seq = (packer.seq + 1) % 256
        return buf

    if kind == "packed":
        return [(0, b"".join(command(i) for i in range(4000 // 45)))] * 3 + \
            [(0, b"".join(command(i) for i in range(60000 // 45)))]
    if kind == "garbage":
        return [(0, bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280)))) for _ in range(64)]
    if kind == "half":
        one = command(0)
        return [(0, one[: len(one) // 2])]
    if kind == "empty":
        return [(0, b"")]
    beats = []
    for i in range(40):
        p = mavlink.MAVLink(None, 100 + i, 190)
        beats.append((i, bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(p))))
    return beats


def _flood(kind: str, port: int, seconds: float, rng: random.Random) -> None:
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(40 if kind == "heartbeats40" else 1)]
    datagrams = _flood_datagrams(kind, rng)
    dest = ("127.0.0.1", port)
    try:
        t0 = time.monotonic()
        n = 0
        while (now := time.monotonic()) < t0 + seconds:
            ahead_s = n / FLOOD_DATAGRAMS_PER_S - (now - t0)
            if ahead_s > 0:
                time.sleep(ahead_s)
            who, data = datagrams[n % len(datagrams)]
            with contextlib.suppress(OSError):  # ENOBUFS: the kernel is as full as it gets
                senders[who].sendto(data, dest)
            n += 1
    finally:
        for s in senders:
            s.close()


def _measure(station: _Station, port: int, kind: str | None, rng: random.Random) -> dict[str, Any]:
    """One flood window: ALTITUDE's share and longest gap, and the requests answered."""
    t0 = time.monotonic()
    flood = threading.Thread(target=_flood, args=(kind, port, FLOOD_S, rng), daemon=True) if kind else None
    if flood is not None:
        flood.start()
    asked: dict[int, float] = {}
    for k in range(REQUESTS):
        time.sleep(max(0.0, t0 + (k + 0.5) * FLOOD_S / REQUESTS - time.monotonic()))
        index = k  # PARAM_REQUEST_READ by index: the reply says which request it answers
        asked[index] = time.monotonic()
        station.sock.sendto(station.pack(mavlink.MAVLink_param_request_read_message(SYS, COMP, b"", index)),
                            ("127.0.0.1", port))
    time.sleep(max(0.0, t0 + FLOOD_S - time.monotonic()))
    if flood is not None:
        flood.join(5.0)
    time.sleep(ANSWER_WINDOW_S)
    rx = [t for t in station.altitude_rx if t0 <= t < t0 + FLOOD_S]
    gaps = [b - a for a, b in zip([t0, *rx], [*rx, t0 + FLOOD_S], strict=True)]
    answered = sum(1 for i, t in asked.items() if i in station.answered and station.answered[i] - t <= ANSWER_WINDOW_S)
    return {"altitude_percent_of_rate": round(100.0 * len(rx) / (ALTITUDE_HZ * FLOOD_S), 1),
            "altitude_max_gap_ms": round(1000.0 * max(gaps), 1), "requests_answered": answered,
            "requests": REQUESTS}


def _service(port: int, station: _Station, signed: bool, log: Any) -> subprocess.Popen[str]:
    args = [sys.executable, "-m", "hilnav", "--sim", "--duration", "300", "--mavlink", f"udpin:127.0.0.1:{port}",
            "--set", "nav.align_s=2", "--set", f'mavlink.ground_stations=["127.0.0.1:{station.port}"]']
    if signed:
        args += ["--set", f'mavlink.signing_passphrase="{PASSPHRASE}"']
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, text=True, env=dict(os.environ, MAVLINK20="1"))


def _mavlink_counters(log_text: str) -> dict[str, int]:
    """The service's MAVLink counters from the ``counters:`` line it logs at exit ({} if none)."""
    for line in reversed(log_text.splitlines()):
        if " counters: " in line:
            with contextlib.suppress(ValueError, SyntaxError):
                return {k: v for k, v in ast.literal_eval(line.split(" counters: ", 1)[1])["mavlink"].items() if v}
    return {}


def _run_one(signed: bool, kinds: tuple[str, ...], seed: int) -> dict[str, Any]:
    with tempfile.TemporaryFile("w+") as log:
        return _run_logged(signed, kinds, seed, log)


def _run_logged(signed: bool, kinds: tuple[str, ...], seed: int, log: Any) -> dict[str, Any]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    station = _Station(hashlib.sha256(PASSPHRASE.encode()).digest() if signed else None)
    rx = threading.Thread(target=station.receive, daemon=True)
    rx.start()
    p = _service(port, station, signed, log)
    rng = random.Random(seed)
    out: dict[str, Any] = {}
    try:
        t_end = time.monotonic() + 60.0
        while len(station.altitude_rx) < 20 and time.monotonic() < t_end:  # navigating, and streaming to us
            station.sock.sendto(station.pack(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), ("127.0.0.1", port))
            time.sleep(0.5)
        if len(station.altitude_rx) < 20:
            raise RuntimeError("hilnav --sim sent no ALTITUDE to the pinned ground station within 60 s")
        for kind in (None, *kinds):
            station.answered.clear()
            out[kind or "none"] = _measure(station, port, kind, rng)
            time.sleep(1.0)  # the backlog of one flood is not the next one's
    finally:
        station.stop.set()
        p.terminate()
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)
        rx.join(2.0)
        station.sock.close()
        log.seek(0)
        out["service_mavlink_counters"] = _mavlink_counters(log.read())
    return out


def run(seed: int = 1) -> dict[str, Any]:
    """The figures: signed and pinned under every kind, then unsigned and pinned under 40 heartbeat sources."""
    return {"signed_pinned": _run_one(True, KINDS, seed),
            "unsigned_pinned": _run_one(False, ("heartbeats40",), seed),
            "flood_datagrams_per_s": FLOOD_DATAGRAMS_PER_S, "flood_s": FLOOD_S, "altitude_hz": ALTITUDE_HZ,
            "answer_window_s": ANSWER_WINDOW_S}


__all__ = ["KINDS", "run"]
