"""Shared pieces of the telemetry tests: an in-memory transport, a pymavlink ground station, solutions."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest

from hilnav.samples import PHASE_NAV, NavSolution
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.config import MavlinkConfig
from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.params import Param
from hilnav.telemetry.signing import signing_timestamp


class MemoryTransport:
    """A link whose far end is the test: ``inbox`` is what the component will read, ``outbox`` what it sent."""

    def __init__(self, datagram: bool = False) -> None:
        self.datagram = datagram  # False: a byte stream, like a serial port
        self.inbox: list[bytes] = []
        self.outbox: list[bytes] = []
        self.closed = False
        self.accept = True

    def read(self, now_s: float) -> list[bytes]:
        data = list(self.inbox) if self.datagram else [b"".join(self.inbox)]
        self.inbox.clear()
        return [d for d in data if d]

    def write(self, buf: bytes) -> bool:
        if self.accept:
            self.outbox.append(bytes(buf))
        return self.accept

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        self.closed = True


class _Sink:
    def write(self, buf: bytes) -> None:
        pass


class Gcs:
    """A ground station made of one pymavlink MAVLink object: packs requests, parses replies."""

    def __init__(self, system_id: int = 255, component_id: int = 190, key: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(_Sink(), system_id, component_id)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = signing_timestamp(time.time())

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def parse(self, packets: list[bytes]) -> list[Any]:
        out: list[Any] = []
        for p in packets:
            out.extend(self.mav.parse_buffer(p) or [])
        return out


def solution(t_s: float = 10.0, **kw: Any) -> NavSolution:
    base: dict[str, Any] = dict(
        t_s=t_s,
        alt_m=512.25,
        vz_down_mps=-1.5,
        alt_std_m=0.4,
        vz_std_mps=0.05,
        mode="tanh",
        phase=PHASE_NAV,
        gps_valid=True,
        baro_alt_m=498.0,
        lat_deg=45.25,
        lon_deg=-7.5,
        alt_innov_ratio=0.3,
        c1=0.04,
        c2=8e-4,
        c3=1.25e-6,
    )
    base.update(kw)
    return NavSolution(**base)


class Rig:
    """A component on one in-memory link with a virtual clock, and a ground station talking to it."""

    def __init__(
        self,
        config: MavlinkConfig,
        params: list[Param] | None = None,
        gcs: Gcs | None = None,
        datagram: bool = False,
    ) -> None:
        self.now_s = 0.0
        self.transport = MemoryTransport(datagram)
        self.comp = MavlinkComponent(
            config, params or [], clock=lambda: self.now_s, opener=lambda url: self.transport
        )
        self.comp.open()
        self.gcs = gcs or Gcs()

    def send(self, *msgs: Any) -> None:
        for m in msgs:
            self.transport.inbox.append(self.gcs.pack(m))

    def tick(self, dt_s: float = 0.01) -> list[Any]:
        """Advance the clock, tick once, return the messages sent (and forget them)."""
        self.now_s += dt_s
        self.comp.tick(self.now_s)
        out = self.gcs.parse(self.transport.outbox)
        self.transport.outbox.clear()
        return out

    def run(self, duration_s: float, dt_s: float = 0.01, each: Callable[[float], None] | None = None) -> list[Any]:
        out: list[Any] = []
        for _ in range(round(duration_s / dt_s)):
            if each is not None:
                each(self.now_s + dt_s)
            out.extend(self.tick(dt_s))
        return out


@pytest.fixture
def rig() -> Callable[..., Rig]:
    return Rig


@pytest.fixture
def gcs_cls() -> type[Gcs]:
    return Gcs


@pytest.fixture
def sol() -> Callable[..., NavSolution]:
    return solution


def of_type(msgs: list[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


@pytest.fixture
def pick() -> Callable[[list[Any], str], list[Any]]:
    return of_type
