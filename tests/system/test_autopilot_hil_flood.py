"""End to end against `hilnav` processes on 127.0.0.1: the PX4 profile with a live rate change and a refused
parameter, ALTITUDE under a flood of packed COMMAND_LONGs, and `--sim --hil-out` feeding `--hil-in`."""

from __future__ import annotations

import math
import os
import socket
import threading
import time

import numpy as np
import pytest

from hilnav.config import SimConfig
from hilnav.service.simrig import make_sim_world
from tests.telemetry.test_profiles import px4_ekf2_ev_height, px4_handle_message_odometry

from .conftest import collect, free_udp_port, gcs, hilnav_process

os.environ.setdefault("MAVLINK20", "1")


def _wait(conn, kind: str, timeout_s: float = 30.0):  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if m is not None:
            return m
    raise AssertionError(f"no {kind}")


@pytest.mark.slow
def test_px4_profile_rate_change_and_refused_parameter(udp_port):
    speed = 10.0
    args = ["--sim", "--speed", str(speed), "--duration", "90", "--profile", "px4",
            "--mavlink", f"udpout:127.0.0.1:{udp_port}", "--set", "nav.align_s=3"]
    conn = gcs(udp_port)
    with hilnav_process(*args) as p:
        _wait(conn, "ODOMETRY", 60.0)
        before = collect(conn, 2.0, {"ODOMETRY", "ALTITUDE"})
        conn.target_system, conn.target_component = 1, 191
        conn.mav.command_long_send(1, 191, 511, 0, 331, 20000, 0, 0, 0, 0, 0)  # ODOMETRY at 50 Hz
        conn.mav.param_set_send(1, 191, b"NAV_C1", 3.4e38, 9)
        got = collect(conn, 3.0, {"ODOMETRY", "ALTITUDE", "COMMAND_ACK", "PARAM_VALUE"})
        p.kill()
        out, _ = p.communicate(timeout=30)
    acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == 511]
    assert acks and acks[0].result == 0, out[-2000:]
    pv = [m for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == "NAV_C1"]
    assert pv and math.isfinite(pv[0].param_value) and pv[0].param_value < 12.0  # refused: the held value
    odo0 = [m for m in before if m.get_type() == "ODOMETRY"]
    assert np.median(np.diff([m.time_usec for m in odo0])) / 1e6 == pytest.approx(1 / 30, rel=0.1)
    odo1 = [m for m in got if m.get_type() == "ODOMETRY"]
    t1 = np.array([m.time_usec for m in odo1]) / 1e6
    late = t1 > t1[0] + 0.5 * speed  # after the command has surely arrived (0.5 s of wall time)
    assert np.median(np.diff(t1[late])) == pytest.approx(0.02, rel=0.1)  # the grid followed: 50 Hz
    alt1 = np.array([m.time_usec for m in got if m.get_type() == "ALTITUDE"]) / 1e6
    assert np.median(np.diff(alt1)) == pytest.approx(0.05, rel=0.1)  # ALTITUDE still 20 Hz after NAV_C1
    accepted = [px4_ekf2_ev_height(o) for o in map(px4_handle_message_odometry, odo1) if o is not None]
    assert accepted and all(a is not None for a in accepted)
    assert {m.reset_counter for m in odo1} == {1}


def _packed(count: int) -> bytes:
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, 200, 1)
    out = b""
    for i in range(count):
        out += bytes(common.MAVLink_command_long_message(1, 191, 31000 + i % 50, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


@pytest.mark.slow
def test_altitude_keeps_its_rate_under_a_flood_of_packed_commands():
    """A ground station on udpin, and a second sender flooding 4 KB and 60 KB datagrams of COMMAND_LONGs
    for 5 s: ALTITUDE (20 Hz) keeps at least 90 % of its messages and has no gap over 0.25 s."""
    port = free_udp_port()
    args = ["--sim", "--duration", "40", "--mavlink", f"udpin:127.0.0.1:{port}", "--set", "nav.align_s=2"]
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.settimeout(0.2)
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, 255, 190)
    hb = bytes(common.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))
    parser = common.MAVLink(None, 255, 190)
    alt_rx: list[float] = []

    def receive(until: float) -> None:
        while time.monotonic() < until:
            try:
                data = station.recv(65535)
            except TimeoutError:
                station.sendto(hb, ("127.0.0.1", port))
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "ALTITUDE":
                    alt_rx.append(time.monotonic())

    small, big = _packed(4000 // 45), _packed(60000 // 45)
    stop = threading.Event()

    def flood() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            n = 0
            while not stop.is_set():
                s.sendto(big if n % 4 == 0 else small, ("127.0.0.1", port))
                n += 1
                if n % 20 == 0:
                    time.sleep(0.01)  # ~2000 datagrams a second: some 100 000 commands a second

    with hilnav_process(*args) as p:
        t_end = time.monotonic() + 25.0
        while time.monotonic() < t_end and len(alt_rx) < 10:  # admitted and navigating
            station.sendto(hb, ("127.0.0.1", port))
            receive(time.monotonic() + 0.5)
        assert alt_rx, "no ALTITUDE from hilnav on udpin"
        receive(time.monotonic() + 5.0)
        t0 = time.monotonic()
        th = threading.Thread(target=flood, daemon=True)
        th.start()
        receive(t0 + 5.0)
        stop.set()
        th.join(2.0)
        p.kill()
        out, _ = p.communicate(timeout=30)
    station.close()
    rx = np.array(alt_rx)
    base = rx[(rx >= t0 - 5.0) & (rx < t0)]
    during = rx[(rx >= t0) & (rx < t0 + 5.0)]
    print(f"flood: ALTITUDE {len(base)} in the 5 s before, {len(during)} during; longest gap "
          f"{np.diff(during).max():.3f} s")  # the figures, with pytest -s
    assert len(base) >= 85, (len(base), out[-2000:])  # 20 Hz before the flood
    assert len(during) >= 0.9 * len(base), (len(during), len(base))
    assert np.diff(during).max() < 0.25, np.diff(during).max()


@pytest.mark.slow
def test_hil_out_feeds_hil_in_and_the_altitude_follows_the_truth():
    speed, sim_s = 5.0, 90.0
    hil_port, out_port = free_udp_port(), free_udp_port()
    conn = gcs(out_port)
    second = ["--hil-in", f"udpin:127.0.0.1:{hil_port}", "--mavlink", f"udpout:127.0.0.1:{out_port}",
              "--set", "mavlink.rates.odometry=10", "--duration", str(sim_s / speed + 30.0)]
    first = ["--sim", "--speed", str(speed), "--duration", str(sim_s), "--hil-out", f"udpout:127.0.0.1:{hil_port}",
             "--mavlink", f"udpout:127.0.0.1:{free_udp_port()}"]
    with hilnav_process(*second) as p2:
        _wait(conn, "HEARTBEAT", 60.0)  # the start-up of a second interpreter on a loaded host
        with hilnav_process(*first) as p1:
            msgs = collect(conn, sim_s / speed + 25.0, {"ALTITUDE", "ODOMETRY"}, until_exit=p1)
            out1, _ = p1.communicate(timeout=30)
        p2.kill()
        out2, _ = p2.communicate(timeout=30)
    assert p1.returncode == 0, out1[-2000:]
    alts = [m for m in msgs if m.get_type() == "ALTITUDE"]
    odo = [m for m in msgs if m.get_type() == "ODOMETRY"]
    assert len(alts) > 20 * (sim_s - 20.0) * 0.8, (len(alts), out2[-2000:])
    world, _ = make_sim_world(SimConfig())
    t_alt = np.array([m.time_usec for m in alts]) / 1e6  # the first one's sample time, carried by HIL
    err = np.array([m.altitude_amsl for m in alts]) - np.array([world.altitude_m(x) for x in t_alt])
    t_odo = np.array([m.time_usec for m in odo]) / 1e6
    sig = np.array([math.sqrt(m.pose_covariance[11]) for m in odo])
    s = sig[np.clip(np.searchsorted(t_odo, t_alt), 0, len(t_odo) - 1)] + 0.05  # + NMEA altitude resolution
    print(f"hil chain: {len(alts)} ALTITUDE, {np.mean(np.abs(err) < s):.0%} inside 1σ, "
          f"{np.mean(np.abs(err) < 3 * s):.0%} inside 3σ, max |err| {np.abs(err).max():.2f} m, "
          f"mean 1σ {s.mean():.2f} m")
    # the same statistics as test_service_sim (a Gaussian: 68 % inside 1σ, 99.7 % inside 3σ)
    assert np.mean(np.abs(err) < s) > 0.45, (np.abs(err).max(), s.mean())
    assert np.mean(np.abs(err) < 3 * s) > 0.85
    assert np.ptp([world.altitude_m(x) for x in t_alt]) > 10.0  # the truth moved: not a static test
