"""Issue 25 through the command a user runs: a board never runs unsigned by accident (break 6), every config
and file problem exits 78 naming the file or key (break 7), and SIGHUP reloads instead of killing (break 8)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hilnav import cli
from hilnav.configload import EX_CONFIG
from tests.netwait import wait_readable


def test_break6_a_board_without_a_signing_key_refuses_to_start(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "hilnav.toml"
    path.write_text('[mavlink]\noutputs = ["udpout:127.0.0.1:14550"]\n')
    assert cli.main(["--config", str(path), "--duration", "1"]) == EX_CONFIG  # before any device is opened
    err = capsys.readouterr().err
    assert "mavlink.signing_key_file" in err and "hilnav keygen" in err and "insecure = true" in err
    # unsigned on purpose: past the key rule (to the devices, absent here: 69, not 78)
    path.write_text('[mavlink]\noutputs = ["udpout:127.0.0.1:14550"]\ninsecure = true\n')
    assert cli.main(["--config", str(path), "--duration", "1"]) != EX_CONFIG
    assert "signing_key_file" not in capsys.readouterr().err


@pytest.mark.parametrize(("text", "named"), [
    (b'[nav]\nmode = "sinh"  # \xe9t\xe9\n', "not UTF-8"),
    (b'[record]\ndir = "{tmp}/a-file/recordings"\n', "record.dir"),
    (b'[mavlink]\nallow_from = ["::1"]\noutputs = ["udpin:127.0.0.1:14599"]\n', "allow_from"),
    (b'[mavlink]\noutputs = ["udpout:999.1.1.1:14550"]\n', "999.1.1.1"),
], ids=["encoding", "uncreatable-dir", "ipv6-allow-from", "invalid-host"])
def test_break7_config_and_file_problems_exit_78_naming_the_file_or_key(
        tmp_path: Path, text: bytes, named: str, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a-file").write_text("a file, not a directory")
    path = tmp_path / "hilnav.toml"
    path.write_bytes(text.replace(b"{tmp}", str(tmp_path).encode()))
    assert cli.main(["--sim", "--config", str(path), "--duration", "1"]) == EX_CONFIG
    err = capsys.readouterr().err
    assert "configuration error" in err and str(path) in err and named in err
    if named == "record.dir":
        assert "StateDirectory=" in err and "ReadWritePaths=" in err  # what systemd lets it write


def _wait_for(p: subprocess.Popen[str], lines: list[str], words: str, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        line = p.stdout.readline() if p.stdout is not None else ""
        if not line:
            if p.poll() is not None:
                return False
            continue
        lines.append(line)
        if words in line:
            return True
    return False


def _altitude_hz(s: socket.socket, seconds: float = 2.0) -> float:
    """ALTITUDE messages a second reaching the ground station's socket over ``seconds`` of wall time."""
    from hilnav.telemetry.mav import mavlink

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    n, t_end = 0, time.monotonic() + seconds
    while True:  # what was queued before the window does not count
        try:
            s.recv(65535)
        except BlockingIOError:
            break
    while time.monotonic() < t_end:
        wait_readable([s], t_end - time.monotonic())
        while True:
            try:
                data = s.recv(65535)
            except BlockingIOError:
                break
            n += sum(m.get_type() == "ALTITUDE" for m in parser.parse_buffer(data) or [])
    return n / seconds


@pytest.mark.slow
def test_break8_sighup_reloads_the_config_and_keeps_running(tmp_path: Path) -> None:
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    port = gcs.getsockname()[1]
    path = tmp_path / "hilnav.toml"
    path.write_text("[nav]\nalign_s = 2.0\n[mavlink.rates]\naltitude = 20.0\n")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "hilnav", "--sim", "--config", str(path), "--duration", "60",
                          "--mavlink", f"udpout:127.0.0.1:{port}"], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env)
    lines: list[str] = []
    try:
        assert _wait_for(p, lines, "navigating", 60.0), "".join(lines)[-3000:]
        before_hz = _altitude_hz(gcs)
        # a live change and one that needs a restart
        path.write_text("[nav]\nalign_s = 2.0\n[mavlink]\nsystem_id = 7\n[mavlink.rates]\naltitude = 5.0\n")
        p.send_signal(signal.SIGHUP)
        assert _wait_for(p, lines, "not changed until a restart", 20.0), "".join(lines)[-3000:]
        text = "".join(lines)
        assert "changed mavlink.rates.altitude" in text and "mavlink.system_id" in text
        after_hz = _altitude_hz(gcs)
        assert before_hz == pytest.approx(20.0, rel=0.2) and after_hz == pytest.approx(5.0, rel=0.25), \
            (before_hz, after_hz)
        # an invalid new config is refused, the running one kept
        path.write_text("[mavlink.rates]\naltitude = 1e-5\n")
        p.send_signal(signal.SIGHUP)
        assert _wait_for(p, lines, "reload refused", 20.0), "".join(lines)[-3000:]
        assert p.poll() is None  # still running
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=30)
    finally:
        gcs.close()
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert p.returncode == 0, ("".join(lines) + out)[-3000:]
