"""Helpers for system tests that run `hilnav` as a user would: a subprocess and a MAVLink peer."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

os.environ.setdefault("MAVLINK20", "1")


def cpu_wait_s() -> float | None:
    """Seconds for which some task of the host has waited for a CPU since boot (Linux's pressure stall
    information, /proc/pressure/cpu "some"), None where there is none: over a flight, the share of its
    time the host kept runnable work off the CPUs (on a virtual machine, the hypervisor's steal among it)."""
    try:
        with open("/proc/pressure/cpu") as fh:
            line = fh.readline()
    except OSError:
        return None
    return int(line.rsplit("total=", 1)[1]) / 1e6 if "total=" in line else None


def cpu_wait_mark() -> tuple[float, float | None]:
    """Now on the monotonic clock and :func:`cpu_wait_s`, for :func:`cpu_wait_pct` at the end of a span."""
    return time.monotonic(), cpu_wait_s()


def cpu_wait_pct(mark: tuple[float, float | None]) -> float | None:
    """The share of the wall time since ``mark`` (:func:`cpu_wait_mark`) for which the host's tasks waited
    for a CPU, in %; None where the host does not say."""
    t0, w0 = mark
    w1 = cpu_wait_s()
    return None if w0 is None or w1 is None else 100.0 * (w1 - w0) / (time.monotonic() - t0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def hilnav_process(*args: str, env: dict[str, str] | None = None) -> Iterator[subprocess.Popen[str]]:
    e = dict(os.environ)
    e.update(env or {})
    e["PYTHONUNBUFFERED"] = "1"
    p = subprocess.Popen([sys.executable, "-m", "hilnav", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=e)
    try:
        yield p
    finally:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)


def gcs(port: int):  # type: ignore[no-untyped-def]
    """A ground station listening on 127.0.0.1:port (the service's udpout target)."""
    from pymavlink import mavutil

    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="common")


def collect(conn, seconds: float, types: set[str] | None = None, until_exit=None) -> list:  # type: ignore[no-untyped-def]
    """Messages for ``seconds`` of wall time; with ``until_exit`` (a Popen), until that process has ended
    and its last datagrams are read, or ``seconds`` at most. A fast simulation's clock pauses while the
    host is busy, so its duration in wall time is not known in advance."""
    out = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is not None and (types is None or m.get_type() in types):
            out.append(m)
        elif m is None and until_exit is not None and until_exit.poll() is not None:
            break
    return out


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()
