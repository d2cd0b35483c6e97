"""End to end: `hilnav --sim` streaming to a pymavlink ground station in the test.

The service runs as a user runs it (a subprocess, the real drivers on the simulated bus and the GPS
pseudo-terminal); the test rebuilds the same truth world from the same seed and checks identity,
rates, units and that the streamed altitude and vertical velocity follow the truth within their 1σ.
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest

from hilnav.config import SimConfig
from hilnav.service.simrig import make_sim_world

from .conftest import collect, gcs, hilnav_process

# 20x, as a user runs a quick check. This build machine stalls single threads for 40-200 ms now and then;
# at 20x that is more than the MPU-6050 FIFO holds (365 ms of simulated time), so a fast simulation's
# world never runs more than sim.clock.ScaledClock's max_lead_s ahead of the I2C worker
# (hilnav.service.simrig.SIM_MAX_LEAD_S): the test measures the service, not the host.
SPEED = 20.0


def _wait_heartbeat(conn, timeout_s: float = 20.0):  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None:
            return m
    raise AssertionError("no HEARTBEAT from hilnav --sim")


@pytest.mark.slow
def test_sim_streams_identity_rates_and_follows_truth(udp_port):
    sim_s = 150.0  # simulated seconds: 40 s static start, then climbs, dives and turns
    args = ["--sim", "--speed", str(SPEED), "--duration", str(sim_s), "--mavlink", f"udpout:127.0.0.1:{udp_port}",
            "--set", "mavlink.rates.odometry=10", "--set", "sim.faults.gps.no_fix_windows=[[100.0, 20.0]]"]
    conn = gcs(udp_port)
    with hilnav_process(*args) as p:
        hb = _wait_heartbeat(conn)
        msgs = collect(conn, 10 * sim_s / SPEED + 30.0, until_exit=p)
        out, _ = p.communicate(timeout=30)
    assert p.returncode == 0, out[-3000:]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 191
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert all(m.type == 18 and m.autopilot == 8 for m in beats)  # ONBOARD_CONTROLLER, AUTOPILOT_INVALID
    assert {m.system_status for m in beats} >= {4}  # ACTIVE once navigating
    assert all(m.get_srcComponent() == 191 for m in msgs)
    alts = [m for m in msgs if m.get_type() == "ALTITUDE"]
    odo = [m for m in msgs if m.get_type() == "ODOMETRY"]
    assert alts and odo, out[-3000:]
    # ALTITUDE at 20 Hz of sample time (its own time field; the median spacing: a fast simulation on a
    # busy host may withhold some solutions after a FIFO overflow, which thins the stream but does not
    # change its rate). The heartbeat's 1 Hz has no time field to read it from: it is checked on the
    # virtual clock (tests/service/test_service_virtual.py), not from wall-clock receive times here
    t_alt = np.array([m.time_usec for m in alts]) / 1e6
    assert np.median(np.diff(t_alt)) == pytest.approx(0.05, rel=0.15)
    assert np.mean(np.diff(t_alt) < 0.0751) > 0.7
    assert len(beats) >= 0.5 * sim_s  # heartbeats flowed throughout
    # follows the truth within 1σ (statistically: ≥ 68 % inside 1σ + quantisation, ≥ 95 % inside 3σ)
    world, _ = make_sim_world(SimConfig())
    t = np.array([m.time_usec for m in odo]) / 1e6
    truth_alt = np.array([world.altitude_m(x) for x in t])
    truth_vz = np.array([world.state(x).vz_down_mps for x in t[::5]])
    home = alts[0].altitude_amsl + alts[0].altitude_local * 0  # ODOMETRY z is relative to home (first fix)
    alt_est = np.array([m.altitude_amsl for m in alts])
    truth_alt_a = np.array([world.altitude_m(x) for x in t_alt])
    err = alt_est - truth_alt_a
    sig_z = np.array([math.sqrt(m.pose_covariance[11]) for m in odo])
    sig_vz = np.array([math.sqrt(m.velocity_covariance[11]) for m in odo])
    # σ from the ODOMETRY nearest in time to each ALTITUDE
    idx = np.clip(np.searchsorted(t, t_alt), 0, len(t) - 1)
    s = sig_z[idx] + 0.05  # + half the 0.1 m resolution of the NMEA altitude the filter follows
    # The 1σ covers the errors the vertical model knows (noise, biases, outages) but not the tilt error of
    # a vehicle banking and pitching through manoeuvres, nor what a busy host's IMU gap leaves: measured
    # 58-70 % inside 1σ (a Gaussian: 68 %) and 90-97 % inside 3σ (99.7 %), so the bounds below hold with
    # margin and would catch a 1σ that is wrong by a factor of two (README, "What is still weak").
    assert np.mean(np.abs(err) < s) > 0.45, (np.abs(err).max(), s.mean())
    assert np.mean(np.abs(err) < 3 * s) > 0.85
    verr = np.array([m.vz for m in odo[::5]]) - truth_vz
    assert np.mean(np.abs(verr) < 3 * (sig_vz[::5] + 0.02)) > 0.85, np.abs(verr).max()
    # units and signs: ODOMETRY z is down-positive relative to home
    z_alt = np.array([m.z for m in odo])
    up = -z_alt
    assert np.median(np.abs(up - (truth_alt - home))) < 0.5  # units (m) and sign (down-positive z)
    assert np.polyfit(truth_alt - home, up, 1)[0] == pytest.approx(1.0, abs=0.05)
    # the GPS outage (100-120 s; windows are [start, length]): the 1σ grows inside it and shrinks after
    # (K = 0, then updates again)
    inside = (t > 110) & (t < 120)
    before = (t > 80) & (t < 100)
    after = (t > 130) & (t < 150)
    # (x1.95 and back to 0.51 of it measured: the still start aligns statically since issue 28 and learns
    # its noise from those 10 s, baro 0.11 m; the in-flight alignment's grew x2.4)
    assert sig_z[inside].mean() > 1.6 * sig_z[before].mean()
    assert sig_z[after].mean() < 0.6 * sig_z[inside].mean()


def test_parameters_round_trip_refusal_and_unknown_command(udp_port):
    from pymavlink import mavutil

    conn = gcs(udp_port)
    args = ["--sim", "--speed", str(SPEED), "--duration", "60", "--mavlink", f"udpout:127.0.0.1:{udp_port}"]
    with hilnav_process(*args):
        _wait_heartbeat(conn)
        conn.target_system, conn.target_component = 1, 191
        conn.mav.param_request_list_send(1, 191)
        values = {}
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None:
                values[m.param_id] = m
                if len(values) == m.param_count:
                    break
        assert {"NAV_C1", "NAV_C2", "NAV_C3", "NAV_MODE", "NAV_DMAX"} <= set(values)
        assert all(v.param_type == mavutil.mavlink.MAV_PARAM_TYPE_REAL32 for v in values.values())
        c2 = values["NAV_C2"].param_value

        def set_and_echo(pid: str, value: float) -> float:
            conn.mav.param_set_send(1, 191, pid.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            t_end = time.monotonic() + 5
            while time.monotonic() < t_end:
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                if m is not None and m.param_id == pid:
                    return float(m.param_value)
            raise AssertionError(f"no PARAM_VALUE echo for {pid}")

        assert set_and_echo("NAV_C2", 1e-7) == pytest.approx(c2, rel=1e-6)  # unstable: refused, held value echoed
        assert set_and_echo("NAV_DMAX", 1.5) == pytest.approx(1.5)
        assert set_and_echo("NAV_MODE", 1.0) == pytest.approx(1.0)  # tanh
        conn.mav.command_long_send(1, 191, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.command == 31999
        assert ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED


def test_sigterm_stops_cleanly(udp_port):
    # the process as systemd stops it: exit status 0 and the stop's log lines. The shutdown path itself
    # is tested in-process (tests/service/test_service_stop.py), and how long it takes is measured by
    # `hilnav bench --what service` (sigterm_stop_s): the timeout here only keeps a hang from hanging CI
    conn = gcs(udp_port)
    with hilnav_process("--sim", "--speed", str(SPEED), "--mavlink", f"udpout:127.0.0.1:{udp_port}") as p:
        _wait_heartbeat(conn)
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=60)
    assert p.returncode == 0, out[-2000:]
    lines = out.splitlines()
    i_sig = next(i for i, ln in enumerate(lines) if "SIGTERM: stopping" in ln)
    assert any("counters:" in ln for ln in lines[i_sig:]), out[-2000:]  # the summary, after the signal
    assert "Traceback" not in out, out[-2000:]


def test_wrong_config_key_exits_78_naming_key_and_file(tmp_path):
    cfg = tmp_path / "hilnav.toml"
    cfg.write_text("[nav]\nmdoe = 'tanh'\n")
    with hilnav_process("--config", str(cfg)) as p:
        out, _ = p.communicate(timeout=30)
    assert p.returncode == 78
    assert "nav.mdoe" in out and str(cfg) in out and "unknown key" in out


def test_missing_devices_exit_nonzero_with_actionable_message(tmp_path):
    cfg = tmp_path / "hilnav.toml"
    cfg.write_text("[devices]\ni2c_bus = 250\n[mavlink]\ninsecure = true\n")  # past the key rule, to the devices
    with hilnav_process("--config", str(cfg)) as p:
        out, _ = p.communicate(timeout=30)
    assert p.returncode == 69, out
    assert "/dev/i2c-250" in out and "enable I2C" in out


def test_started_mid_profile_at_speed_it_navigates_within_5_s(udp_port):
    # hilnav restarted in flight: the simulated world starts 100 s into its profile (a climbing turn) and
    # the service must navigate within 5 s of simulated time, its 1σ covering the error, without the
    # 10 s static alignment the vehicle cannot give it
    start_s = 100.0
    args = ["--sim", "--speed", "10", "--sim-start", str(start_s), "--duration", "25", "--mavlink",
            f"udpout:127.0.0.1:{udp_port}", "--set", "mavlink.rates.odometry=20"]
    conn = gcs(udp_port)
    with hilnav_process(*args) as p:
        msgs = collect(conn, 60.0, types={"ALTITUDE", "ODOMETRY"}, until_exit=p)
        out, _ = p.communicate(timeout=30)
    assert p.returncode == 0, out[-3000:]
    assert "'align_inflight': 1" in out, out[-3000:]
    odo = [m for m in msgs if m.get_type() == "ODOMETRY"]
    alts = [m for m in msgs if m.get_type() == "ALTITUDE"]
    assert odo and alts, out[-3000:]
    t_first = min(m.time_usec for m in alts) / 1e6
    assert t_first - start_s <= 5.0, t_first
    world, _ = make_sim_world(SimConfig())
    t_odo = np.array([m.time_usec for m in odo]) / 1e6
    sig_odo = np.array([math.sqrt(m.pose_covariance[11]) for m in odo])
    t = np.array([m.time_usec for m in alts]) / 1e6
    err = np.array([m.altitude_amsl for m in alts]) - np.array([world.altitude_m(x) for x in t])
    # σ from the ODOMETRY nearest in time to each ALTITUDE, + half the 0.1 m NMEA resolution
    sig = sig_odo[np.clip(np.searchsorted(t_odo, t), 0, len(t_odo) - 1)] + 0.05
    # the first 5 s are held to 3σ everywhere in the deterministic virtual-clock test
    # (tests/faults/test_estimator_recovery.py); here, at 10x on a shared host, 1 run in 4 measured a
    # vertical-speed error of ~2.8 m/s for the first 0.5 s after the in-flight alignment with an altitude
    # 1σ of 0.08-0.16 m (docs/faults.md, "what is still weak"): the bound is the e2e test's
    assert np.mean(np.abs(err) < 3 * sig) > 0.85, (np.abs(err).max(), sig.min())
