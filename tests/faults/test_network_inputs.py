"""Untrusted network input end to end: a ground station on UDP talking to the running (virtual) service.

The MAVLink component's own input path is fuzzed in tests/telemetry; here the whole service is
running, and what a hostile or broken peer sends must be refused and counted while it keeps
navigating and publishing: garbage, truncated packets, PARAM_SET with unknown ids, NaN and
destabilising values, unsigned and wrongly signed PARAM_SET while signing is on.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from hilnav.daemon import Service
from tests.netwait import wait_readable

from .conftest import alt_error_m, free_udp_port, virtual_service

os.environ.setdefault("MAVLINK20", "1")


class Gcs:
    def __init__(self, port: int, key: bytes | None = None) -> None:
        from pymavlink import mavutil

        self.conn: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                                    source_component=190, dialect="common")
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.received: list[Any] = []

    def pump(self) -> None:
        while (m := self.conn.recv_match(blocking=False)) is not None:
            self.received.append(m)

    def raw(self, data: bytes) -> None:
        self.conn.write(data)

    def param_set(self, name: str, value: float) -> None:
        self.conn.mav.param_set_send(1, 191, name.encode(), value, 9)

    def param_values(self, name: str) -> list[float]:
        return [m.param_value for m in self.received if m.get_type() == "PARAM_VALUE" and m.param_id == name]

    def close(self) -> None:
        self.conn.close()


def _exchange(svc: Service, gcs: Gcs, seconds: float = 0.3) -> None:
    """Let the service run and the ground station read what reached its socket (at most 2 ms a step)."""
    for _ in range(int(seconds / 0.1)):
        svc.advance_virtual(0.1)
        wait_readable([gcs.conn.port], 0.002)
        gcs.pump()


@pytest.fixture
def running() -> Iterator[tuple[Service, Gcs]]:
    port = free_udp_port()
    with virtual_service(port=port) as svc:
        gcs = Gcs(port)
        svc.advance_virtual(15.0)  # aligned and navigating
        _exchange(svc, gcs, 1.5)  # the component's heartbeat tells the GCS where it is
        assert any(m.get_type() == "HEARTBEAT" for m in gcs.received)
        yield svc, gcs
        gcs.close()


def test_hostile_ground_station_is_refused_and_counted(running: tuple[Service, Gcs]) -> None:
    svc, gcs = running
    rng = np.random.default_rng(5)
    cfg_before = svc.estimator.cfg
    published = svc.fusion.stats.solutions
    for _ in range(20):
        gcs.raw(rng.bytes(int(rng.integers(1, 300))))  # garbage datagrams
    gcs.raw(b"\xfd\x09\x00\x00\x00\xff\xbe")  # a truncated MAVLink 2 header
    gcs.param_set("NO_SUCH_PARAM", 1.0)
    gcs.param_set("NAV_C1", math.nan)
    gcs.param_set("NAV_C1", math.inf)
    gcs.param_set("NAV_C1", -5.0)  # destabilises the loop (Routh-Hurwitz): refused by NavConfig
    gcs.param_set("NAV_MODE", 7.0)
    _exchange(svc, gcs, 1.0)
    c = svc.counters()["mavlink"]
    assert c["malformed"] + c["bad_crc"] >= 15
    assert c["param_set_rejected"] >= 5
    assert svc.estimator.cfg == cfg_before
    # refused PARAM_SETs are answered with the value really held (the GCS stops resending)
    held = gcs.param_values("NAV_C1")
    assert held and all(v == pytest.approx(cfg_before.c1, rel=1e-6) for v in held)
    # and the service kept navigating and publishing meanwhile
    assert svc.fusion.stats.solutions > published
    assert abs(alt_error_m(svc)) < 0.5
    gcs.param_set("NAV_BARO_GATE", 12.0)  # a good value still works
    _exchange(svc, gcs, 0.5)
    assert svc.estimator.cfg.baro_gate_m == 12.0


def test_unsigned_and_wrongly_signed_param_set_refused_while_signing_is_on() -> None:
    port = free_udp_port()
    secret = "hilnav fault test"
    key = hashlib.sha256(secret.encode()).digest()
    with virtual_service({"mavlink": {"signing_passphrase": secret}}, port=port) as svc:
        gcs = Gcs(port)
        svc.advance_virtual(12.0)
        _exchange(svc, gcs, 1.5)
        gate = svc.estimator.cfg.baro_gate_m
        gcs.param_set("NAV_BARO_GATE", gate + 1.0)
        _exchange(svc, gcs, 0.5)
        assert svc.estimator.cfg.baro_gate_m == gate
        assert svc.counters()["mavlink"]["unsigned_rejected"] >= 1
        gcs.conn.setup_signing(hashlib.sha256(b"not the key").digest(), sign_outgoing=True)
        gcs.param_set("NAV_BARO_GATE", gate + 2.0)
        _exchange(svc, gcs, 0.5)
        assert svc.estimator.cfg.baro_gate_m == gate
        assert svc.counters()["mavlink"]["bad_signature"] >= 1
        gcs.conn.setup_signing(key, sign_outgoing=True)
        gcs.param_set("NAV_BARO_GATE", gate + 3.0)
        _exchange(svc, gcs, 0.5)
        assert svc.estimator.cfg.baro_gate_m == gate + 3.0  # the right key is obeyed
        gcs.close()
