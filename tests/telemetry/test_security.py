"""Secure by default: the unsigned allow-list, one stream table for all links, a timestamp that never
goes back, hard parameter ranges, the key file, and a redacted --print-config."""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import time
from typing import Any

import pytest

from hilnav.cmd import keygen, run
from hilnav.configload import ConfigError
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.config import REDACTED, MavlinkConfig, read_key_file
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.params import Param, ParamStore, nav_params
from hilnav.telemetry.signing import PERSIST_MARGIN, signing_timestamp
from hilnav.telemetry.state import PersistentState
from tests.telemetry.conftest import Gcs, MemoryTransport

SYS, COMP = 3, 191
PASS = "hilnav test key"
KEY = hashlib.sha256(PASS.encode()).digest()


def signed(**kw: Any) -> MavlinkConfig:
    return MavlinkConfig(system_id=SYS, signing_passphrase=PASS, **kw)


@pytest.mark.parametrize(
    "msg",
    [
        m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        m.MAVLink_timesync_message(0, 12345),
        m.MAVLink_param_request_list_message(SYS, COMP),
        m.MAVLink_param_request_read_message(SYS, COMP, b"SR_ALTITUDE_HZ", -1),
        m.MAVLink_command_long_message(SYS, COMP, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0),
    ],
    ids=lambda x: x.get_type(),
)
def test_only_radio_status_is_accepted_unsigned(rig: Any, gcs_cls: Any, msg: Any) -> None:
    r = rig(signed())
    r.tick()
    r.send(msg)
    out = r.tick()
    assert [o for o in out if o.get_type() not in ("HEARTBEAT", "SYS_STATUS")] == []
    assert r.comp.counters["unsigned_rejected"] == 1 and r.comp.peers == {}
    # badly signed (another key): dropped as a bad signature
    bad = rig(signed(), gcs=gcs_cls(key=hashlib.sha256(b"wrong").digest()))
    bad.send(msg)
    bad.tick()
    assert bad.comp.counters["bad_signature"] == 1 and bad.comp.counters["received"] == 0
    # RADIO_STATUS unsigned is decoded (the specification's one exception)
    r.send(m.MAVLink_radio_status_message(200, 180, 90, 50, 40, 0, 0))
    r.tick()
    assert r.comp.counters["received"] == 1 and r.comp.counters["unsigned_rejected"] == 1


def test_one_stream_table_refuses_a_replay_on_another_link(gcs_cls: Any) -> None:
    transports = [MemoryTransport(datagram=True), MemoryTransport(datagram=True)]
    it = iter(transports)
    now = [0.0]
    cfg = signed(outputs=["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14551"])
    comp = MavlinkComponent(cfg, [], clock=lambda: now[0], opener=lambda url: next(it))
    comp.open()
    gcs = gcs_cls(key=KEY)
    packet = gcs.pack(m.MAVLink_param_set_message(SYS, COMP, b"SR_ALTITUDE_HZ", 5.0, 9))
    transports[0].inbox.append(packet)
    comp.tick(0.01)
    assert comp.rate_hz("altitude") == 5.0
    comp.set_rate_hz("altitude", 20.0)
    transports[1].inbox.append(packet)  # the same packet, recorded on link 0, replayed on link 1
    comp.tick(0.02)
    assert comp.rate_hz("altitude") == 20.0 and comp.counters["bad_signature"] == 1


def test_timestamp_starts_from_the_persisted_value_and_refuses_older(tmp_path: Any, gcs_cls: Any) -> None:
    """A board without a real-time clock boots in 1970: the persisted timestamp keeps signing monotonic,
    and a PARAM_SET signed 300 days ago (before the persisted value) is refused."""
    now_unix = time.time()
    persisted = signing_timestamp(now_unix)
    state = PersistentState(str(tmp_path), signing_timestamp=persisted)
    transport = MemoryTransport(datagram=True)
    comp = MavlinkComponent(signed(), [], clock=lambda: 0.0, wall_clock=lambda: 0.0, state=state,
                            opener=lambda url: transport)
    comp.open()
    assert comp.signing is not None and comp.signing.timestamp == persisted + PERSIST_MARGIN
    old = gcs_cls(key=KEY)
    old.mav.signing.timestamp = signing_timestamp(now_unix - 300 * 86400)
    transport.inbox.append(old.pack(m.MAVLink_param_set_message(SYS, COMP, b"SR_ALTITUDE_HZ", 5.0, 9)))
    comp.tick(0.01)
    assert comp.rate_hz("altitude") == 20.0 and comp.counters["bad_signature"] == 1
    # GPS time ahead of everything lifts the outgoing timestamp
    comp.note_unix_time(now_unix + 3600.0)
    assert comp.signing.timestamp >= signing_timestamp(now_unix + 3600.0)
    comp.close()
    assert PersistentState.load(str(tmp_path)).signing_timestamp == comp.signing.timestamp


def test_timestamp_is_saved_at_least_twice_a_minute(tmp_path: Any) -> None:
    t = [0.0]
    comp = MavlinkComponent(signed(state_dir=str(tmp_path)), [], clock=lambda: t[0],
                            opener=lambda url: MemoryTransport(datagram=True))
    comp.open()
    saved = []
    for _ in range(130):
        t[0] += 1.0
        comp.tick(t[0])
        saved.append(PersistentState.load(str(tmp_path)).signing_timestamp)
    assert len(set(saved)) >= 4 and saved[-1] > 0
    assert os.stat(tmp_path / "mavlink-state.json").st_mode & 0o777 == 0o600


class FakeNav:
    """A NavConfig stand-in: refuses C1 > 5 as "unstable" (the estimator issue's discrete-time check)."""

    def __init__(self) -> None:
        self.c1, self.c2, self.c3, self.c1_kf, self.c2_kf = 1.1, 0.63, 0.11, 0.0, 0.0
        self.dmax_m, self.baro_gate_m, self.gps_gate_sigma, self.mode = 2.0, 10.0, 6.0, "sinh"

    def reconfigure(self, **changes: Any) -> None:
        if changes.get("c1", 0.0) > 5.0:
            raise ValueError("unstable: discrete-time pole outside the unit circle")
        for k, v in changes.items():
            setattr(self, k, v)


@pytest.mark.parametrize(
    ("pid", "value", "held"),
    [
        ("NAV_C1", 3.4e38, 1.1),
        ("NAV_C1", 1000.0, 1.1),
        ("NAV_C1", 8.0, 1.1),  # inside the range, refused by the stability check
        ("NAV_C1", 0.5, 0.5),
        ("NAV_BARO_GATE", 1e-30, 10.0),
        ("NAV_GPS_GATE", 3e38, 6.0),
        ("NAV_GPS_GATE", 4.0, 4.0),
        ("NAV_MODE", 7.0, 2.0),
        ("NAV_MODE", 3.0, 3.0),
    ],
)
def test_nav_parameters_have_hard_ranges(pid: str, value: float, held: float) -> None:
    nav = FakeNav()
    store = ParamStore(nav_params(lambda: nav, nav.reconfigure))
    outcome = store.set(pid, value, m.MAV_PARAM_TYPE_REAL32)
    assert outcome.index is not None
    assert bool(outcome.refused) == (value != held)
    assert store.value(outcome.index) == pytest.approx(held, rel=1e-6)  # what PARAM_VALUE echoes
    for p in store._params:
        assert (math.isfinite(p.lo) and math.isfinite(p.hi) and "range" in p.doc) or p.name == "NAV_MODE"


def test_param_value_echoes_the_held_value_after_refusal(rig: Any, pick: Any) -> None:
    held = {"v": 1.0}
    p = Param("NAV_X", lambda: held["v"], lambda v: held.__setitem__("v", v), "test", 0.0, 2.0)
    r = rig(MavlinkConfig(system_id=SYS), params=[p])
    r.send(m.MAVLink_param_set_message(SYS, COMP, b"NAV_X", 3e38, 9))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert pv.param_value == 1.0 and r.comp.counters["param_set_rejected"] == 1
    assert "outside its range 0..2" in r.comp.last_refusal


def test_keygen_writes_0600_or_0640_and_never_overwrites(tmp_path: Any, capsys: Any) -> None:
    path = tmp_path / "signing.key"
    ns = argparse.Namespace(output=str(path), owner=None, group=False, force=False)
    assert keygen.run(ns) == 0
    out = capsys.readouterr().out
    assert os.stat(path).st_mode & 0o777 == 0o600
    passphrase = next(ln.split(": ", 1)[1] for ln in out.splitlines() if "passphrase:" in ln)
    assert read_key_file(str(path)) == hashlib.sha256(passphrase.encode()).digest()
    assert keygen.run(ns) == 1 and read_key_file(str(path)) == hashlib.sha256(passphrase.encode()).digest()
    ns.force, ns.group = True, True
    assert keygen.run(ns) == 0 and os.stat(path).st_mode & 0o777 == 0o640


def test_key_file_readable_by_others_is_refused(tmp_path: Any, monkeypatch: Any) -> None:
    path = tmp_path / "k"
    path.write_text("ab" * 32 + "\n")
    os.chmod(path, 0o644)
    with pytest.raises(ValueError, match="readable by others"):
        read_key_file(str(path))
    os.chmod(path, 0o600)
    assert read_key_file(str(path)) == bytes.fromhex("ab" * 32)
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(tmp_path))
    assert MavlinkConfig(signing_key_file="credential:k").signing_key == bytes.fromhex("ab" * 32)
    monkeypatch.delenv("CREDENTIALS_DIRECTORY")
    with pytest.raises(ValueError, match="CREDENTIALS_DIRECTORY"):
        _ = MavlinkConfig(signing_key_file="credential:k").signing_key


def test_print_config_redacts_and_a_redacted_dump_is_refused(tmp_path: Any) -> None:
    from hilnav import config as hconfig

    cfg = hconfig.from_dict({"mavlink": {"signing_passphrase": "secret words", "signing_key_hex": ""}})
    text = hconfig.dump(cfg)
    assert "secret words" not in text and f'signing_passphrase = "{REDACTED}"' in text
    conf = tmp_path / "dumped.toml"
    conf.write_text(text)
    parser = argparse.ArgumentParser()
    run.add_arguments(parser)
    with pytest.raises(ConfigError, match="redacted"):
        run.build_config(parser.parse_args(["--config", str(conf)]))


def test_udpin_peer_needs_a_signed_packet(gcs_cls: Any) -> None:
    """With signing on, an unsigned (valid) packet does not make its sender a peer; a signed one does."""

    class Recording(MemoryTransport):
        def __init__(self) -> None:
            super().__init__(datagram=True)
            self.sources: list[Any] = []
            self.admitted: list[Any] = []

        def read(self, now_s: float) -> list[bytes]:
            out = super().read(now_s)
            self.sources = [("192.0.2.1", 1000 + i) for i in range(len(out))]
            return out

        def admit(self, addr: Any, now_s: float, asked: bool = True) -> None:
            self.admitted.append(addr)

    t = Recording()
    comp = MavlinkComponent(signed(), [], clock=lambda: 0.0, opener=lambda url: t)
    comp.open()
    hb = m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    t.inbox += [Gcs().pack(hb), b"\x00garbage", gcs_cls(key=KEY).pack(hb)]
    comp.tick(0.01)
    assert t.admitted == [("192.0.2.1", 1002)]


@pytest.mark.skipif(os.geteuid() != 0, reason="chown needs root")
def test_keygen_owner_for_the_service_user(tmp_path: Any, capsys: Any) -> None:
    import pwd

    user = pwd.getpwuid(65534).pw_name  # nobody: a user that exists everywhere
    path = tmp_path / "k"
    assert keygen.run(argparse.Namespace(output=str(path), owner=user, group=False, force=False)) == 0
    st = os.stat(path)
    assert st.st_uid == 65534 and st.st_mode & 0o777 == 0o600
    with pytest.raises(ConfigError, match="no such user"):
        keygen.run(argparse.Namespace(output=str(tmp_path / "k2"), owner="no-such-user-x", group=False, force=False))
