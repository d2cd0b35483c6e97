"""ArduCopter SITL flying on hilnav's height: the harness of tests/system/test_ardupilot_sitl.py.

One flight (docs/sitl.md): SITL (``../shared/sitl/arducopter``, its real EKF3) in a temporary directory on a
free instance, ``extnav.parm`` (EKF3 height from external nav); ``hilnav --sim --profile ardupilot
--sim-truth`` on SITL's SERIAL1, its simulated chips following SITL's vehicle (SIM_STATE), and a copy of
its output to a listener here (the ODOMETRY stream as sent, with arrival times); a ground station on
SERIAL0 flies GUIDED: take off to 10 m, hold, climb to 20 m, hold through the faults hilnav's config
schedules on its own clock, land. The judgement is read from SITL's DataFlash log afterwards.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

SITL_DIR = Path(__file__).resolve().parents[3] / "shared" / "sitl"
ARDUCOPTER = SITL_DIR / "arducopter"
HOME = "44.8,20.45,500,0"
#: SO_TIMESTAMPNS (Linux asm-generic/socket.h): the receive time in a control message
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
#: ArduCopter's flight modes (Copter mode numbers)
GUIDED, LAND = 4, 9


def _port_free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance() -> int:
    """A SITL instance whose ports are all free: SERIAL0..2 on tcp 5760+10N.., its RC input on udp 5501+10N."""
    rng = np.random.default_rng()  # not a test's randomness: only a port choice among other sessions'
    for n in rng.permutation(np.arange(20, 200)).tolist():
        tcp = [5760 + 10 * n + k for k in range(3)]
        if all(_port_free(socket.SOCK_STREAM, p) for p in tcp) and _port_free(socket.SOCK_DGRAM, 5501 + 10 * n):
            return int(n)
    raise RuntimeError("no free SITL instance between 20 and 199")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class OdometryTap:
    """hilnav's output as sent (its udpout copy): each datagram with the kernel's arrival time
    (SO_TIMESTAMPNS, wall-clock seconds: this process's scheduling does not move it), parsed afterwards."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.datagrams: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, anc, _, _ = self.sock.recvmsg(65536, 256)
            except TimeoutError:
                continue
            except OSError:
                return
            t = time.time()
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(raw) >= 16:
                    sec, nsec = struct.unpack("qq", raw[:16])
                    t = sec + nsec * 1e-9
            self.datagrams.append((t, data))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def odometry(self) -> np.ndarray:
        """Rows (arrival, wall-clock s; time_usec, hilnav's clock s; quality; z m) of every ODOMETRY received."""
        from pymavlink.dialects.v20 import common

        mav = common.MAVLink(None)
        rows = []
        for t, data in self.datagrams:
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "ODOMETRY":
                    rows.append((t, m.time_usec / 1e6, float(m.quality), float(m.z)))
        return np.asarray(rows, dtype=float).reshape(-1, 4)


class Flight:
    """SITL + hilnav + a ground station, in ``workdir``; :meth:`close` stops both and keeps the log."""

    def __init__(self, workdir: Path, *, parm: str = "extnav.parm", hilnav_set: tuple[str, ...] = (),
                 log: Callable[[str], None] = print) -> None:
        self.workdir = workdir
        self.log = log
        self.instance = free_instance()
        self.serial1_port = free_udp_port()
        self.tap = OdometryTap(free_udp_port())
        for f in ("copter.parm", parm):
            shutil.copyfile(SITL_DIR / f, workdir / f)  # into the temporary directory only, never the project
        self.sitl_out = open(workdir / "sitl.out", "w")  # noqa: SIM115 (closed in close())
        self.sitl = subprocess.Popen(
            [str(ARDUCOPTER), "--model", "+", "--speedup", "1", "-w", f"-I{self.instance}", "--home", HOME,
             "--defaults", f"copter.parm,{parm}", "--serial1", f"udpclient:127.0.0.1:{self.serial1_port}"],
            cwd=workdir, stdout=self.sitl_out, stderr=subprocess.STDOUT)
        self.hilnav: subprocess.Popen[str] | None = None
        self.hilnav_out = open(workdir / "hilnav.out", "w")  # noqa: SIM115
        self.gcs = self._connect_gcs()
        self.tap.start()
        args = [sys.executable, "-m", "hilnav", "--sim", "--profile", "ardupilot",
                "--mavlink", f"udpin:127.0.0.1:{self.serial1_port}",
                "--mavlink", f"udpout:127.0.0.1:{self.tap.port}",
                "--sim-truth", f"udpin:127.0.0.1:{self.serial1_port}"]
        for s in hilnav_set:
            args += ["--set", s]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.hilnav = subprocess.Popen(args, cwd=workdir, stdout=self.hilnav_out, stderr=subprocess.STDOUT,
                                       text=True, env=env)
        self.t0 = time.monotonic()  # ~ hilnav's clock zero (its sim clock starts as it builds the rig)
        self.texts: list[tuple[float, str]] = []
        self.pos: list[tuple[float, float]] = []  # (wall, relative alt m) from GLOBAL_POSITION_INT

    # --- the ground station -------------------------------------------------------------------------
    def _connect_gcs(self) -> Any:
        from pymavlink import mavutil

        port = 5760 + 10 * self.instance
        t_end = time.monotonic() + 30
        while True:
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                                  source_component=190, dialect="ardupilotmega", retries=0)
                break
            except OSError as e:
                if time.monotonic() > t_end or self.sitl.poll() is not None:
                    raise RuntimeError(f"SITL did not listen on tcp {port}: {self.read('sitl.out')[-2000:]}") from e
                time.sleep(0.2)
        if conn.wait_heartbeat(timeout=30) is None:
            raise RuntimeError("no HEARTBEAT from SITL on SERIAL0")
        return conn

    def read(self, name: str) -> str:
        p = self.workdir / name
        return p.read_text(errors="replace") if p.exists() else ""

    def pump(self, seconds: float) -> None:
        """Read SERIAL0 for ``seconds`` (keeps STATUSTEXT and the relative altitude)."""
        t_end = time.monotonic() + seconds
        while True:
            left = t_end - time.monotonic()
            if left <= 0:
                return
            m = self.gcs.recv_match(blocking=True, timeout=min(left, 0.2))
            if m is None:
                continue
            kind = m.get_type()
            if kind == "STATUSTEXT":
                self.texts.append((time.monotonic(), str(m.text)))
                self.log(f"[{time.monotonic() - self.t0:6.1f}] SITL: {m.text}")
            elif kind == "GLOBAL_POSITION_INT":
                self.pos.append((time.monotonic(), m.relative_alt / 1000.0))

    def rel_alt_m(self) -> float:
        return self.pos[-1][1] if self.pos else math.nan

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(1, 1, cmd, 0, *p)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            m = self.gcs.recv_match(type=["COMMAND_ACK", "STATUSTEXT", "GLOBAL_POSITION_INT"], blocking=True,
                                    timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                self.texts.append((time.monotonic(), str(m.text)))
                self.log(f"[{time.monotonic() - self.t0:6.1f}] SITL: {m.text}")
            elif m.get_type() == "GLOBAL_POSITION_INT":
                self.pos.append((time.monotonic(), m.relative_alt / 1000.0))
            elif int(m.command) == cmd:
                return int(m.result)
        return -1

    def request_streams(self) -> None:
        from pymavlink import mavutil

        self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100_000)  # GLOBAL_POSITION_INT 10 Hz

    def set_mode(self, mode: int) -> bool:
        from pymavlink import mavutil

        return self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            mode) == 0

    def arm_when_ready(self, timeout_s: float) -> float:
        """GUIDED and armed once the pre-arm checks pass (the EKF has its origin and hilnav's height)."""
        from pymavlink import mavutil

        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            self.pump(2.0)
            if self.hilnav is not None and self.hilnav.poll() is not None:
                raise RuntimeError(f"hilnav exited: {self.read('hilnav.out')[-3000:]}")
            if not self.set_mode(GUIDED):
                continue
            if self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                return time.monotonic()
        raise RuntimeError(f"not armed within {timeout_s} s: {[t for _, t in self.texts][-10:]}")

    def takeoff(self, alt_m: float) -> None:
        from pymavlink import mavutil

        if self.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) != 0:
            raise RuntimeError("takeoff refused")

    def goto_alt(self, alt_m: float) -> None:
        """Hold the horizontal position, change the height (SET_POSITION_TARGET_GLOBAL_INT)."""
        from pymavlink import mavutil

        mask = 0b0000_1111_1111_1000  # use position only
        # to alt_m above home in the global-relative frame, at the current position
        m = self.gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
        if m is None:
            raise RuntimeError("no GLOBAL_POSITION_INT")
        self.gcs.mav.set_position_target_global_int_send(
            0, 1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, m.lat, m.lon, alt_m,
            0, 0, 0, 0, 0, 0, 0, 0)

    def t_now(self) -> float:
        """About hilnav's clock: the wall time since it was started (its clock starts a second or two later:
        the flight's steps are placed by it, the checks use hilnav's own time stamps)."""
        return time.monotonic() - self.t0

    def wait_until(self, t_hilnav_s: float) -> None:
        """Until hilnav's clock (~ the wall time since it started) reads ``t_hilnav_s``."""
        self.pump(max(0.0, self.t0 + t_hilnav_s - time.monotonic()))

    def wait_disarmed(self, timeout_s: float) -> bool:
        from pymavlink import mavutil

        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            m = self.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.get_srcComponent() == 1 and m.type != mavutil.mavlink.MAV_TYPE_GCS \
                    and not (m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                return True
        return False

    # --- the end ------------------------------------------------------------------------------------
    def close(self) -> None:
        self.tap.stop()
        for p in (self.hilnav, self.sitl):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
        with _suppress():
            self.gcs.close()
        self.sitl_out.close()
        self.hilnav_out.close()

    def dataflash(self) -> Path:
        logs = sorted((self.workdir / "logs").glob("*.BIN"))
        if not logs:
            raise RuntimeError(f"SITL wrote no DataFlash log in {self.workdir / 'logs'}")
        return logs[-1]


class _suppress:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return True


def read_dataflash(path: Path, types: tuple[str, ...]) -> dict[str, dict[str, np.ndarray]]:
    """The named messages of a DataFlash log as columns (TimeUS in s as ``t``)."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    rows: dict[str, list[dict[str, Any]]] = {t: [] for t in types}
    while True:
        m = log.recv_match(type=list(types))
        if m is None:
            break
        rows[m.get_type()].append(m.to_dict())
    out: dict[str, dict[str, np.ndarray]] = {}
    for t, rs in rows.items():
        cols: dict[str, np.ndarray] = {}
        if rs:
            for k in rs[0]:
                if k == "mavpackettype":
                    continue
                vals = [r.get(k) for r in rs]
                if all(isinstance(v, (int, float)) for v in vals):
                    cols[k] = np.asarray(vals, dtype=float)
            cols["t"] = cols["TimeUS"] / 1e6
        out[t] = cols
    return out
