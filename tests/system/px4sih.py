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
from collections.abc import Iterator
from pathlib import Path
from typing import Any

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


def read_ulog(path: Path, topics: list[str]) -> dict[str, dict[str, Any]]:
    """The first instance of each topic as {field: numpy array}."""
    from pyulog import ULog

    u = ULog(str(path), topics)
    out: dict[str, dict[str, Any]] = {}
    for d in u.data_list:
        if d.multi_id == 0:
            out[d.name] = d.data
    return out
