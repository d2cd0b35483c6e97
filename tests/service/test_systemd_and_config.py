"""The systemd unit, the example config and the config loader's errors."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

from hilnav import config as hconfig
from hilnav.configload import EX_CONFIG, ConfigError, from_mapping
from hilnav.nav import NavConfig

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "hilnav.service"


def _unit() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read(UNIT)
    return cp


def test_unit_keys():
    u = _unit()
    s = u["Service"]
    assert s["Type"] == "notify"
    assert s["Restart"] == "on-failure"
    assert s["WatchdogSec"].endswith("s") and float(s["WatchdogSec"][:-1]) > 0
    assert s["User"] == "hilnav"
    assert set(s["SupplementaryGroups"].split()) >= {"i2c", "dialout"}
    assert "--config /etc/hilnav/hilnav.toml" in s["ExecStart"]
    for key in ("NoNewPrivileges", "ProtectSystem", "PrivateTmp", "ProtectHome", "DevicePolicy"):
        assert key in s, key
    assert s["RestartPreventExitStatus"] == str(EX_CONFIG)
    text = UNIT.read_text()
    # device classes, so that whichever bus and serial port the config names (ttyS0 in the example) is allowed
    for cls in ("char-i2c", "char-ttyAMA", "char-ttyS", "char-ttyUSB", "char-ttyACM"):
        assert f"DeviceAllow={cls} rw" in text, cls
    for line in ("SystemCallFilter=@system-service", "ProtectProc=invisible", "ProcSubset=pid", "UMask=0027",
                 "IPAddressDeny=any", "LoadCredential=hilnav-signing-key:/etc/hilnav/signing.key"):
        assert line in text.splitlines(), line
    # a start limit that watchdog kills (>= WatchdogSec + RestartSec apart) cannot reach, but a crash at
    # every start (RestartSec + ~1 s apart) does
    interval_s, burst = float(u["Unit"]["StartLimitIntervalSec"]), int(u["Unit"]["StartLimitBurst"])
    watchdog_cycle_s = float(s["WatchdogSec"][:-1]) + float(s["RestartSec"][:-1])
    assert interval_s / watchdog_cycle_s < burst <= interval_s / (float(s["RestartSec"][:-1]) + 1.0)
    assert s["MemoryMax"].endswith("M") and 128 <= int(s["MemoryMax"][:-1]) <= 512
    assert 8 <= int(s["TasksMax"]) <= 64
    assert s["ExecReload"] == "/bin/kill -HUP $MAINPID"
    assert u["Install"]["WantedBy"] == "multi-user.target"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_unit_verifies(tmp_path):
    hilnav_bin = shutil.which("hilnav") or "/bin/true"
    unit = tmp_path / "hilnav.service"
    unit.write_text(UNIT.read_text().replace("/opt/hilnav/venv/bin/hilnav", hilnav_bin))
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    noise = [ln for ln in (r.stdout + r.stderr).splitlines()
             if str(unit) in ln or "Unknown" in ln or "Invalid" in ln or "rror" in ln]
    assert r.returncode == 0 and not noise, r.stdout + r.stderr


def test_example_config_loads_and_every_key_is_real():
    path = ROOT / "systemd" / "hilnav.toml"
    cfg = hconfig.load(path)
    assert cfg.devices.gps_mtk_setup is True
    assert cfg.mavlink.identity == "onboard"
    assert cfg.nav.mode == "sinh"
    # the board signs: the key comes from the unit's LoadCredential=
    assert cfg.mavlink.signing_key_file == "credential:hilnav-signing-key"


def test_unit_names_no_site_and_the_generated_dropin_names_the_example_peers_and_devices(tmp_path):
    text = UNIT.read_text()
    assert [ln for ln in text.splitlines() if ln.startswith("IPAddressAllow=")] == ["IPAddressAllow=localhost"]
    assert "192.168." not in text and "/dev/tty" not in text
    dropin = hconfig.unit_dropin(hconfig.load(ROOT / "systemd" / "hilnav.toml"), "systemd/hilnav.toml")
    lines = dropin.splitlines()
    assert lines.index("IPAddressAllow=") < lines.index("IPAddressAllow=localhost 192.168.1.10")  # reset, then set
    assert lines.index("DeviceAllow=") < lines.index("DeviceAllow=/dev/i2c-1 rw")
    assert {"DeviceAllow=/dev/ttyAMA0 rw", "DeviceAllow=/dev/ttyS0 rw"} <= set(lines)  # GPS, MAVLink serial
    if shutil.which("systemd-analyze") is not None:  # the unit with the drop-in's lines is still valid
        unit = tmp_path / "hilnav.service"
        body = "\n".join(ln for ln in lines if ln != "[Service]")
        unit.write_text(text.replace("/opt/hilnav/venv/bin/hilnav", shutil.which("hilnav") or "/bin/true")
                        .replace("[Install]", body + "\n\n[Install]"))
        r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "Invalid" not in r.stdout + r.stderr, r.stdout + r.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_unit_security_exposure_below_the_old_3_4(tmp_path):
    import re

    unit = tmp_path / "hilnav.service"
    unit.write_text(UNIT.read_text().replace("/opt/hilnav/venv/bin/hilnav", "/bin/true"))
    r = subprocess.run(["systemd-analyze", "security", "--offline=yes", "--no-pager", str(unit)],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d)", r.stdout + r.stderr)
    if m is None:
        pytest.skip(f"systemd-analyze security --offline unsupported here: {r.stderr.strip()[:200]}")
    assert float(m.group(1)) < 3.4, r.stdout


def test_defaults_round_trip_through_toml():
    text = hconfig.dump(hconfig.HilnavConfig())
    assert hconfig.from_dict(tomllib.loads(text)) == hconfig.HilnavConfig()


@pytest.mark.parametrize(
    ("data", "key", "words"),
    [
        ({"nav": {"mdoe": "tanh"}}, "nav.mdoe", "unknown key; did you mean 'mode'?"),
        ({"nav": {"c1": "fast"}}, "nav.c1", "expected a number"),
        ({"nav": {"mode": "fast"}}, "nav.mode", "one of"),
        ({"devices": {"i2c_bus": 1.5}}, "devices.i2c_bus", "expected an integer"),
        ({"devices": {"mpu_address": 0x70}}, "devices", "0x68"),
        ({"nav": {"c2": 1e-7}}, "nav", "C2 > c0"),
        ({"mavlink": {"outputs": "udpout:x"}}, "mavlink.outputs", "list"),
        ({"sim": {"faults": {"gps": {"garbage_rate": True}}}}, "sim.faults.gps.garbage_rate", "number"),
        ({"record": {"max_file_mb": -1.0}}, "record", "max_file_mb"),
    ],
)
def test_bad_config_names_key_file_and_expectation(data, key, words):
    with pytest.raises(ConfigError) as ei:
        hconfig.from_dict(data, "/etc/hilnav/hilnav.toml")
    msg = str(ei.value)
    assert ei.value.key == key, msg
    assert "/etc/hilnav/hilnav.toml" in msg and words in msg


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="file not found") as ei:
        hconfig.load(tmp_path / "absent.toml")
    assert str(ei.value).startswith(f"{tmp_path / 'absent.toml'}: file not found")  # the file, no key
    bad = tmp_path / "bad.toml"
    bad.write_text("[nav\nmode=1")
    with pytest.raises(ConfigError, match="not valid TOML") as ei:
        hconfig.load(bad)
    assert "key '" not in str(ei.value)
    assert hconfig.load(tmp_path / "absent.toml", required=False) == hconfig.HilnavConfig()


def test_nan_and_inf_are_refused():
    with pytest.raises(ConfigError, match="finite"):
        from_mapping(NavConfig, {"c1": float("nan")}, "x.toml")
