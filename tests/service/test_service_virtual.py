"""Rates in the service's time, on the virtual clock (they used to be read from wall-clock receive times
of a subprocess at 20x, which measured the host as much as the service)."""

from __future__ import annotations

import os
import select
import socket

import numpy as np
import pytest

from hilnav import config as hconfig
from hilnav.daemon import Service
from sim.clock import VirtualClock

os.environ.setdefault("MAVLINK20", "1")


def test_heartbeat_1_hz_and_altitude_20_hz_in_service_time() -> None:
    from pymavlink.dialects.v20 import common as m

    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    port = ground.getsockname()[1]
    cfg = hconfig.from_dict({"mavlink": {"outputs": [f"udpout:127.0.0.1:{port}"]}}, "test")
    svc = Service(cfg, sim=True)
    svc.open_virtual(VirtualClock())
    parser = m.MAVLink(None)
    parser.robust_parsing = True
    beats: list[float] = []
    alts: list[float] = []
    try:
        for _ in range(300):  # 30 s of service time in 0.1 s steps; read what each step sent
            svc.advance_virtual(0.1)
            while select.select([ground], [], [], 0.0)[0]:
                for msg in parser.parse_buffer(ground.recv(65536)) or []:
                    if msg.get_type() == "HEARTBEAT":
                        beats.append(svc.clock.now())
                    elif msg.get_type() == "ALTITUDE":
                        alts.append(msg.time_usec / 1e6)
    finally:
        svc.close_virtual()
        ground.close()
    assert len(beats) == pytest.approx(30, abs=1)
    assert np.median(np.diff(beats)) == pytest.approx(1.0, abs=0.11)  # to the 0.1 s step it is read at
    assert alts, "no ALTITUDE once navigating"
    assert np.median(np.diff(alts)) == pytest.approx(0.05, rel=0.02)
    assert np.mean(np.diff(alts) < 0.0751) > 0.95


def test_the_recording_takes_everything_up_to_the_shutdown(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from hilnav.replay.record import read_recording
    from hilnav.samples import ImuSample

    cfg = hconfig.from_dict({"mavlink": {"outputs": ["udpout:127.0.0.1:9"]}, "record": {"dir": str(tmp_path)}},
                            "test")
    svc = Service(cfg, sim=True)
    svc.open_virtual(VirtualClock())
    svc.advance_virtual(12.0)
    svc.close_virtual()
    rec = svc.recorder
    assert rec is not None and rec.closed
    c = rec.counters()
    assert c["dropped"] == 0 and c["errors"] == 0 and c["queued"] == 0
    assert c["written"] == rec.put_count  # the samples the hand-off still held at the end are in it too
    imu = svc.counters()["mpu6050"]["samples"] - svc.counters()["service"]["imu_saturated"]
    assert imu == svc.estimator.all_counters()["imu"]  # nothing left behind in the hand-off
    recorded = sum(1 for item in read_recording(tmp_path, (ImuSample,)))
    assert recorded == imu  # and every IMU sample the drivers delivered is in the file
