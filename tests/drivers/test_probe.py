"""``hilnav probe --sim``: what a user reads for a good board and for the usual faults."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hilnav.cli import main
from hilnav.configload import EX_CONFIG


def _probe(capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, list[str]]:
    rc = main(["probe", "--sim", "--seconds", "0.5", *extra])
    lines = capsys.readouterr().out.strip().splitlines()
    return rc, lines


def test_probe_good_board(capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines = _probe(capsys, "--gps-baud", "115200")
    assert rc == 0 and len(lines) == 3 and all(line.startswith("ok ") for line in lines)
    mpu, baro, gps = lines
    assert "MPU-6050 at 0x68 on /dev/i2c-1 (simulated): found, WHO_AM_I 0x68" in mpu
    # the mean specific force of a board at rest: 1 g, within the noise of the samples read in real time
    # (so "0.999 g" is as right as "1.000 g")
    norm = re.search(r"= ([\d.]+) g", mpu)
    assert norm is not None and abs(float(norm.group(1)) - 1.0) < 0.01, mpu
    assert "MS5611 at 0x77" in baro and "40127, 36924, 23317, 23282, 33464, 28312, CRC-4 ok" in baro
    assert "Pa" in baro and "pressure altitude 49" in baro  # the static world stands at 500 m
    assert "good sentences" in gps and "3D fix, 10 satellites" in gps and "0 bad checksums" in gps


def test_probe_missing_devices_fail_with_advice(capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines = _probe(capsys, "--sim-missing", "mpu", "--sim-missing", "baro", "--i2c-bus", "3")
    assert rc == 1
    assert lines[0] == ("FAIL MPU-6050 at 0x68 on /dev/i2c-3 (simulated): not found (I2C NACK). Check wiring, "
                        "the AD0 pin (0x68 low / 0x69 high) and `i2cdetect -y 3`.")
    assert lines[1].startswith("FAIL MS5611 at 0x77 on /dev/i2c-3 (simulated): not found (I2C NACK)")
    assert "CSB pin" in lines[1]
    assert lines[2].startswith("ok ")


def test_probe_gps_wrong_baud_and_absent(capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines = _probe(capsys, "--sim-receiver-baud", "38400")
    assert rc == 1 and "probably the wrong baud rate; try --gps-baud 38400, 57600, 115200" in lines[2]
    rc, lines = _probe(capsys, "--sim-missing", "gps")
    assert rc == 1 and "cannot open GPS port" in lines[2] and "dialout group" in lines[2]


def test_probe_bad_address_argument() -> None:
    with pytest.raises(SystemExit):
        main(["probe", "--sim", "--mpu-address", "0x99"])


def test_probe_reads_the_devices_of_a_config(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cfg = tmp_path / "hilnav.toml"
    cfg.write_text("[devices]\ni2c_bus = 2\nmpu_address = 0x69\nbaro_address = 0x76\ngps_baud = 115200\n")
    rc, lines = _probe(capsys, "--config", str(cfg))
    assert rc == 0
    assert "MPU-6050 at 0x69 on /dev/i2c-2" in lines[0] and "MS5611 at 0x76 on /dev/i2c-2" in lines[1]
    assert "at 115200 Bd" in lines[2]
    rc, lines = _probe(capsys, "--config", str(cfg), "--gps-baud", "9600")  # an option overrides the file
    assert rc == 0 and "at 9600 Bd" in lines[2]


def test_probe_bad_config_is_a_config_error(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cfg = tmp_path / "hilnav.toml"
    cfg.write_text("[devices]\nmpu_adress = 0x69\n")
    assert main(["probe", "--sim", "--config", str(cfg)]) == EX_CONFIG
    assert "mpu_adress" in capsys.readouterr().err


def test_probe_skip(capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines = _probe(capsys, "--skip", "gps", "--skip", "baro")
    assert rc == 0 and len(lines) == 1 and "MPU-6050" in lines[0]
