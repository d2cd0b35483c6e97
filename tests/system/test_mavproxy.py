"""A real ground station as a client: MAVProxy, headless, against `hilnav --sim`.

MAVProxy is installed without its GUI dependencies by tests/run.sh (`pip install --no-deps MAVProxy`,
reference/mavlink.md §5). The test checks that MAVProxy detects the component and fetches its parameters.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import hilnav_process

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))


@pytest.mark.skipif(not os.path.exists(MAVPROXY), reason="MAVProxy not installed (tests/run.sh installs it)")
def test_mavproxy_detects_component_and_fetches_parameters(tmp_path, udp_port):
    with hilnav_process("--sim", "--speed", "5", "--duration", "200", "--mavlink", f"udpout:127.0.0.1:{udp_port}"):
        # MAVProxy runs until stopped: stop it once it has saved the parameters (40 s at most)
        out = _run_for(MAVPROXY, udp_port, tmp_path, seconds=40.0)
    assert "Detected vehicle 1:191" in out, out[-2000:]
    assert "Received" in out and "parameters" in out, out[-2000:]
    parm = tmp_path / "mav_1_191.parm"
    assert parm.exists()
    names = {line.split()[0] for line in parm.read_text().splitlines() if line.strip()}
    assert {"NAV_C1", "NAV_C2", "NAV_C3", "NAV_MODE", "NAV_DMAX"} <= names


def _run_for(mavproxy: str, port: int, state: Path, seconds: float) -> str:
    p = subprocess.Popen(
        [sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{port}", "--daemon", "--mav20",
         f"--state-basedir={state}", "--logfile=hn.tlog", "--default-modules=log,param,cmdlong,link",
         "--non-interactive"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end and p.poll() is None and not (state / "mav_1_191.parm").exists():
        time.sleep(0.2)
    time.sleep(0.5)  # let it print what it did
    try:
        out, _ = p.communicate(timeout=0.1)
    except subprocess.TimeoutExpired:
        p.terminate()
        try:
            out, _ = p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            out, _ = p.communicate()
    return out
