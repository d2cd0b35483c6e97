"""The ArduCopter SITL flight of tests/system/test_ardupilot_sitl.py, flown apart from the checks.

The flight is real time: some 3.5 min in which the test process mostly waits, while SITL, hilnav and this
ground station take about a third of one core. So that the rest of the suite does not wait for it, the
suite starts it in a process of its own as soon as collection has selected one of its tests
(:func:`start_background`, called by tests/conftest.py), and the tests' fixture collects the
:class:`Result` when they come to it (:func:`collect`). Run alone, ``python -m tests.system.ardupilot_flight
WORKDIR`` flies once into WORKDIR and writes ``result.pickle`` there.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests.system.ardupilot_sitl import ARDUCOPTER, LAND, Flight, read_dataflash

ROOT = Path(__file__).resolve().parents[2]
#: the test module whose tests use the flight
TEST_FILE = "tests/system/test_ardupilot_sitl.py"
#: the flight's own bound: arming (≤ 60 s), the scenario (~ 3 min), landing (≤ 60 s), the evaluate run
TIMEOUT_S = 600.0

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
#: hover on after the I2C devices are back, to see hilnav's height used again
AFTER_I2C_S = 15.0
#: a target height is judged from this long after its command (the brief: within 1 m after 10 s)
SETTLE_S = 10.0
#: hilnav's mode (its default), the one evaluate predicts for
MODE = "sinh"


@dataclass
class Result:
    dataflash: Path  # SITL's DataFlash log of the flight
    df: dict[str, dict[str, np.ndarray]]
    #: hilnav clock -> SITL log clock (s): VISP's CTimeMS (the arrival, on SITL's clock) minus RTimeUS
    #: (ODOMETRY.time_usec, hilnav's clock)
    offset_s: float
    events: dict[str, float]  # hilnav clock: armed, takeoff, climb, land
    odometry: np.ndarray  # rows: arrival (wall clock, kernel stamp, s), time_usec (hilnav s), quality, z
    wall_s: float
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


def fly(workdir: Path) -> Result:
    """The flight in ``workdir`` (SITL's and hilnav's files stay there), judged by nothing yet."""
    lines: list[str] = []
    t_wall = time.monotonic()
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
    log_path = f.dataflash()
    df = read_dataflash(log_path, ("SIM", "XKF1", "XKF4", "VISP", "ORGN", "XKFS", "BARO"))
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
    return Result(log_path, df, offset_s, events, odo, time.monotonic() - t_wall, json.loads(ev_json.read_text()),
                  windows, origin)


class Background:
    """The flight running in a process of its own (its own session: SITL and hilnav are its children)."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.out = open(workdir / "flight.out", "w")  # noqa: SIM115 (closed in wait/stop)
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.system.ardupilot_flight", str(workdir)],
                                     cwd=ROOT, stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.started = time.monotonic()

    def wait(self) -> Result:
        """The flight's Result once it has landed; AssertionError with its output's end if it failed."""
        try:
            rc = self.proc.wait(timeout=max(1.0, self.started + TIMEOUT_S - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(f"the SITL flight did not end within {TIMEOUT_S:g} s: {self._tail()}") from None
        self.out.close()
        if rc != 0:
            raise AssertionError(f"the SITL flight failed (exit {rc}): {self._tail()}")
        with open(self.workdir / "result.pickle", "rb") as f:
            res: Result = pickle.load(f)
        return res

    def stop(self) -> None:
        """End it (and SITL and hilnav with it) if it is still flying: the session ends without its tests."""
        if self.proc.poll() is None:
            self.proc.terminate()  # its handler closes the Flight, which stops SITL and hilnav
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
        self.out.close()

    def _tail(self) -> str:
        return (self.workdir / "flight.out").read_text(errors="replace")[-3000:]


_background: Background | None = None


def start_background(workdir: Path) -> bool:
    """Start the flight now (once per session), for :func:`collect` to pick up; False without SITL."""
    global _background
    if _background is None and ARDUCOPTER.exists():
        _background = Background(workdir)
    return _background is not None


def stop_background() -> None:
    if _background is not None:
        _background.stop()


def collect(workdir: Path) -> Result:
    """The background flight's Result if one was started, else a flight flown here into ``workdir``."""
    global _background
    if _background is None:
        return fly(workdir)
    bg, _background = _background, None
    return bg.wait()


def _main(argv: list[str]) -> int:
    workdir = Path(argv[0])

    def on_term(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)  # unwinds through fly's finally: Flight.close stops SITL and hilnav

    signal.signal(signal.SIGTERM, on_term)
    res = fly(workdir)
    tmp = workdir / "result.pickle.tmp"
    with open(tmp, "wb") as f:
        pickle.dump(res, f)
    tmp.replace(workdir / "result.pickle")
    return 0


if __name__ == "__main__":
    # through the package's module, not this __main__ copy: the pickled Result must name its class there
    from tests.system.ardupilot_flight import _main as main

    sys.exit(main(sys.argv[1:]))
