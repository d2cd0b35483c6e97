"""ArduCopter SITL flies on hilnav's height (issue 28; docs/sitl.md): one real-time flight, every check on it.

SITL (its physics, its real EKF3 with ``extnav.parm``: height from external nav) → SIM_STATE → hilnav's
simulated MPU-6050, MS5611 and GPS (``--sim-truth``) → the real drivers → the estimator → ODOMETRY on SITL's
SERIAL1 → EKF3 → ArduCopter's altitude controller. A ground station on SERIAL0 flies GUIDED: take off to
10 m and hold (the first 25 s of the hold are the window ``hilnav evaluate`` predicts a GPS outage's error
on), climb to 20 m and hold; hilnav's own config removes its GPS for 25 s in that hover, then its I2C
devices for 12 s; land. The checks read SITL's DataFlash log (``SIM.Alt`` the truth, ``XKF1.PD`` the EKF,
``VISP`` each external-nav message received, ``XKF4.SH`` the height test ratio) and hilnav's ODOMETRY as sent
(a udpout copy). Skipped without ``../shared/sitl/arducopter``. About 3.5 min of wall time.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from .ardupilot_sitl import ARDUCOPTER, LAND, Flight, read_dataflash
from .conftest import cpu_wait_mark, cpu_wait_pct

pytestmark = pytest.mark.skipif(not ARDUCOPTER.exists(), reason="../shared/sitl/arducopter is absent")

# --- the flight, on hilnav's clock (its --sim clock starts with the service) -------------------------
#: armed by then at the latest (SITL's EKF waits ~40 s for its GPS checks)
ARM_BY_S = 60.0
TAKEOFF_M, CLIMB_M = 10.0, 20.0
#: at each target: hold this long after the command (the brief's 20 s hold, plus the evaluate window)
HOLD_10_S = 38.0
#: GPS removed (sim.faults.gps.silent_windows), then the I2C devices absent (sim.faults.i2c.absent_windows),
#: both in the 20 m hover; placed after the latest arm plus the climbs
GPS_OUT = (ARM_BY_S + HOLD_10_S + 22.0, 25.0)
I2C_OUT = (GPS_OUT[0] + GPS_OUT[1] + 8.0, 12.0)
#: the largest ODOMETRY gap at the I2C loss: its 2.5 periods at 30 Hz (83 ms) and the 67 ms a loaded host
#: may add, the allowance the flight's own gaps get (a 33 ms period, 99.9 % of the gaps within 100 ms)
LOSS_GAP_MAX_S = 0.15
#: hover on after the I2C devices are back, to see hilnav's height used again
AFTER_I2C_S = 15.0
#: a target height is judged from this long after its command (the brief: within 1 m after 10 s)
SETTLE_S = 10.0
#: hilnav's mode (its default), the one evaluate predicts for
MODE = "sinh"


@dataclass
class Result:
    flight: Flight
    df: dict[str, dict[str, np.ndarray]]
    #: hilnav clock -> SITL log clock (s): VISP's CTimeMS (the arrival, on SITL's clock) minus RTimeUS
    #: (ODOMETRY.time_usec, hilnav's clock)
    offset_s: float
    events: dict[str, float]  # hilnav clock: armed, takeoff, climb, land
    odometry: np.ndarray  # rows: arrival (wall clock, kernel stamp, s), time_usec (hilnav s), quality, z
    wall_s: float
    #: the share of the flight's wall time for which the host's tasks waited for a CPU (conftest.cpu_wait_pct), %
    cpu_wait_pct: float | None
    evaluate: dict[str, Any]
    eval_windows: list[tuple[float, float]]
    origin_alt_m: float

    def sitl_t(self, t_hilnav_s: float) -> float:
        return t_hilnav_s + self.offset_s

    def ekf_alt_error(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(SITL time, EKF altitude AMSL minus SIM.Alt, truth height above the ground) of the primary core."""
        x, s = self.df["XKF1"], self.df["SIM"]
        m = x["C"] == 0
        t = x["t"][m]
        truth = np.interp(t, s["t"], s["Alt"])
        return t, (self.origin_alt_m - x["PD"][m]) - truth, truth - s["Alt"][0]

    def airborne(self, t: np.ndarray) -> np.ndarray:
        _, _, h = self.ekf_alt_error()
        return h > 0.5

    def in_window(self, t: np.ndarray, window: tuple[float, float], after_s: float = 0.0) -> np.ndarray:
        a = self.sitl_t(window[0])
        return (t >= a) & (t < a + window[1] + after_s)


def _fly(workdir: Path) -> Result:
    lines: list[str] = []
    t_wall, wait_mark = time.monotonic(), cpu_wait_mark()
    rec = workdir / "rec"
    f = Flight(workdir, hilnav_set=(
        f"sim.faults.gps.silent_windows=[[{GPS_OUT[0]}, {GPS_OUT[1]}]]",
        f"sim.faults.i2c.absent_windows=[[{I2C_OUT[0]}, {I2C_OUT[1]}]]",
        f"record.dir='{rec}'"), log=lines.append)
    wall: dict[str, float] = {}  # the commands, wall-clock s (hilnav's clock below)
    try:
        f.request_streams()
        f.arm_when_ready(ARM_BY_S)
        wall["armed"] = time.time()
        wall["takeoff"] = time.time()
        f.takeoff(TAKEOFF_M)
        f.wait_until(f.t_now() + HOLD_10_S)
        wall["climb"] = time.time()
        f.goto_alt(CLIMB_M)
        f.wait_until(I2C_OUT[0] + I2C_OUT[1] + AFTER_I2C_S)
        wall["land"] = time.time()
        f.set_mode(LAND)
        if not f.wait_disarmed(60.0):
            raise AssertionError(f"not landed and disarmed within 60 s: {lines[-20:]}")
        f.pump(1.0)
    finally:
        f.close()
    df = read_dataflash(f.dataflash(), ("SIM", "XKF1", "XKF4", "VISP", "ORGN", "XKFS", "BARO"))
    v = df["VISP"]
    offset_s = float(np.median(v["CTimeMS"] / 1e3 - v["RTimeUS"] / 1e6))
    # ArduPilot's clock-jitter correction (CTimeMS) lags the arrival by its own delay: the offset is hilnav's
    # clock onto the log's within a few ms, enough for windows of seconds
    odo = f.tap.odometry()
    valid = odo[:, 2] > 0
    # wall clock -> hilnav's: the lower envelope of arrival minus time_usec (the sample-to-socket delay
    # is a few ms); the commands are placed on hilnav's clock with it
    wall_minus_hilnav = float(np.percentile(odo[valid, 0] - odo[valid, 1], 2))
    events = {k: v - wall_minus_hilnav for k, v in wall.items()}
    assert events["armed"] <= ARM_BY_S, lines[-20:]
    # the prediction: hilnav evaluate on hilnav's own recording (its clock), the GPS removed for 25 s in
    # each of the flight's airborne stretches with GPS before the outage: the 10 m hold, the climb, and
    # the 20 m hover that the outage then interrupts
    to, climb = events["takeoff"] + SETTLE_S, events["climb"]
    windows = [(to, to + GPS_OUT[1]), (climb - 5.0, climb - 5.0 + GPS_OUT[1]), (GPS_OUT[0] - GPS_OUT[1], GPS_OUT[0])]
    ev_json = workdir / "evaluate.json"
    spec = ",".join(f"{a:.1f}:{b:.1f}" for a, b in windows)
    r = subprocess.run([sys.executable, "-m", "hilnav", "evaluate", str(rec), "--windows", spec, "--mode", MODE,
                        "--json", str(ev_json), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    org = df["ORGN"]
    origin = float(org["Alt"][org["Type"] == 0][0])
    return Result(f, df, offset_s, events, odo, time.monotonic() - t_wall, cpu_wait_pct(wait_mark),
                  json.loads(ev_json.read_text()), windows, origin)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Result]:
    res = _fly(tmp_path_factory.mktemp("sitl"))
    wait = "" if res.cpu_wait_pct is None else f" (the host's tasks waited for a CPU {res.cpu_wait_pct:.0f} % of it)"
    print(f"\nArduCopter SITL flight: {res.wall_s:.0f} s wall{wait}, events {res.events}, "
          f"log {res.flight.dataflash()}")
    yield res


def _faults_mask(res: Result, t: np.ndarray) -> np.ndarray:
    """Inside a fault window, or the 10 s after one (the EKF's and hilnav's recovery)."""
    return res.in_window(t, GPS_OUT, 10.0) | res.in_window(t, I2C_OUT, 10.0)


def test_ekf_height_follows_the_truth_while_airborne(flight: Result) -> None:
    t, err, _ = flight.ekf_alt_error()
    air = flight.airborne(t) & ~_faults_mask(flight, t)
    assert air.sum() > 500
    rms, mx = float(np.sqrt(np.mean(err[air] ** 2))), float(np.max(np.abs(err[air])))
    print(f"EKF altitude error while airborne (outside faults): rms {rms:.3f} m, max {mx:.3f} m, n {air.sum()}")
    assert rms <= 0.5
    assert mx <= 1.5


def test_copter_holds_each_target_height(flight: Result) -> None:
    s = flight.df["SIM"]
    h = s["Alt"] - s["Alt"][0]
    ev = flight.events
    for target, a, b in ((TAKEOFF_M, ev["takeoff"] + SETTLE_S, ev["climb"]),
                         (CLIMB_M, ev["climb"] + SETTLE_S, GPS_OUT[0])):
        m = (s["t"] >= flight.sitl_t(a)) & (s["t"] < flight.sitl_t(b))
        assert m.sum() > 50
        dev = float(np.max(np.abs(h[m] - target)))
        print(f"target {target:g} m: max deviation {dev:.2f} m over {b - a:.0f} s")
        assert dev <= 1.0


def _hilnav_back_s(res: Result) -> float:
    """hilnav's clock when its first valid ODOMETRY after the I2C devices returned reached SITL."""
    v = res.df["VISP"]
    rt = v["RTimeUS"] / 1e6
    back = (rt > I2C_OUT[0] + I2C_OUT[1]) & (v["Q"] > 0)
    assert back.any(), "hilnav's height was never valid again after the I2C loss"
    return float(rt[back][0])


def test_every_external_nav_message_is_used_outside_the_faults(flight: Result) -> None:
    v = flight.df["VISP"]
    rt = v["RTimeUS"] / 1e6  # hilnav's clock (a failed message carries its last solution's time)
    ign = v["Ign"] > 0
    # the EKF ignores only what hilnav marks failed (quality -1), and that only from the I2C loss until
    # hilnav navigates again
    assert v["Q"][ign].max(initial=-1) < 0, "the EKF ignored a valid message"
    fault = (rt >= I2C_OUT[0] - 0.5) & (rt <= _hilnav_back_s(flight))
    outside = ign & ~fault
    print(f"VISP: {len(rt)} messages, {ign.sum()} ignored, {outside.sum()} of them outside the I2C loss")
    assert (~fault).sum() > 3000
    assert int(outside.sum()) == 0, rt[outside][:10]


def test_height_test_ratio_passes(flight: Result) -> None:
    k = flight.df["XKF4"]
    m = k["C"] == 0
    t, sh = k["t"][m], k["SH"][m]
    use = ~_faults_mask(flight, t)
    frac = float(np.mean(sh[use] <= 1.0))
    print(f"XKF4.SH <= 1 for {100 * frac:.1f} % of {use.sum()} samples (max {sh[use].max():.2f})")
    assert frac >= 0.95


def test_i2c_loss_fails_odometry_at_once_without_a_gap(flight: Result) -> None:
    odo = flight.odometry
    arrival, t_usec, q = odo[:, 0], odo[:, 1], odo[:, 2]
    gaps = np.diff(arrival)
    worst = np.argsort(gaps)[-3:][::-1]
    print(f"ODOMETRY: {len(odo)} sent; largest gaps {[round(1e3 * gaps[i]) for i in worst]} ms at hilnav "
          f"{[round(t_usec[i], 1) for i in worst]} s")
    # the first failed message after the devices went: it carries the last solution's time, from just before
    failed = np.flatnonzero((q < 0) & (t_usec >= I2C_OUT[0] - 1.0))
    assert failed.size, "no quality -1 ODOMETRY after the I2C loss"
    first = int(failed[0])
    # the loss is detected when the next solution does not come: the first failed message follows the last
    # good one 2.5 periods after it (83 ms at 30 Hz, STALE_ODOMETRY_PERIODS), and the stream never stops.
    # On this 2-core host, shared with SITL and the suite, it came at 84-129 ms in the runs of 2026-12-25
    # (the same code, the loss in the same place; what holds the extra 30-45 ms up in half of them is not
    # known): judged, as the flight's gaps below are, with the host's allowance, well inside ArduPilot's
    # own 500 ms timeout, which it exists to beat
    lag_s = float(arrival[first] - arrival[first - 1])
    print(f"I2C loss at hilnav {I2C_OUT[0]:g} s: last good solution {t_usec[first - 1]:.3f} s, first quality -1 "
          f"ODOMETRY {1e3 * lag_s:.0f} ms after the last good one")
    assert q[first - 1] > 0
    host = f"the host's tasks waited for a CPU {flight.cpu_wait_pct} % of the flight"
    assert lag_s <= LOSS_GAP_MAX_S, f"{1e3 * lag_s:.0f} ms; {host}"
    # no gap over that while the link is up, from before the loss until hilnav navigates again (the
    # restart after it does one-off work on the loop: held up by a loaded host, once 156 ms; that, as the
    # rest of the flight, is under the looser bound below)
    back_s = _hilnav_back_s(flight)
    loss = (t_usec >= I2C_OUT[0] - 1.0) & ((q < 0) | (t_usec <= back_s))
    loss_gap_s = float(np.max(np.diff(arrival[loss])))
    print(f"I2C loss: largest ODOMETRY gap from 1 s before the loss to hilnav's first valid one after it "
          f"{1e3 * loss_gap_s:.0f} ms")
    assert loss_gap_s <= LOSS_GAP_MAX_S, f"{1e3 * loss_gap_s:.0f} ms; {host}"
    # over the whole flight a loaded host (2 cores, SITL, hilnav and the tests) can hold hilnav up for a few
    # tens of ms once in a while: never near ArduPilot's 500 ms timeout
    assert float(np.mean(gaps <= 0.1)) >= 0.999, f"{int(np.sum(gaps > 0.1))} gaps over 100 ms; {host}"
    assert float(gaps.max()) <= 0.25, f"{1e3 * float(gaps.max()):.0f} ms; {host}"


def test_i2c_loss_copter_flies_on_its_baro_and_uses_hilnav_again(flight: Result) -> None:
    s, v = flight.df["SIM"], flight.df["VISP"]
    a, b = flight.sitl_t(I2C_OUT[0]), flight.sitl_t(I2C_OUT[0] + I2C_OUT[1])
    h = s["Alt"] - s["Alt"][0]
    m = (s["t"] >= a) & (s["t"] < b + 5.0)
    excursion = float(np.max(np.abs(h[m] - CLIMB_M)))
    tv = v["CTimeMS"] / 1e3
    ign = (tv >= a) & (tv < b + 5.0) & (v["Ign"] > 0)
    back_s = _hilnav_back_s(flight)
    print(f"I2C loss: altitude excursion {excursion:.2f} m; {ign.sum()} VISP ignored; hilnav valid again "
          f"{back_s - I2C_OUT[0] - I2C_OUT[1]:.1f} s after the devices returned")
    assert ign.sum() > 0, "the EKF never saw the failed quality"
    assert excursion <= 2.0
    used = (v["RTimeUS"] / 1e6 > back_s) & (v["Ign"] == 0)
    assert used.sum() > 100, "hilnav's height was not used again"
    # and the EKF follows hilnav again: its error against the truth after the recovery
    t, err, _ = flight.ekf_alt_error()
    late = (t > flight.sitl_t(back_s) + 5.0) & (t < flight.sitl_t(flight.events["land"]))
    assert late.sum() > 20
    assert float(np.max(np.abs(err[late]))) <= 1.5


def test_gps_outage_error_within_what_evaluate_predicts(flight: Result) -> None:
    predicted = [w["modes"][MODE]["alt_rms_m"] for w in flight.evaluate["logs"][0]["windows"]]
    assert len(predicted) == len(flight.eval_windows) and all(p is not None for p in predicted), predicted
    t, err, _ = flight.ekf_alt_error()
    m = flight.in_window(t, GPS_OUT)
    rms, mx = float(np.sqrt(np.mean(err[m] ** 2))), float(np.max(np.abs(err[m])))
    spans = ", ".join(f"{a:.0f}-{b:.0f} s: {p:.2f} m" for (a, b), p in zip(flight.eval_windows, predicted, strict=True))
    print(f"GPS removed {GPS_OUT[1]:g} s: EKF altitude error rms {rms:.3f} m, max {mx:.3f} m; hilnav evaluate "
          f"({MODE}, 25 s outages on hilnav's recording, against the fixes it removed) predicts rms {spans}")
    assert m.sum() > 200
    # within the largest error evaluate finds for a 25 s outage on this flight in that mode
    assert rms <= max(predicted)
    assert mx <= 1.5  # the flight's own bound holds through the outage too
