"""GPS receiver over a raw pseudo-terminal: epoch merging, counters, UBX precedence, reconnect, MTK set-up."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import select
import threading
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest
from pyubx2 import GET, SET, UBXMessage, UBXReader

from drivers import mtk
from drivers.gps import EpochAssembler, GpsError, GpsReceiver
from drivers.nmea import decode, frame
from hilnav.samples import FIX_2D, FIX_3D, FIX_NONE

from .fakes import ManualClock


class Pty:
    """A raw-mode pseudo-terminal pair; the driver opens ``path``, the test writes to ``master``."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # a cooked pty rewrites CR LF and echoes (reference/drivers.md §4)
        self.path = os.ttyname(self.slave)

    def write(self, data: bytes | str) -> None:
        os.write(self.master, data.encode("ascii") if isinstance(data, str) else data)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def pty() -> Iterator[Pty]:
    p = Pty()
    yield p
    p.close()


def epoch(t: str, alt: str = "545.4", quality: str = "1", dim: str = "3") -> str:
    """RMC, VTG, GGA, GSA of one epoch at UTC ``t`` (hhmmss.ss), as CR LF lines."""
    lines = [
        frame(f"GNRMC,{t},A,4807.038,N,01131.000,E,010.0,090.0,130126,,,A"),
        frame("GNVTG,090.0,T,,M,010.0,N,018.5,K,A"),
        frame(f"GNGGA,{t},4807.038,N,01131.000,E,{quality},09,0.8,{alt},M,46.9,M,,"),
        frame(f"GNGSA,A,{dim},01,02,03,04,05,06,07,08,09,,,,1.5,0.8,1.2"),
    ]
    return "".join(line + "\r\n" for line in lines)


def test_open_failure_is_actionable() -> None:
    with pytest.raises(GpsError, match=r"cannot open GPS port /nonexistent/ttyAMA0: .*dialout group"):
        GpsReceiver("/nonexistent/ttyAMA0").start()


def test_the_constructor_opens_nothing() -> None:
    rx = GpsReceiver("/nonexistent/ttyAMA0")  # no error: nothing opened yet
    assert not rx.is_open and rx.fileno() == -1
    assert rx.read_available() == [] and rx.counters()["reopens"] == 0  # never started: no reopen attempts


def test_arguments_checked_before_opening() -> None:
    with pytest.raises(ValueError, match="protocol"):
        GpsReceiver("/dev/null", protocol="sirf")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mtk_setup=True"):
        GpsReceiver("/dev/null", rate_hz=10)
    with pytest.raises(ValueError, match="10 Hz"):
        GpsReceiver("/dev/null", mtk_setup=True, rate_hz=20)


def test_epochs_merge_into_one_fix_each(pty: Pty) -> None:
    clock = ManualClock(10.0)
    rx = GpsReceiver(pty.path, clock=clock.now)
    rx.start()
    pty.write(epoch("120000.00"))
    clock.t_s = 10.05
    assert rx.read_fix(0.05) is None  # the first epoch's sentence set is not known yet
    clock.t_s = 10.1
    pty.write(epoch("120000.10", alt="546.0"))
    fix = rx.read_fix(1.0)
    assert fix is not None and fix.t_s == pytest.approx(10.05)  # received in the read at 10.05
    assert fix.fix_type == FIX_3D and fix.valid and fix.num_sv == 9
    assert fix.alt_msl_m == 545.4 and fix.hdop == 0.8 and fix.vdop == 1.2
    assert fix.vn_mps == pytest.approx(0.0, abs=1e-9) and fix.ve_mps == pytest.approx(10.0 * 1852 / 3600)
    assert math.isnan(fix.vz_down_mps)
    # from the second epoch on, a fix is complete as soon as its last sentence arrived
    fix2 = rx.read_fix(1.0)
    # its UTC is 0.10 s after the first's and it came with no more delay: valid at 10.10
    assert fix2 is not None and fix2.alt_msl_m == 546.0 and fix2.t_s == pytest.approx(10.1)
    assert rx.sentences_ok == 8 and rx.fixes == 2
    rx.close()


def test_fix_states(pty: Pty) -> None:
    rx = GpsReceiver(pty.path)
    rx.start()
    pty.write(epoch("000001.00", quality="0", alt="", dim="1") + epoch("000002.00", dim="2") + epoch("000003.00"))
    fixes = []
    while (f := rx.read_fix(0.5)) is not None:
        fixes.append(f)
    assert [f.fix_type for f in fixes] == [FIX_NONE, FIX_2D, FIX_3D]
    assert not fixes[0].valid and not fixes[1].valid and fixes[2].valid
    rx.close()


def test_bad_input_is_counted_and_skipped(pty: Pty) -> None:
    rx = GpsReceiver(pty.path)
    rx.start()
    good = frame("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    pty.write(b"\x00\x01\x02garbage\r\n")
    pty.write(good[:-2] + "00\r\n")  # wrong checksum
    pty.write(good[:-3] + "\r\n")  # no checksum
    pty.write(frame("GPGGA,123519,4807.038,X,01131.000,E,1,08,0.9,545.4,M,46.9,M,,") + "\r\n")
    pty.write(good + "\r\n")
    deadline_fixes = []
    for _ in range(20):
        deadline_fixes += rx.read_available()
        select.select([rx.fileno()], [], [], 0.01)
        if rx.sentences_ok:
            break
    assert rx.sentences_ok == 1
    assert rx.checksum_errors == 2 and rx.malformed == 1 and rx.bytes_garbage == 10
    assert set(rx.counters()) >= {"sentences_ok", "checksum_errors", "malformed", "bytes_garbage", "reopens"}
    rx.close()


def _pvt(vel_d_mm_s: int) -> bytes:
    msg = UBXMessage(
        "NAV", "NAV-PVT", GET, iTOW=1000, fixType=3, gnssFixOk=1, numSV=14, lon=11.5, lat=48.1,
        hMSL=545400, vAcc=800, velN=100, velE=200, velD=vel_d_mm_s, sAcc=50,
    )  # fmt: skip
    return msg.serialize()  # type: ignore[no-any-return]


def test_ubx_nav_pvt_gives_vertical_velocity_and_takes_precedence(pty: Pty) -> None:
    rx = GpsReceiver(pty.path, protocol="auto")
    rx.start()
    pty.write(_pvt(-1500) + epoch("120000.00").encode() + epoch("120000.10").encode())
    fix = rx.read_fix(1.0)
    assert fix is not None and fix.vz_down_mps == pytest.approx(-1.5) and fix.vz_std_mps == pytest.approx(0.05)
    assert fix.alt_std_m == pytest.approx(0.8) and fix.alt_msl_m == pytest.approx(545.4)
    assert rx.read_fix(0.1) is None  # the NMEA copies of the epoch are not reported twice
    assert rx.sentences_ok == 8 and rx.ubx_ok == 1
    rx.close()


def test_protocol_nmea_ignores_ubx(pty: Pty) -> None:
    rx = GpsReceiver(pty.path, protocol="nmea")
    rx.start()
    pty.write(_pvt(-1500) + epoch("120000.00").encode() + epoch("120000.10").encode())
    fix = rx.read_fix(1.0)
    assert fix is not None and math.isnan(fix.vz_down_mps)
    rx.close()


def test_protocol_ubx_requests_nav_pvt(pty: Pty) -> None:
    rx = GpsReceiver(pty.path, protocol="ubx")
    rx.start()
    select.select([pty.master], [], [], 1.0)
    sent = os.read(pty.master, 100)
    # CFG-MSG short form (class, id, rate on this port); pyubx2 verifies the checksum while parsing
    assert sent[:9] == bytes.fromhex("b56206010300010701")
    parsed = UBXReader.parse(sent, msgmode=SET)
    assert parsed.identity == "CFG-MSG" and (parsed.msgClass, parsed.msgID) == (1, 7)
    rx.close()


def test_disconnect_is_counted_and_the_port_reopened(tmp_path: Path) -> None:
    clock = ManualClock(0.0)
    first = Pty()
    link = tmp_path / "ttyGPS"
    link.symlink_to(first.path)
    rx = GpsReceiver(str(link), clock=clock.now)
    rx.start()
    first.write(epoch("120000.00"))
    assert rx.read_fix(0.05) is None
    first.close()  # the device vanishes
    for _ in range(3):
        assert rx.read_available() == []  # never raises
    assert rx.port_errors == 1 and not rx.is_open and rx.fileno() == -1
    second = Pty()
    link.unlink()
    link.symlink_to(second.path)
    assert rx.read_available() == [] and rx.reopens == 0  # back-off: not yet
    clock.t_s = 10.0
    rx.read_available()
    assert rx.reopens == 1 and rx.is_open
    second.write(epoch("120001.00") + epoch("120001.10"))
    assert rx.read_fix(1.0) is not None
    rx.close()
    second.close()


class MtkResponder(threading.Thread):
    """Acknowledges PMTK314/220 the way an MTK receiver does (or not at all when ``silent``)."""

    def __init__(self, pty: Pty, flags: dict[int, int]) -> None:
        super().__init__(daemon=True)
        self.pty = pty
        self.flags = flags
        self.received: list[str] = []
        self.stop = threading.Event()

    def run(self) -> None:
        buf = b""
        while not self.stop.is_set():
            r, _, _ = select.select([self.pty.master], [], [], 0.02)
            if not r:
                continue
            try:
                buf += os.read(self.pty.master, 256)
            except OSError:
                return
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                text = line.decode("ascii").strip()
                self.received.append(text)
                cmd = int(text[5:8])
                if cmd in self.flags:
                    self.pty.write(frame(f"PMTK001,{cmd},{self.flags[cmd]}") + "\r\n")


def test_mtk_setup_sends_commands_and_checks_acks(pty: Pty) -> None:
    resp = MtkResponder(pty, {314: 3, 220: 3})
    resp.start()
    rx = GpsReceiver(pty.path, mtk_setup=True, rate_hz=10, ack_timeout_s=1.0)
    rx.start()
    resp.stop.set()
    resp.join()
    assert resp.received == [mtk.set_output(), "$PMTK220,100*2F"]
    assert rx.setup_problems == []
    rx.close()


def test_mtk_setup_reports_what_failed(pty: Pty) -> None:
    resp = MtkResponder(pty, {314: 1})  # 314 "unsupported", 220 never acknowledged
    resp.start()
    rx = GpsReceiver(pty.path, mtk_setup=True, rate_hz=5, ack_timeout_s=0.2)
    rx.start()
    resp.stop.set()
    resp.join()
    assert len(rx.setup_problems) == 2
    assert "PMTK001,314,1 (unsupported command)" in rx.setup_problems[0]
    assert "$PMTK220,200*2C: no PMTK001 acknowledgement" in rx.setup_problems[1]
    rx.close()


def test_assembler_learns_a_smaller_sentence_set() -> None:
    asm = EpochAssembler()
    lines = [
        frame("GPGGA,000001,4807.038,N,01131.000,E,1,08,0.9,1.0,M,46.9,M,,"),
        frame("GPRMC,000001,A,4807.038,N,01131.000,E,000.0,,130126,,,A"),
        frame("GPGGA,000002,4807.038,N,01131.000,E,1,08,0.9,2.0,M,46.9,M,,"),
        frame("GPRMC,000002,A,4807.038,N,01131.000,E,000.0,,130126,,,A"),
    ]
    out = [asm.add(decode(line), float(i)) for i, line in enumerate(lines)]
    assert [len(o) for o in out] == [0, 0, 1, 1]  # epoch 1 closes at epoch 2; epoch 2 when its RMC came
    assert out[3][0].alt_msl_m == 2.0 and out[3][0].vn_mps == 0.0  # empty course at standstill
    assert asm.flush() == []


def test_validity_clock_removes_the_latency_jitter_and_the_configured_latency() -> None:
    from drivers.gps import ValidityClock

    # epochs at UTC 100.0, 100.1, ... received 5.0 s (host clock) + 0.1 k + a varying output latency
    latencies = [0.08, 0.05, 0.02, 0.10, 0.06, 0.03, 0.11, 0.02, 0.07, 0.09]
    vc = ValidityClock(86400.0)
    shifted = ValidityClock(86400.0, latency_s=0.02)  # the receiver's own 20 ms, from its datasheet
    out, out_shifted = [], []
    for k, lat in enumerate(latencies):
        t_rx = 5.0 + 0.1 * k + lat
        out.append(vc.map(100.0 + 0.1 * k, t_rx))
        out_shifted.append(shifted.map(100.0 + 0.1 * k, t_rx))
        assert out[-1] <= t_rx  # never after the bytes arrived
    assert out[0] == pytest.approx(5.08) and out[1] == pytest.approx(5.15)  # the best latency so far
    # once a 20 ms epoch has been seen, every fix is valid 20 ms after its UTC on the host clock
    for k in range(2, len(latencies)):
        assert out[k] == pytest.approx(5.0 + 0.1 * k + 0.02, abs=1e-9)
        assert out_shifted[k] == pytest.approx(5.0 + 0.1 * k, abs=1e-9)
    assert all(b > a for a, b in itertools.pairwise(out))
    with pytest.raises(ValueError, match="latency_s"):
        ValidityClock(86400.0, latency_s=-0.01)


def test_validity_clock_midnight_jumps_and_missing_time() -> None:
    from drivers.gps import ValidityClock

    vc = ValidityClock(86400.0)
    assert vc.map(86399.9, 50.0) == pytest.approx(50.0)
    assert vc.map(0.0, 50.1) == pytest.approx(50.1)  # midnight: UTC of day starts again at 0
    assert vc.map(0.1, 50.25) == pytest.approx(50.2)
    assert vc.map(math.nan, 50.3) == 50.3  # no fix time: the receive time
    # the receiver's clock is set 30 s forward: the old offsets are no guide any more
    assert vc.map(30.5, 50.4) == pytest.approx(50.4) and vc.resets == 1
    assert vc.map(30.6, 50.5) == pytest.approx(50.5)
    # one epoch read 2 s late (the host held the reader up): it keeps its receive time, nothing resets
    assert vc.map(30.7, 52.6) == pytest.approx(52.6)
    assert vc.map(30.8, 52.7) == pytest.approx(52.7)  # still held up: still its receive time
    assert vc.map(32.9, 52.8) == pytest.approx(52.8) and vc.resets == 1  # on time again
    # the receiver's clock is set 5 s back: late epochs at first, then a new offset
    out = [vc.map(28.0 + 0.1 * k, 52.9 + 0.1 * k) for k in range(12)]
    assert vc.resets == 2 and out[-1] == pytest.approx(52.9 + 1.1)
