"""sim.gps: a raw pty that a driver opens by path; NMEA checked with pynmeagps and NAV-PVT with pyubx2
(independent oracles); PMTK commands; the baud model; every link fault injected and counted."""

from __future__ import annotations

import contextlib
import io
import os
import termios
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from pynmeagps import NMEAReader
from pynmeagps.exceptions import NMEAParseError
from pyubx2 import UBXReader

from sim.clock import VirtualClock
from sim.errmodels import GpsErrors
from sim.faults import GpsFaults
from sim.gps import NAV_PVT_POLL, SimGps, fit_baud, nmea_checksum, nmea_sentence, take_host_frames, ubx_frame
from sim.world import TruthWorld

WORLD = TruthWorld("default3d", seed=3)


class Host:
    """The driver's end: the published path opened like a serial device, read without blocking."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)

    def read_all(self) -> bytes:
        out = bytearray()
        while True:
            try:
                chunk = os.read(self.fd, 65536)
            except BlockingIOError:
                break
            if not chunk:
                break
            out += chunk
        return bytes(out)

    def send(self, line: bytes) -> None:
        os.write(self.fd, line)

    def set_baud(self, baud: int) -> None:
        attrs = termios.tcgetattr(self.fd)
        attrs[4] = attrs[5] = getattr(termios, f"B{baud}")
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def make() -> Iterator:  # type: ignore[type-arg]
    made: list[tuple[SimGps, Host]] = []

    def factory(**kw: object) -> tuple[SimGps, Host, VirtualClock]:
        clock = VirtualClock(kw.pop("t0", 100.0))  # type: ignore[arg-type]
        kw.setdefault("baud", 115200)
        gps = SimGps(WORLD, clock, rng=np.random.default_rng(21), **kw)  # type: ignore[arg-type]
        host = Host(gps.port_path)
        made.append((gps, host))
        gps.pump()  # the epoch due at the start, so that each test begins with an empty line...
        host.read_all()
        gps.stats.clear()  # ...and counts from zero
        gps.injected.clear()
        return gps, host, clock

    yield factory
    for gps, host in made:
        with contextlib.suppress(OSError):
            host.close()
        gps.close()


def run(gps: SimGps, clock: VirtualClock, seconds: float, step_s: float = 0.05) -> None:
    for _ in range(round(seconds / step_s)):
        clock.advance(step_s)
        gps.pump()


def lines(data: bytes) -> list[bytes]:
    return [ln for ln in data.split(b"\r\n") if ln]


def test_pty_is_raw_no_echo_no_crlf_mangling(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make()
    attrs = termios.tcgetattr(host.fd)
    assert not attrs[3] & (termios.ECHO | termios.ICANON) and not attrs[1] & termios.OPOST
    run(gps, clock, 0.1)
    data = host.read_all()
    assert data.count(b"\r\n") == data.count(b"\n") > 0  # CRLF arrives as sent
    assert b"\r\r" not in data
    host.send(b"$PMTK000*32\r\n")
    gps.pump()
    assert host.read_all() == nmea_sentence("PMTK001,000,3")  # the ACK, and no echo of the command
    assert gps.commands == ["PMTK000"]


def test_nmea_sentences_parse_and_match_the_epoch(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make()
    seen: dict[str, int] = {}
    for _ in range(20):
        clock.advance(0.1)
        gps.pump()
        ep = gps.last_epoch
        for ln in lines(host.read_all()):
            msg = NMEAReader.parse(ln)  # raises on a bad checksum
            seen[msg.msgID] = seen.get(msg.msgID, 0) + 1
            assert len(ln) + 2 <= 82  # NMEA 0183 maximum, CRLF included
            if msg.msgID == "GGA":
                assert msg.quality == 1 and msg.numSV == 10
                assert abs(msg.alt - ep.alt_msl_m) <= 0.05 + 1e-9
                assert abs(msg.lat - ep.lat_deg) < 1e-7 and abs(msg.lon - ep.lon_deg) < 1e-7
            elif msg.msgID == "RMC":
                assert msg.status == "A"
                assert abs(msg.spd / 1.943844 - np.hypot(ep.vn_mps, ep.ve_mps)) < 0.01
    assert seen == {"GGA": 20, "GSA": 20, "RMC": 20, "VTG": 20}


def test_gga_altitude_error_statistics(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(errors=GpsErrors(alt_noise_m=0.5, alt_bias_m=0.0))
    err = []
    for _ in range(400):
        clock.advance(0.1)
        gps.pump()
        ep = gps.last_epoch
        for ln in lines(host.read_all()):
            if ln.startswith(b"$GPGGA"):
                err.append(NMEAReader.parse(ln).alt - ep.true_alt_msl_m)
    e = np.array(err)
    assert len(e) == 400
    assert abs(e.mean()) < 5 * 0.5 / np.sqrt(400)
    assert abs(e.std() - np.hypot(0.5, 0.1 / np.sqrt(12))) < 5 * 0.5 / np.sqrt(800)


def test_nav_pvt_parses_with_pyubx2(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(protocol="ubx", t0=258.0)  # climbing at 9 m/s
    run(gps, clock, 0.3, 0.1)
    msgs = [m for _, m in UBXReader(io.BytesIO(host.read_all()), protfilter=2)]
    assert len(msgs) == 3 and all(m.identity == "NAV-PVT" for m in msgs)
    m, ep = msgs[-1], gps.last_epoch
    assert m.fixType == 3 and m.gnssFixOk == 1 and m.numSV == 10
    assert abs(m.hMSL / 1000.0 - ep.alt_msl_m) <= 0.0005
    assert abs(m.height - m.hMSL - 47000) <= 1
    assert abs(m.velD / 1000.0 - ep.vz_down_mps) <= 0.0005 and abs(ep.true_vz_down_mps) > 1.0
    assert m.vAcc == 50 and m.hAcc == 50  # Table 1: 0.05 m
    assert abs(m.lat - ep.lat_deg) < 2e-7


def test_checksum_helpers_against_the_vectors() -> None:
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    assert nmea_checksum(body) == 0x47
    assert nmea_sentence("PMTK220,100") == b"$PMTK220,100*2F\r\n"
    assert ubx_frame(0x01, 0x07, b"") == b"\xb5\x62\x01\x07\x00\x00\x08\x19"  # drivers.md poll frame


def test_pmtk220_sets_the_rate_and_is_acked(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make()
    run(gps, clock, 1.0, 0.1)
    assert gps.stats["epochs"] == 10
    host.read_all()
    host.send(b"$PMTK220,200*2C\r\n")
    gps.pump()
    assert host.read_all() == b"$PMTK001,220,3*30\r\n"
    before = gps.stats["epochs"]
    run(gps, clock, 2.0, 0.1)
    assert gps.stats["epochs"] - before == 10  # 5 Hz
    host.read_all()
    host.send(nmea_sentence("PMTK220,50"))  # 20 Hz: more than the receiver can do
    gps.pump()
    assert host.read_all() == nmea_sentence("PMTK001,220,2")


def test_pmtk314_selects_sentences(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make()
    host.send(b"$PMTK314,0,1,0,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0*28\r\n")  # RMC + GGA
    gps.pump()
    assert host.read_all() == nmea_sentence("PMTK001,314,3")
    run(gps, clock, 0.5, 0.1)
    kinds = {NMEAReader.parse(ln).msgID for ln in lines(host.read_all())}
    assert kinds == {"GGA", "RMC"}
    host.send(b"$PMTK314,-1*04\r\n")
    gps.pump()
    host.read_all()
    run(gps, clock, 0.1, 0.1)
    assert {NMEAReader.parse(ln).msgID for ln in lines(host.read_all())} == {"GGA", "GSA", "RMC", "VTG"}


def test_bad_command_checksum_is_ignored(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, _ = make()
    host.send(b"$PMTK220,200*2D\r\n")
    host.send(b"$PMTK999,1*" + f"{nmea_checksum('PMTK999,1'):02X}".encode() + b"\r\n")
    gps.pump()
    assert host.read_all() == nmea_sentence("PMTK001,999,1")  # only the unknown command is answered
    assert gps.stats["cmd_bad_checksum"] == 1 and gps.period_s == 0.1


def test_firmware_query(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, _ = make()
    host.send(b"$PMTK605*31\r\n")
    gps.pump()
    assert host.read_all().startswith(b"$PMTK705,")


def test_9600_baud_carries_only_the_gga_at_10_hz(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(baud=9600)
    dropped = gps.stats["baud_dropped"]
    run(gps, clock, 1.0, 0.1)
    data = host.read_all()
    kinds = [NMEAReader.parse(ln).msgID for ln in lines(data)]
    assert kinds == ["GGA"] * 10
    assert gps.stats["baud_dropped"] - dropped == 30
    assert len(data) <= 10 * 96  # 9600 Bd, 8N1: 96 characters per 100 ms


def test_pmtk251_switches_the_receiver_and_the_host_must_follow(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(baud=9600)
    host.send(b"$PMTK251,115200*1F\r\n")
    gps.pump()
    assert gps.baud == 115200
    run(gps, clock, 0.3, 0.1)
    noise = host.read_all()
    assert noise and b"$GPGGA" not in noise and gps.stats["baud_mismatch_bytes"] == len(noise)
    host.send(b"$PMTK220,200*2C\r\n")  # sent at the old speed: lost
    gps.pump()
    assert gps.period_s == 0.1 and gps.stats["cmd_lost"] == 1
    host.set_baud(115200)
    assert gps.host_baud() == 115200
    run(gps, clock, 0.1, 0.1)
    assert {NMEAReader.parse(ln).msgID for ln in lines(host.read_all())} == {"GGA", "GSA", "RMC", "VTG"}


def test_nav_pvt_poll_is_answered(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(protocol="both")
    run(gps, clock, 0.1, 0.1)
    host.read_all()
    host.send(b"\xb5\x62\x01\x07\x00\x00\x08\x19")
    gps.pump()
    msgs = [m for _, m in UBXReader(io.BytesIO(host.read_all()), protfilter=2)]
    assert [m.identity for m in msgs] == ["NAV-PVT"]


# --- faults -------------------------------------------------------------------------------------


def _checksum_ok(ln: bytes) -> bool:
    if not ln.startswith(b"$") or b"*" not in ln:
        return False
    body, _, hh = ln[1:].partition(b"*")
    try:
        return int(hh[:2], 16) == nmea_checksum(body.decode("ascii"))
    except (ValueError, UnicodeDecodeError):
        return False


def test_bad_checksums_are_injected_counted_and_rejected_by_the_oracle(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(faults=GpsFaults(bad_checksum_rate=0.2))
    run(gps, clock, 5.0, 0.1)
    ls = lines(host.read_all())
    bad = [ln for ln in ls if not _checksum_ok(ln)]
    assert len(bad) == gps.injected["bad_checksum"] and 20 < len(bad) < 65
    for ln in bad[:5]:
        with pytest.raises(NMEAParseError):
            NMEAReader.parse(ln)


def _pieces(data: bytes) -> list[bytes]:
    """The stream cut at every '$', as a resynchronising reader sees it: candidate sentences."""
    return [b"$" + p for p in data.split(b"$")[1:]]


def _valid_piece(p: bytes) -> bool:
    return p.endswith(b"\r\n") and _checksum_ok(p[:-2])


def test_truncated_sentences(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(faults=GpsFaults(truncate_rate=0.1))
    sent = gps.stats["messages"]
    run(gps, clock, 5.0, 0.1)
    pieces = _pieces(host.read_all())
    sent = gps.stats["messages"] - sent
    cut = gps.injected["truncate"]
    assert 5 < cut < 40 and len(pieces) == sent
    assert sum(map(_valid_piece, pieces)) == sent - cut
    assert sum(1 for p in pieces if not p.endswith(b"\r\n")) == cut  # a cut sentence loses its CRLF


def test_merged_sentences_carry_one_valid_checksum(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(faults=GpsFaults(merge_rate=0.1))
    sent = gps.stats["messages"]
    run(gps, clock, 5.0, 0.1)
    data = host.read_all()
    sent = gps.stats["messages"] - sent
    merged = gps.injected["merge"]
    assert 5 < merged < 40
    two_dollar = [ln for ln in lines(data) if ln.count(b"$") == 2]
    assert len(two_dollar) == merged and all(_checksum_ok(ln) for ln in two_dollar)
    pieces = _pieces(data)
    assert len(pieces) == sent + merged
    assert sum(map(_valid_piece, pieces)) == sent - merged  # neither half passes on its own


def test_garbage_nan_no_fix_and_silence(make) -> None:  # type: ignore[no-untyped-def]
    faults = GpsFaults(garbage_rate=0.2, nan_rate=0.2, no_fix_windows=((101.0, 0.5),),
                       silent_windows=((102.0, 0.5),))
    gps, host, clock = make(faults=faults)
    log: list[tuple[float, bytes]] = []
    for _ in range(30):
        clock.advance(0.1)
        gps.pump()
        log.append((round(clock.now(), 6), host.read_all()))
    quiet = [d for t, d in log if 102.0 < t < 102.5]
    assert quiet and all(d == b"" for d in quiet)
    assert gps.injected["silent"] == 5 and gps.injected["no_fix"] == 5
    no_fix = [d for t, d in log if 101.0 < t < 101.5]
    for d in no_fix:
        gga = [ln for ln in lines(d) if b"GPGGA" in ln][-1]
        msg = NMEAReader.parse(gga[gga.index(b"$GPGGA"):])
        assert msg.quality == 0
    nan_lines = [ln for _, d in log for ln in lines(d) if b",nan,M," in ln]
    assert len(nan_lines) == gps.injected["nan"] > 0
    assert gps.injected["garbage"] > 0


def test_position_jumps(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(faults=GpsFaults(jump_every_s=101.0, jump_len_s=0.5, jump_m=30.0), t0=100.0)
    offsets = []
    for _ in range(20):
        clock.advance(0.1)
        gps.pump()
        ep = gps.last_epoch
        offsets.append((ep.t_s, ep.alt_msl_m - ep.true_alt_msl_m))
        host.read_all()
    jumped = [abs(d) for t, d in offsets if 101.0 <= t < 101.5]
    assert len(jumped) == gps.injected["jump"] == 5
    assert all(29.0 < d < 31.0 for d in jumped)
    assert all(abs(d) < 1.0 for t, d in offsets if t < 100.95 or t > 101.55)


def test_device_disappears_and_comes_back_at_the_same_path(make, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    link = tmp_path / "ttyGPS"
    gps, host, clock = make(link_path=str(link), faults=GpsFaults(disconnect_windows=((101.0, 1.0),)))
    old_tty = gps.tty_name
    assert os.path.realpath(link) == old_tty
    run(gps, clock, 0.5, 0.1)
    assert host.read_all()
    run(gps, clock, 0.6, 0.1)  # t = 101.1: gone
    assert not os.path.lexists(link)
    with pytest.raises(OSError):
        got = host.read_all()
        if got == b"":  # some kernels report end of file rather than EIO on a hung-up pty
            raise OSError("hung up")
    run(gps, clock, 1.0, 0.1)  # t = 102.1: back, as a new pty behind the same path
    assert os.path.lexists(link) and gps.injected["disconnect"] == 1
    host2 = Host(str(link))
    try:
        run(gps, clock, 0.2, 0.1)
        assert b"$GPGGA" in host2.read_all()
    finally:
        host2.close()
    assert gps.tty_name != old_tty or os.path.realpath(link) == gps.tty_name


def test_disconnect_needs_a_link_path() -> None:
    with pytest.raises(ValueError, match="link_path"):
        SimGps(WORLD, VirtualClock(), rng=np.random.default_rng(0),
               faults=GpsFaults(disconnect_windows=((1.0, 1.0),)))


def test_a_host_that_does_not_read_loses_bytes_counted(make) -> None:  # type: ignore[no-untyped-def]
    gps, _, clock = make()
    run(gps, clock, 60.0, 1.0)
    assert gps.stats["bytes_dropped"] > 0
    assert gps.stats["bytes_written"] + gps.stats["bytes_dropped"] > 60 * 10 * 200


def test_no_fix_in_nav_pvt(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(protocol="ubx", faults=GpsFaults(no_fix_windows=((100.0, 1.0),)))
    run(gps, clock, 0.2, 0.1)
    msgs = [m for _, m in UBXReader(io.BytesIO(host.read_all()), protfilter=2)]
    assert len(msgs) == 2 and all(m.fixType == 0 and m.gnssFixOk == 0 for m in msgs)
    assert gps.injected["no_fix"] == 2


def test_the_pumping_turn_produces_the_epochs_due_on_the_clock(make) -> None:  # type: ignore[no-untyped-def]
    # what the pumping thread does each turn (SimGps.pump_once), on the virtual clock: every epoch due is
    # written, and the turn sleeps until the next one
    gps, host, clock = make(baud=115200)  # at t = 100 s, the epoch due then already written
    got = bytearray()
    waits = []
    while clock.now() < 104.0 - 1e-9:
        waits.append(gps.pump_once(max_wait_real_s=1.0))
        got += host.read_all()
        clock.advance(waits[-1])
    gps.pump_once(max_wait_real_s=1.0)
    got += host.read_all()
    ggas = [ln for ln in lines(bytes(got)) if ln.startswith(b"$GPGGA")]
    last = gps.last_epoch
    assert last is not None and last.t_s == pytest.approx(104.0)
    assert gps.stats["epochs"] == 40  # 100.1 .. 104.0: every epoch due, each in its own turn
    assert len(ggas) == 40 and all(NMEAReader.parse(ln).quality == 1 for ln in ggas)
    assert waits == pytest.approx([0.1] * 40, abs=1e-6)  # asleep until the next epoch, never polling


def test_the_pumping_turn_sleeps_between_epochs_and_a_command_is_answered_at_once(make) -> None:  # type: ignore[no-untyped-def]
    """A 1 Hz receiver's turn sleeps until the next epoch (capped), yet a PMTK command between epochs is
    acknowledged by the very next turn (the thread's select wakes for the host's write), not at the epoch."""
    gps, host, clock = make(rate_hz=1.0, baud=115200)
    assert gps.pump_once(max_wait_real_s=2.0) == pytest.approx(1.0)  # epoch 0 written, asleep until t = 1 s
    host.read_all()
    clock.advance(0.25)
    host.send(nmea_sentence("PMTK000"))
    assert gps.pump_once(max_wait_real_s=2.0) == pytest.approx(0.75)
    assert nmea_sentence("PMTK001,000,3") in host.read_all()
    assert gps.stats["epochs"] == 0  # the command did not wait for (or make) an epoch
    assert gps.pump_once(max_wait_real_s=0.5) == pytest.approx(0.5)  # the cap keeps stop_thread prompt


def test_the_pumping_thread_runs_and_stops() -> None:
    from sim.clock import ScaledClock

    with SimGps(WORLD, ScaledClock(10.0), rng=np.random.default_rng(2), baud=115200) as gps:
        gps.start_thread()
        gps.stop_thread()  # joins: the thread ended
        assert gps._thread is None


def test_an_unterminated_command_does_not_grow_without_bound(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, _ = make()
    for _ in range(20):
        host.send(b"$" + b"x" * 500)  # never a line end
        gps.pump()
    assert len(gps._inbuf) <= 256 + 1
    host.send(b"\r\n" + nmea_sentence("PMTK220,200"))
    gps.pump()
    assert gps.period_s == 0.2


def test_skip_until_drops_the_epochs_of_a_stopped_truth(make) -> None:  # type: ignore[no-untyped-def]
    # a live truth that stopped: the epochs before it returns never reach the line, counted
    gps, host, clock = make(rate_hz=10.0)
    clock.advance(1.0)
    assert gps.skip_until(clock.now()) == 9  # 100.1 .. 100.9: those due before 101.0
    assert gps.skip_until(clock.now() - 0.5) == 0  # never moves back
    gps.pump()  # the truth is back at 101.0: that epoch goes out, none before it
    assert len([ln for ln in lines(host.read_all()) if b"GGA" in ln]) == 1 and gps.stats["skipped"] == 9
    run(gps, clock, 0.5)
    assert len([ln for ln in lines(host.read_all()) if b"GGA" in ln]) == 5


def test_host_frames_are_cut_in_order_and_an_unfinished_one_waits() -> None:
    buf = bytearray(NAV_PVT_POLL + b"\xb5\x62\x06" * 3 + b"junk$PMTK000*32\r\n$PMTK2")
    assert take_host_frames(buf) == [NAV_PVT_POLL, b"$PMTK000*32\r"]
    assert buf == b"$PMTK2"  # the line end has not come yet
    buf += b"20,200*1F\r\n"
    assert take_host_frames(buf) == [b"$PMTK220,200*1F\r"] and buf == b""
    buf += b"$" + b"y" * 300  # no line end within 256 characters: noise
    assert take_host_frames(buf) == [] and buf == b""


def test_fit_baud_keeps_what_the_line_carries_in_order() -> None:
    msgs = [b"a" * 60, b"b" * 50, b"c" * 30]
    assert fit_baud(msgs, 96.0) == ([msgs[0], msgs[2]], 1)  # 9600 Bd at 10 Hz: 96 characters an epoch
    assert fit_baud(msgs, 1e6) == (msgs, 0)


def test_a_fast_line_drops_nothing_and_counts_no_drop(make) -> None:  # type: ignore[no-untyped-def]
    gps, host, clock = make(baud=115200, protocol="both")
    run(gps, clock, 1.0, 0.1)
    assert host.read_all() and gps.stats["epochs"] == 10
    assert "baud_dropped" not in gps.stats  # the key appears with the first drop, as in the reports


def test_the_pty_line_publishes_its_link_carries_bytes_and_removes_it(tmp_path: Path) -> None:
    from sim.gps import PtyLine

    link = str(tmp_path / "ttyGPS")
    line = PtyLine(link)
    line.open(38400)
    try:
        assert os.path.islink(link) and os.readlink(link) == line.tty_name and line.port_path == link
        host = Host(link)
        assert line.host_baud() == 38400  # the speed it was opened at, until the host sets its own
        host.set_baud(9600)
        assert line.host_baud() == 9600
        host.send(b"$PMTK000*32\r\n")
        assert b"".join(line.read_chunks()) == b"$PMTK000*32\r\n" and line.read_chunks() == []
        assert line.write(b"raw\r\n") == 5 and host.read_all() == b"raw\r\n"  # raw mode: CRLF as written
        host.close()
    finally:
        line.close()
    assert not os.path.lexists(link) and line.fd is None and line.host_baud() is None
    assert PtyLine(None).port_path == ""  # no link: the pty's own name, once opened
