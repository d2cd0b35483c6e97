"""`hilnav --sim --profile px4` into a real PX4 (SITL, SIH quadrotor, ../shared/px4sitl): what EKF2 does with
the height, judged from PX4's own ULog, not from the message's fields.

On the ground: hilnav's simulated vehicle (``vertical1d``, started 10 s before the end of its climb) rises some 25 m
and levels off while SIH's sits still, so PX4's height can only move because of hilnav's. EKF2 fuses
EV height (``estimator_aid_src_ev_hgt``) at the variance hilnav sent, and PX4's height follows hilnav's
once level; PX4's timesync with hilnav converges; hilnav drops none of PX4's messages.
Skipped when ../shared/px4sitl is absent. Figures with ``pytest -s``.
"""

from __future__ import annotations

import importlib.util
import math
import os
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from . import px4sih
from .conftest import free_udp_port, hilnav_process

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not px4sih.available(), reason="PX4 SITL (../shared/px4sitl/bin/px4) absent"),
]
pytest.importorskip("pyulog")

os.environ.setdefault("MAVLINK20", "1")

#: hilnav's run (seconds of its clock): start-up and alignment, the last 5 s of the climb, level flight
RUN_S = 40.0
#: after the first EV sample PX4 logged: from here on hilnav's vehicle is level (the climb ends 10 s after
#: its start, the in-flight alignment's 1σ has settled)
LEVEL_AFTER_S = 15.0


def _capture(sock: socket.socket, t_end: float, out: list[Any]) -> None:
    from pymavlink.dialects.v20 import common

    parser = common.MAVLink(None, 255, 190)
    while time.monotonic() < t_end:
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        out.extend(m for m in parser.parse_buffer(data) or [] if m.get_type() == "ODOMETRY")


def _counters(log: str) -> dict[str, Any]:
    import ast

    line = next(ln for ln in reversed(log.splitlines()) if "counters: " in ln)
    return dict(ast.literal_eval(line.split("counters: ", 1)[1]))


def _match_observations(ev: dict[str, Any], vo: dict[str, Any]) -> np.ndarray:
    """For each EKF2 EV-height fusion, the index of the vehicle_visual_odometry sample it came from: the
    one within 0.5 s whose z equals the observation (EKF2 keeps z as sent with EKF2_HGT_REF = 3), -1 if none."""
    ts, z = vo["timestamp_sample"].astype(np.int64), vo["position[2]"]
    out = np.full(len(ev["timestamp_sample"]), -1)
    for k, (t, obs) in enumerate(zip(ev["timestamp_sample"].astype(np.int64), ev["observation"])):
        lo, hi = np.searchsorted(ts, [t - 500_000, t + 500_000])
        hit = np.nonzero(np.abs(z[lo:hi] - obs) < 1e-6)[0]
        if len(hit):
            out[k] = lo + hit[0]
    return out


def _unmatched_report(ev: dict[str, Any], vo: dict[str, Any], fl: dict[str, Any], miss: np.ndarray,
                      log_text: str) -> str:
    """Why EKF2's EV-height observations stopped being the z hilnav sent, for the failure message: when
    they start, how far each is from the nearest sent z (a slowly moving offset is EKF2's EV height bias
    estimate, i.e. EV no longer its height reference), EKF2's height sources meanwhile, and PX4's own
    words about time jumps and height resets."""
    t0 = vo["timestamp"][0]
    ts, z = vo["timestamp_sample"].astype(np.int64), vo["position[2]"]
    k = np.nonzero(miss)[0]
    if not k.size:
        return f"{int(miss.sum())} unmatched"
    near = []
    for i in k[:: max(1, k.size // 12)]:
        t = int(ev["timestamp_sample"][i])
        lo, hi = np.searchsorted(ts, [t - 500_000, t + 500_000])
        near.append((round(float(ev["timestamp"][i] - t0) / 1e6, 1),
                     round(float(np.min(np.abs(z[lo:hi] - ev["observation"][i]))), 4) if hi > lo else None))
    first = ev["timestamp"][k[0]]
    after = fl["timestamp"] >= first
    flags = {f: bool(fl[f][after].all()) for f in ("cs_ev_hgt", "cs_baro_hgt", "cs_gps_hgt") if f in fl}
    words = [ln for ln in log_text.splitlines() if any(w in ln.lower() for w in ("jump", "hgt", "height", "reset"))]
    return (f"{k.size} level fusions unmatched from {(first - t0) / 1e6:.1f} s after the "
            f"first EV sample; (s, |observation - nearest sent z| m): {near}; height flags all-true from "
            f"then: {flags}; PX4 said: {words[-12:]}")


def test_px4_ekf2_fuses_hilnav_height_at_its_variance_and_follows_it(tmp_path: Path) -> None:
    px4sih.judge_flights(_fly_on_the_ground, _judge_on_the_ground, LEVEL_AFTER_S, tmp_path)


def _fly_on_the_ground(tmp_path: Path) -> dict[str, Any]:
    capture_port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", capture_port))
    sock.settimeout(0.2)
    sent: list[Any] = []
    with px4sih.px4_sih(tmp_path / "px4") as px4:
        args = ["--sim", "--profile", "px4", "--duration", str(RUN_S), "--sim-start", "95",
                "--mavlink", f"udpout:127.0.0.1:{px4.onboard_port}", "--mavlink", f"udpout:127.0.0.1:{capture_port}",
                "--set", "sim.profile='vertical1d'", "--set", "nav.align_s=2",
                "--set", f"mavlink.system_id={px4.system_id}", "--set", f"mavlink.state_dir='{tmp_path / 'state'}'"]
        with hilnav_process(*args) as p:
            t_end = time.monotonic() + RUN_S + 60.0
            while p.poll() is None and time.monotonic() < t_end:
                _capture(sock, time.monotonic() + 1.0, sent)
            out, _ = p.communicate(timeout=30)
        assert p.returncode == 0, out[-3000:]
        time.sleep(1.0)  # the last EV samples into the log (PX4 closes it at shutdown)
    sock.close()
    assert len(px4.ulogs()) == 1, "PX4 wrote no ULog (or several)"
    d: dict[str, Any] = px4sih.read_ulog(px4.ulogs()[0], ["vehicle_visual_odometry", "estimator_aid_src_ev_hgt",
                                                           "vehicle_local_position", "estimator_status_flags",
                                                           "timesync_status"])
    d.update(sent=sent, counters=_counters(out)["mavlink"], log=px4.log_text())
    return d


def _judge_on_the_ground(d: dict[str, Any]) -> None:
    vo, ev, lp, fl = (d[k] for k in ("vehicle_visual_odometry", "estimator_aid_src_ev_hgt",
                                     "vehicle_local_position", "estimator_status_flags"))
    sent, counters = d["sent"], d["counters"]

    # 1. every EV sample PX4 logged is one hilnav sent, its variance the σz² hilnav sent
    sent_pairs = {(np.float32(m.z), np.float32(m.pose_covariance[11])) for m in sent}
    assert len(sent) > 25 * (RUN_S - 10.0), len(sent)
    got_pairs = list(zip(vo["position[2]"], vo["position_variance[2]"]))
    assert np.mean([(np.float32(a), np.float32(b)) in sent_pairs for a, b in got_pairs]) > 0.99
    assert np.all(np.isnan(vo["q[0]"])), "PX4 took an attitude from hilnav's ODOMETRY"

    # 2. EKF2 fuses each at that variance (the old message: 10^6 m²)
    t0 = vo["timestamp"][0]
    level = ev["timestamp"] >= t0 + LEVEL_AFTER_S * 1e6
    j = _match_observations(ev, vo)
    matched = level & (j >= 0)
    assert matched.sum() > 0.9 * level.sum() > 0, _unmatched_report(ev, vo, fl, level & (j < 0), d["log"])
    ratio = ev["observation_variance"][matched] / vo["position_variance[2]"][j[matched]]
    fused = ev["fused"][level].astype(bool)
    sigma2 = vo["position_variance[2]"][j[matched]]
    print(f"\nPX4 EV height: {len(vo['timestamp'])} EV samples, {level.sum()} fusions once level, "
          f"{fused.mean():.1%} fused; observation_variance / hilnav's σz²: median {np.median(ratio):.4f} "
          f"(1..99 % {np.percentile(ratio, 1):.4f}..{np.percentile(ratio, 99):.4f}); σz² median "
          f"{np.median(sigma2):.4f} m²; EKF2 median {np.median(ev['observation_variance'][matched]):.4f} m²")
    assert np.median(ratio) == pytest.approx(1.0, abs=1e-3)
    assert np.percentile(ratio, 95) < 1.01
    assert fused.mean() > 0.98
    flags = (fl["timestamp"] >= t0 + LEVEL_AFTER_S * 1e6) & (fl["timestamp"] <= vo["timestamp"][-1])
    assert fl["cs_ev_hgt"][flags].all(), "EV height not in use while hilnav sent it"
    assert not fl["cs_baro_hgt"][flags].any() and not fl["cs_gps_hgt"][flags].any()

    # 3. PX4's height follows hilnav's: hilnav's vehicle rose while SIH's sat on the ground
    lvl = (lp["timestamp"] >= t0 + LEVEL_AFTER_S * 1e6) & (lp["timestamp"] <= vo["timestamp"][-1])
    z_ev = np.interp(lp["timestamp"][lvl], vo["timestamp"], vo["position[2]"])
    dz = lp["z"][lvl] - z_ev
    rise_m = -float(np.min(vo["position[2]"]))
    print(f"PX4 z - hilnav z once level: rms {np.sqrt(np.mean(dz**2)):.3f} m, max {np.abs(dz).max():.3f} m; "
          f"hilnav z rose {rise_m:.1f} m, PX4 z to {-lp['z'][lvl].min():.1f} m (SIH on the ground)")
    assert rise_m > 10.0
    assert np.sqrt(np.mean(dz**2)) < 0.2 and np.abs(dz).max() < 0.6

    # 4. timesync took effect: PX4 stamps EV samples with hilnav's sample time (not their arrival), and
    #    its stamp agrees with the arrival less hilnav's latency
    lag_ms = (vo["timestamp"].astype(np.int64) - vo["timestamp_sample"].astype(np.int64)) / 1e3
    late = vo["timestamp"] >= t0 + LEVEL_AFTER_S * 1e6
    synced = lag_ms[late] != 0.0
    resets = px4sih.timesync_reset_count(d["log"])
    print(f"PX4 timesync: {synced.mean():.0%} of the EV samples stamped with hilnav's time after "
          f"{LEVEL_AFTER_S:.0f} s; arrival - stamp median {np.median(lag_ms[late][synced]):.1f} ms "
          f"(5..95 % {np.percentile(lag_ms[late][synced], 5):.1f}..{np.percentile(lag_ms[late][synced], 95):.1f})"
          f"; {resets} timesync resets")
    # PX4 converges only on round trips under 10 ms (Timesync.hpp MAX_RTT_SAMPLE), so how soon depends on
    # the host's load: the last quarter of the samples was 66-100 % synchronised in the suite here (the
    # whole run 32-100 %). Before the fix no sample was: the check is that it takes effect
    tail = synced[-max(1, synced.size // 4):]
    print(f"PX4 timesync: the last quarter of the EV samples {tail.mean():.0%} synchronised")
    assert synced.any() and tail.mean() > 0.25

    # 5. nothing of PX4's was dropped, no reply refused
    print(f"hilnav MAVLink: received {counters['received']}, input_dropped {counters['input_dropped']}, "
          f"replies_limited {counters['replies_limited']}")
    assert counters["input_dropped"] == 0 and counters["replies_limited"] == 0
    assert math.isfinite(float(np.median(sigma2)))


#: the flight: PX4's take-off altitude (MIS_TAKEOFF_ALT, m above home), the hold after reaching it
TAKEOFF_M = 5.0
HOLD_S = 20.0


def _wait_for(px4: px4sih.Px4Sih, topic: str, field: str, value: str, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        text = px4.command("listener", topic, "-n", "1")
        if any(ln.split(":")[0].strip() == field and ln.split(":", 1)[1].strip() == value
               for ln in text.splitlines() if ":" in ln):
            return True
        time.sleep(0.5)
    return False


@pytest.mark.skipif(importlib.util.find_spec("sim.livetruth") is None,
                    reason="needs hilnav --sim-truth (issue 28's sim-truth layer, sim.livetruth)")
def test_px4_sih_takes_off_holds_and_lands_on_hilnav_height(tmp_path: Path) -> None:
    """The whole chain: SIH's physics -> HIL_STATE_QUATERNION -> hilnav's simulated chips (sim.px4truth)
    -> the drivers -> the estimator -> ODOMETRY -> EKF2 (EV height its only height source and
    reference) -> PX4's altitude controller. Judged from PX4's ULog: vehicle_local_position.z against
    vehicle_local_position_groundtruth.z while airborne (the ArduPilot test's targets: rms <= 0.5 m,
    max <= 1.5 m), the hold within 1 m of the take-off altitude, EKF2's EV-height observation variance
    against hilnav's σz²."""
    px4sih.judge_flights(_fly_take_off_and_land, _judge_take_off_and_land, 5.0, tmp_path)


def _fly_take_off_and_land(tmp_path: Path) -> dict[str, Any]:
    params = dict(px4sih.EV_HEIGHT_PARAMS, MIS_TAKEOFF_ALT=str(TAKEOFF_M))
    with px4sih.px4_sih(tmp_path / "px4", params) as px4:
        # PX4 latches onto the first sender on its onboard link: hilnav listens where PX4 sends from boot,
        # one link for the truth in and the ODOMETRY out
        url = f"udpin:127.0.0.1:{px4.onboard_remote_port}"
        args = ["--sim", "--profile", "px4", "--sim-truth", url, "--mavlink", url, "--duration", "150",
                "--set", "nav.align_s=2", "--set", f"mavlink.system_id={px4.system_id}",
                "--set", f"mavlink.state_dir='{tmp_path / 'state'}'"]
        with hilnav_process(*args) as p:
            ready = _wait_for(px4, "estimator_status_flags", "cs_ev_hgt", "True", 40.0)
            if ready:
                time.sleep(3.0)  # hilnav's σz settles after its alignment
                px4.command("commander", "arm")
                time.sleep(1.0)
                px4.command("commander", "takeoff")
                time.sleep(TAKEOFF_M / 1.0 + 4.0 + HOLD_S)  # the climb (about 1 m/s), then the hold
                px4.command("commander", "land")
                landed = _wait_for(px4, "vehicle_land_detected", "landed", "True", 30.0)
            p.terminate()
            out, _ = p.communicate(timeout=30)
        assert ready, f"EKF2 never used hilnav's height; hilnav:\n{out[-3000:]}\nPX4:\n{px4.log_text()[-2000:]}"
        assert landed, "PX4 did not land within 30 s"
        time.sleep(1.0)
    assert "Traceback" not in out, out[-3000:]
    d: dict[str, Any] = px4sih.read_ulog(px4.ulogs()[0], [*FLIGHT_TOPICS, "timesync_status"])
    d["log"] = px4.log_text()
    return d


FLIGHT_TOPICS = ("vehicle_local_position", "vehicle_local_position_groundtruth", "estimator_aid_src_ev_hgt",
                 "vehicle_visual_odometry", "estimator_status_flags", "vehicle_land_detected")


def _judge_take_off_and_land(d: dict[str, Any]) -> None:
    lp, gt, ev, vo, fl, ld = (d[k] for k in FLIGHT_TOPICS)
    t0, t1 = vo["timestamp"][0], vo["timestamp"][-1]

    # airborne: vehicle_land_detected.landed false, while hilnav sent
    air = (np.interp(lp["timestamp"], ld["timestamp"], ld["landed"].astype(float)) < 0.5)
    air &= (lp["timestamp"] >= t0) & (lp["timestamp"] <= t1)
    air_s = air.sum() / (len(lp["timestamp"]) / ((lp["timestamp"][-1] - lp["timestamp"][0]) / 1e6))
    z_true = np.interp(lp["timestamp"], gt["timestamp"], gt["z"])
    err = lp["z"][air] - z_true[air]
    rms, worst = float(np.sqrt(np.mean(err**2))), float(np.abs(err).max())

    # the hold: from 10 s after the truth first reached 80 % of the take-off altitude, for 10 s
    t_up = gt["timestamp"][np.argmax(gt["z"] < -0.8 * TAKEOFF_M)]
    hold = (gt["timestamp"] >= t_up + 10e6) & (gt["timestamp"] <= t_up + 20e6)
    hold_dev = float(np.abs(-gt["z"][hold] - TAKEOFF_M).max())

    # EKF2's EV height: the only height source, fused at hilnav's σz²
    on = (fl["timestamp"] >= t0 + 5e6) & (fl["timestamp"] <= t1)
    evw = (ev["timestamp"] >= t0 + 5e6) & (ev["timestamp"] <= t1)
    j = _match_observations(ev, vo)
    m = evw & (j >= 0)
    ratio = ev["observation_variance"][m] / vo["position_variance[2]"][j[m]]
    print(f"\nPX4 SIH flight: airborne {air_s:.0f} s, truth up to {-gt['z'].min():.2f} m; PX4 z - truth z "
          f"airborne rms {rms:.3f} m, max {worst:.3f} m; hold within {hold_dev:.2f} m of {TAKEOFF_M:.0f} m; "
          f"EKF2 EV-height observation_variance median {np.median(ev['observation_variance'][m]):.4f} m², "
          f"hilnav σz² median {np.median(vo['position_variance[2]'][j[m]]):.4f} m² (ratio median "
          f"{np.median(ratio):.4f}); fused {ev['fused'][evw].mean():.1%}; test_ratio <= 1 in "
          f"{np.mean(ev['test_ratio'][evw] <= 1.0):.1%}")
    assert air_s > HOLD_S, air_s
    assert -gt["z"].min() > 0.8 * TAKEOFF_M
    assert rms <= 0.5 and worst <= 1.5, (rms, worst)
    assert hold_dev <= 1.0, hold_dev
    assert fl["cs_ev_hgt"][on].all() and not fl["cs_baro_hgt"][on].any() and not fl["cs_gps_hgt"][on].any()
    assert m.sum() > 0.9 * evw.sum() > 0
    assert np.median(ratio) == pytest.approx(1.0, abs=1e-3)
    assert ev["fused"][evw].mean() > 0.98 and np.mean(ev["test_ratio"][evw] <= 1.0) >= 0.95
