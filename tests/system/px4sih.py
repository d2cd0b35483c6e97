"""PX4 SITL with its SIH quadrotor (../shared/px4sitl, see its README) for the system tests: started in a
temporary root on a free instance, stopped (its whole process group) whatever happens, and its ULog read.

Why not ``run_px4_sih.sh``: it always takes instance 0 (UDP 14580/18570, which a user's PX4 or a second
engineer's may hold), restarts PX4 once to bring the EV parameters into force, and the ``bin/px4-*``
command links of the shared copy are plain files (its file system is read-only), so PX4's start-up script
cannot run them. Here every command link is made in the temporary root, the parameters are given as
``PX4_PARAM_<NAME>`` environment variables (rcS sets them before EKF2 starts: no restart), and
``px4 -i N`` moves every port by N (etc/init.d-posix/px4-rc.mavlink): the onboard link listens on
14580 + N, the ground-station link on 18570 + N.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import socket
import subprocess
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .conftest import cpu_wait_mark, cpu_wait_pct

PX4SITL = Path(__file__).resolve().parents[2] / ".." / "shared" / "px4sitl"

#: EKF2 on the external-vision height alone (docs/service.md "PX4"): EV vertical position, EV as the
#: height reference, the message's variances (EKF2_EV_NOISE_MD 0) with a floor below hilnav's σz
#: (EKF2_EVP_NOISE), quality -1 refused (EKF2_EV_QMIN 1), no GPS or baro height (GPS height would
#: floor the EV variance at EKF2_GPS_P_NOISE², ev_height_control.cpp), GPS still for lat/lon/velocity
EV_HEIGHT_PARAMS = {
    "EKF2_EV_CTRL": "2",
    "EKF2_HGT_REF": "3",
    "EKF2_EV_NOISE_MD": "0",
    "EKF2_EVP_NOISE": "0.01",
    "EKF2_EV_QMIN": "1",
    "EKF2_EV_DELAY": "0",
    "EKF2_GPS_CTRL": "5",
    "EKF2_BARO_CTRL": "0",
}
#: the UDP ports instance N binds (px4-rc.mavlink): GCS, onboard, payload, gimbal, SIH display; and the
#: onboard link's remote port, where PX4 sends until it hears from someone (hilnav listens there)
PORT_BASES = (18570, 14580, 14280, 13030, 19450, 14540)
#: instances 0..9: from 10 on, PX4 shares the onboard link's remote port between instances
INSTANCES = range(10)


def available() -> bool:
    return (PX4SITL / "bin" / "px4").is_file()


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _lock_free(instance: int) -> bool:
    """PX4 holds an flock on /tmp/px4_lock-N while instance N runs (platforms/posix main.cpp); the file
    stays after it exits, so only the lock says whether the instance is taken."""
    path = Path(f"/tmp/px4_lock-{instance}")
    if not path.exists():
        return True
    try:
        with open(path, "rb") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(f, fcntl.LOCK_UN)
    except OSError:
        return False
    return True


def free_instance() -> int:
    """An instance whose ports are all free now (another PX4 may hold some)."""
    for n in INSTANCES:
        if all(_port_free(b + n) for b in PORT_BASES) and _lock_free(n):
            return n
    raise RuntimeError("no free PX4 SITL instance (UDP 14580..14589 / 18570..18579 all taken)")


class Px4Sih:
    """One PX4 SIH process in ``root`` on instance ``instance`` with ``params`` set at boot."""

    def __init__(self, root: Path, instance: int, params: dict[str, str]) -> None:
        self.root = root
        self.instance = instance
        self.params = params
        self.bin = root / "bin"
        self.proc: subprocess.Popen[bytes] | None = None
        self.onboard_port = 14580 + instance
        self.gcs_port = 18570 + instance
        #: PX4 sends its onboard stream here until a datagram comes from elsewhere, and then only to
        #: the first sender it heard (one peer for the link's life): ``udpin:127.0.0.1:PORT`` gets it
        #: whatever hilnav's sockets do
        self.onboard_remote_port = 14540 + instance
        #: rcS sets MAV_SYS_ID to the instance + 1 after the PX4_PARAM_* values: hilnav beside it takes
        #: the same system id (commands addressed to another system are ignored)
        self.system_id = instance + 1
        self.log_path = root / "px4.log"

    def start(self, timeout_s: float = 40.0) -> None:
        self.bin.mkdir(parents=True, exist_ok=True)
        for f in (PX4SITL / "bin").iterdir():  # the command links PX4's start-up script runs
            link = self.bin / f.name
            if not link.exists():
                link.symlink_to(f if f.name == "px4-alias.sh" else PX4SITL / "bin" / "px4")
        env = dict(os.environ, PX4_SYS_AUTOSTART="10040", PX4_SIM_MODEL="sihsim_quadx",
                   PATH=f"{self.bin}:{os.environ.get('PATH', '')}")
        env.update({f"PX4_PARAM_{k}": v for k, v in self.params.items()})
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [str(self.bin / "px4"), "-i", str(self.instance), "-d", str(PX4SITL / "etc"), "-s",
                 "etc/init.d-posix/rcS"], cwd=self.root, env=env, stdout=log, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, start_new_session=True)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            text = self.log_text()
            if "Startup script returned successfully" in text:
                return
            if self.proc.poll() is not None or "Startup script returned with return value" in text:
                break
            time.sleep(0.2)
        raise RuntimeError(f"PX4 SIH did not start; the end of {self.log_path}:\n{self.log_text()[-2000:]}")

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def command(self, *args: str, timeout_s: float = 10.0) -> str:
        """A PX4 shell command (``px4-<name> --instance N args``) on the running daemon."""
        name, *rest = args
        r = subprocess.run([str(self.bin / f"px4-{name}"), "--instance", str(self.instance), *rest],
                           cwd=self.root, capture_output=True, text=True, timeout=timeout_s)
        return r.stdout + r.stderr

    def stop(self) -> None:
        """Shut PX4 down (it closes its ULog), then make sure its whole process group is gone."""
        p = self.proc
        if p is None:
            return
        if p.poll() is None:
            with contextlib.suppress(Exception):
                self.command("shutdown", timeout_s=5.0)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=5.0)
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, sig)  # its own session (start_new_session): only PX4's processes
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=3.0)
                break
        self.proc = None

    def ulogs(self) -> list[Path]:
        return sorted((self.root / "log").glob("*/*.ulg"))


@contextlib.contextmanager
def px4_sih(root: Path, params: dict[str, str] | None = None) -> Iterator[Px4Sih]:
    px4 = Px4Sih(root, free_instance(), EV_HEIGHT_PARAMS if params is None else params)
    try:
        px4.start()
        yield px4
    finally:
        px4.stop()


#: how PX4's timesync (src/lib/timesync/Timesync.cpp) says it reset: 5 samples in a row over 100 ms off its
#: estimate of the offset to hilnav's clock; it then stamps at arrival until it has converged again
TIMESYNC_RESET_TEXT = "time jump detected"


def timesync_resets(vo: dict[str, Any], t_from_us: float, t_to_us: float) -> list[tuple[float, float]]:
    """PX4's timesync resets between two PX4 times, from its vehicle_visual_odometry: where an EV sample
    stamped with hilnav's time (stamp != arrival) is followed by one stamped at arrival. Each as (s after
    the first EV sample, the previous sample's arrival - stamp in ms): how far the stamps stepped back
    then, which EKF2 takes as EV samples out of order and drops until its time has caught up."""
    t = vo["timestamp"].astype(np.int64)
    lag_ms = (t - vo["timestamp_sample"].astype(np.int64)) / 1e3
    synced = lag_ms != 0.0
    k = np.nonzero(synced[:-1] & ~synced[1:])[0] + 1
    k = k[(t[k] >= t_from_us) & (t[k] <= t_to_us)]
    return [(round(float(t[i] - t[0]) / 1e6, 1), round(float(lag_ms[i - 1]), 1)) for i in k]


def clock_slip(ts: dict[str, Any]) -> tuple[float, float] | None:
    """How much slower than hilnav's clock (the host's monotonic one: its TIMESYNC tc1) SIH paced PX4's,
    from timesync_status (1 Hz): (median, worst second) in %; None without two samples."""
    t = ts["timestamp"].astype(float)
    rem = ts["remote_timestamp"].astype(float)
    ok = (np.diff(t) > 0) & (np.diff(rem) > 0)
    slow = (np.diff(rem)[ok] / np.diff(t)[ok] - 1.0) * 100.0
    return (float(np.median(slow)), float(slow.max())) if slow.size else None


def timesync_reset_count(log_text: str) -> int:
    """The timesync resets PX4 logged (its log: :data:`TIMESYNC_RESET_TEXT`, in whatever case)."""
    return log_text.lower().count(TIMESYNC_RESET_TEXT)


def clock_report(ts: dict[str, Any], log_text: str) -> str:
    """PX4's clock against hilnav's (:func:`clock_slip`) and the timesync resets PX4 logged."""
    slip = clock_slip(ts)
    resets = timesync_reset_count(log_text)
    if slip is None:
        return f"no timesync_status; {resets} timesync resets in PX4's log"
    return (f"PX4's clock ran {slip[0]:.1f} % slower than hilnav's (worst second {slip[1]:.1f} %); "
            f"{resets} timesync resets in PX4's log")


def read_ulog(path: Path, topics: list[str]) -> dict[str, dict[str, Any]]:
    """The first instance of each topic as {field: numpy array}."""
    from pyulog import ULog

    u = ULog(str(path), topics)
    out: dict[str, dict[str, Any]] = {}
    for d in u.data_list:
        if d.multi_id == 0:
            out[d.name] = d.data
    return out


class HarnessClockWarning(UserWarning):
    """A PX4 SIH flight flown again because PX4's clock, not hilnav, failed it (:func:`judge_flights`)."""


#: flights of one test at most: a flight that fails is flown again only when PX4 did not keep time in the
#: part judged (docs/px4-sitl.md "Limits"); the last one is judged whatever its clock did
FLIGHTS = 3
#: PX4 not keeping real time: a second of hilnav's clock in which SIH paced PX4's this much slower. Over
#: a flight the worst second here is 2-14 % slower (the median 1-2 %); in the host's slow spells, when its
#: tasks waited for a CPU with most of it idle (the hypervisor), 61-157 %
SLIP_FAULT_PCT = 25.0


def judge_flights(fly: Callable[[Path], dict[str, Any]], judge: Callable[[dict[str, Any]], None],
                  judged_from_s: float, root: Path) -> None:
    """Fly (``fly(root / "flightK")``: the ULog's topics, timesync_status and vehicle_visual_odometry among
    them, and PX4's log as ``"log"``) and judge; a flight that fails is flown again when PX4's own clock
    failed it: its timesync reset from ``judged_from_s`` after the first EV sample on (the stamps then
    step back by PX4's error, up to a second: EKF2 drops the EV samples as out of order until its time
    has caught up, and its EV height times out), or SIH paced it :data:`SLIP_FAULT_PCT` slower than real
    time in some second. Neither is hilnav's, and neither happens to an autopilot on its own crystal.
    Every failure says what PX4's clock did."""
    for k in range(1, FLIGHTS + 1):
        mark = cpu_wait_mark()
        f = fly(root / f"flight{k}")
        wait = cpu_wait_pct(mark)
        waited = "" if wait is None else f"; the host's tasks waited for a CPU {wait:.0f} % of the flight"
        vo = f["vehicle_visual_odometry"]
        resets = timesync_resets(vo, vo["timestamp"][0] + judged_from_s * 1e6, vo["timestamp"][-1])
        slip = clock_slip(f["timesync_status"])
        clock = (f"{clock_report(f['timesync_status'], f['log'])}; resets from {judged_from_s:.0f} s "
                 f"(s, arrival - stamp ms before): {resets}{waited}")
        try:
            judge(f)
        except AssertionError as e:
            if not (resets or (slip is not None and slip[1] > SLIP_FAULT_PCT)) or k == FLIGHTS:
                raise AssertionError(f"flight {k}: {e}\n{clock}") from e
            # a warning, so that the suite's summary says so even when the next flight passes
            warnings.warn(f"PX4 SIH flight {k} not judged, flying again: it failed where PX4 did not keep time "
                          f"({clock}): {str(e).splitlines()[0][:300]}", HarnessClockWarning, stacklevel=2)
            continue
        print(f"flight {k}: {clock}")
        return
