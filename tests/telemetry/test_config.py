"""The [mavlink] table: defaults, derived component id, validation with clear messages."""

from __future__ import annotations

import hashlib
import tomllib

import pytest

from hilnav.configload import ConfigError, from_mapping
from hilnav.telemetry.config import MavlinkConfig, StreamRates, parse_link_url


def load(text: str) -> MavlinkConfig:
    return from_mapping(MavlinkConfig, tomllib.loads(text)["mavlink"], "test.toml", prefix="mavlink")


def test_defaults() -> None:
    c = MavlinkConfig()
    assert (c.system_id, c.identity, c.component_id) == (1, "onboard", 191)
    assert c.outputs == ["udpout:127.0.0.1:14550"]
    assert c.signing_key is None
    r = c.rates
    assert (r.altitude, r.local_position_ned, r.odometry, r.estimator_status) == (20, 20, 0, 2)
    assert (r.sys_status, r.heartbeat, r.named_value_float, r.global_position_int, r.vfr_hud) == (1, 1, 2, 0, 0)
    assert (r.scaled_pressure, r.highres_imu, r.gps_raw_int) == (0, 0, 0)


def test_toml_table_with_rates_and_bench_identity() -> None:
    c = load(
        """
        [mavlink]
        system_id = 42
        identity = "bench"
        outputs = ["udpout:10.0.0.2:14550", "/dev/ttyAMA0,921600"]
        signing_passphrase = "correct horse"
        [mavlink.rates]
        altitude = 10
        odometry = 30.5
        """
    )
    assert (c.system_id, c.component_id) == (42, 1)
    assert c.rates.altitude == 10.0 and c.rates.odometry == 30.5
    assert c.signing_key == hashlib.sha256(b"correct horse").digest()


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ("system_id = 255", "255 is a ground station"),
        ("system_id = 0", "1..254"),
        ('identity = "autopilot"', "identity"),
        ("component_id = 300", "1..255"),
        ('outputs = ["tcp:1.2.3.4:5760"]', "not understood"),
        ('outputs = ["udpout:1.2.3.4:99999"]', "1..65535"),
        ("outputs = []", "at least one link"),
        ('signing_key_hex = "abc"', "64 hex digits"),
        ('signing_key_hex = "' + "0" * 64 + '"\nsigning_passphrase = "x"', "not both"),
        ("[mavlink.rates]\nheartbeat = 0", "heartbeat"),
        ("[mavlink.rates]\naltitude = 500", "altitude"),
        ("[mavlink.rates]\nvfr_hud = -1", "vfr_hud"),
        ("rate = 3", "unknown key"),
    ],
)
def test_bad_values_name_the_problem(body: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        load("[mavlink]\n" + body)
    assert words in str(info.value)
    assert "test.toml" in str(info.value)


def test_explicit_key_and_derived_ids() -> None:
    key = "0123456789abcdef" * 4
    assert MavlinkConfig(signing_key_hex=key).signing_key == bytes.fromhex(key)
    assert MavlinkConfig(identity="onboard", component_id=194).component_id == 194
    with pytest.raises(ValueError, match="NaN"):
        StreamRates(altitude=float("nan"))


def test_link_urls() -> None:
    assert parse_link_url("udpout:127.0.0.1:14550") == ("udpout", "127.0.0.1", 14550)
    assert parse_link_url("udpin:0.0.0.0:14551") == ("udpin", "0.0.0.0", 14551)
    assert parse_link_url("/dev/ttyAMA0,921600") == ("serial", "/dev/ttyAMA0", 921600)
    assert parse_link_url("/dev/ttyUSB0") == ("serial", "/dev/ttyUSB0", 115200)
    with pytest.raises(ValueError, match="udpout:HOST:PORT"):
        parse_link_url("udp:localhost")
