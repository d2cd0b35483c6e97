"""Start-up with a missing or wrong device, wrong config values, and what a SIGKILL leaves of a recording."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hilnav import cli
from hilnav.configload import EX_CONFIG
from hilnav.daemon import EX_UNAVAILABLE, Service, StartupError
from hilnav.samples import ImuSample, NavSolution
from sim.clock import VirtualClock
from sim.faults import I2cFaults

from .conftest import build_cfg

ABSENT = I2cFaults(absent_windows=((0.0, 1e6),))


@pytest.mark.parametrize(("device", "what"), [("mpu", "MPU-6050 at 0x68"), ("baro", "MS5611 at 0x77")])
def test_absent_chip_at_start_up_names_what_and_where(device: str, what: str) -> None:
    svc = Service(build_cfg(), sim=True, device_i2c_faults={device: ABSENT})
    with pytest.raises(StartupError) as err:
        svc.open_virtual(VirtualClock())
    msg = str(err.value)
    assert what in msg and "/dev/i2c-1" in msg and "not found" in msg


def test_absent_chip_makes_the_service_exit_69() -> None:
    cfg = build_cfg({"sim": {"speed": 50.0}})
    svc = Service(cfg, sim=True, device_i2c_faults={"mpu": ABSENT})
    assert asyncio.run(svc.run()) == EX_UNAVAILABLE


def test_baro_with_a_bad_prom_crc_exits_69_with_an_actionable_message() -> None:
    p = subprocess.run([sys.executable, "-m", "hilnav", "--sim", "--speed", "20", "--duration", "2",
                        "--set", "sim.faults.baro.prom_crc_bad=true"], capture_output=True, text=True, timeout=60)
    assert p.returncode == EX_UNAVAILABLE, p.stderr[-2000:]
    assert "MS5611" in p.stderr and "0x77" in p.stderr and "CRC" in p.stderr


@pytest.mark.parametrize(("setting", "named"), [
    ("sim.faults.gps.garbage_rate=2", "garbage_rate"),
    ("sim.faults.i2c.burst_errno=\"xyz\"", "sim.faults.i2c.burst_errno"),
    ("sim.faults.gps.no_fix_windows=[[1.0]]", "sim.faults.gps.no_fix_windows"),
    ("sim.faults.mpu.silent_reset_at_s=[-1.0]", "silent_reset_at_s"),
    ("service.bus_error_storm=\"many\"", "service.bus_error_storm"),
])
def test_wrong_fault_settings_exit_78_naming_the_key(setting: str, named: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["--sim", "--set", setting, "--print-config"]) == EX_CONFIG
    err = capsys.readouterr().err
    assert "configuration error" in err and named in err


def test_wrong_value_in_a_config_file_names_key_file_and_expected(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "hilnav.toml"
    path.write_text("[sim.faults.baro]\nspike_rate = 1.5\n")
    assert cli.main(["--sim", "--config", str(path), "--print-config"]) == EX_CONFIG
    err = capsys.readouterr().err
    assert str(path) in err and "sim.faults.baro" in err and "[0, 1]" in err


@pytest.mark.parametrize("args", [["--hours", "-1"], ["--hours", "nan"], ["--speed", "-3"],
                                  ["--report-every", "0"]])
def test_soak_refuses_bad_arguments_with_78(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["soak", *args]) == EX_CONFIG
    assert args[0] in capsys.readouterr().err


def test_recording_is_complete_up_to_the_last_flush_after_sigkill(tmp_path: Path) -> None:
    from hilnav.replay.record import read_recording

    rec = tmp_path / "rec"
    # flush every 0.2 s of real time; the run itself would take minutes, it is killed after a report line
    p = subprocess.Popen([sys.executable, "-m", "hilnav", "soak", "--hours", "1", "--report-every", "20",
                          "--record", str(rec), "--set", "record.flush_interval_s=0.2", "--no-hostile-gcs"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert p.stdout is not None
        reported_s = None
        t_give_up = time.monotonic() + 40.0
        while time.monotonic() < t_give_up:
            line = p.stdout.readline()
            if line.startswith("[soak] t=") and float(line.split()[1][2:]) >= 39.0:
                reported_s = float(line.split()[1][2:])
                break
        assert reported_s is not None, "no progress line from hilnav soak"
        time.sleep(0.6)  # three flush intervals: everything up to the report line is with the OS
        os.kill(p.pid, signal.SIGKILL)
    finally:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)
    assert p.returncode == -signal.SIGKILL
    reader = read_recording(rec)
    items = list(reader)
    c = reader.counters
    assert c["unclosed_files"] >= 1 and c["crc_errors"] == 0 and c["torn_tails"] <= 1
    imu_t = np.array([s.t_s for s in items if type(s) is ImuSample])
    nav_t = np.array([s.t_s for s in items if type(s) is NavSolution])
    # everything up to the reported time is there (the line is printed right after that second)
    assert imu_t[-1] >= reported_s - 1.0
    assert nav_t.size > 0 and nav_t[-1] >= reported_s - 1.0
    # ... and nothing in between is missing: no IMU gap (the clean-run part has no faults injected)
    assert np.all(np.diff(imu_t) < 0.0075), np.diff(imu_t).max()
    assert imu_t.size == pytest.approx((imu_t[-1] - imu_t[0]) * 200.0 + 1, abs=2)


@pytest.mark.parametrize("args", [["--sim-start", "100"], ["--sim", "--sim-start", "-1"],
                                  ["--sim", "--sim-start", "1e9"]])
def test_sim_start_is_refused_outside_its_range_or_without_sim(args: list[str],
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([*args, "--duration", "1"]) == EX_CONFIG
    err = capsys.readouterr().err
    assert "--sim-start" in err
