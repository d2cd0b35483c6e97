"""Property-based fuzzing of the paths untrusted bytes take, end to end (what tests/drivers and
tests/telemetry do not already cover).

* GPS: mutated but *checksum-valid* NMEA epochs and UBX NAV-PVT frames (the corruption a checksum
  cannot catch: a receiver bug, a hostile device) written to a real pseudo-terminal and read by
  ``GpsReceiver.read_available`` — the service's own path; every fix it produces is then fed to a
  navigating Estimator. Nothing may escape as an exception, a fix the driver calls valid must be
  plausible, and the estimate must stay finite.
* MAVLink: the service's live-tuning parameters (``Service._params``, what PARAM_SET reaches) with
  any float, NaN and infinities included: refused with ValueError or taken, never an unstable or
  non-finite configuration, never another exception.

Deterministic: ``derandomize=True``; 2400 examples in all (800 a test).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import tty
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import ubx
from drivers.gps import GpsReceiver
from drivers.nmea import checksum
from hilnav.nav import Estimator, NavConfig
from hilnav.samples import PHASE_NAV, BaroSample, GpsFix, ImuSample

FUZZ = settings(max_examples=500, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

GOOD_EPOCH = (
    "GPGGA,120000.00,4448.0000,N,02027.0000,E,1,10,0.9,500.0,M,47.0,M,,",
    "GPGSA,A,3,01,02,03,04,05,06,07,08,09,10,,,1.5,0.9,1.2",
    "GPRMC,120000.00,A,4448.0000,N,02027.0000,E,0.0,0.0,010626,,,A",
    "GPVTG,0.0,T,,M,0.0,N,0.0,K,A",
)


def _sentence(body: str) -> bytes:
    return f"${body}*{checksum(body):02X}\r\n".encode("ascii", "replace")


class Pty:
    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            os.close(fd)


@pytest.fixture(scope="module")
def receiver() -> Iterator[tuple[Pty, GpsReceiver]]:
    pty = Pty()
    rx = GpsReceiver(pty.path, baudrate=115200, protocol="auto")
    rx.start()
    yield pty, rx
    rx.close()
    pty.close()


@pytest.fixture(scope="module")
def navigating() -> Estimator:
    """An estimator that has aligned on a still vehicle (static IMU, baro and GPS at 500 m)."""
    est = Estimator(NavConfig())
    t = 0.0
    k = 0
    while est.phase != PHASE_NAV:
        t = k * 0.005
        est.update(ImuSample(t, 0.0, 0.0, -9.806, 0.0, 0.0, 0.0, 25.0))
        if k % 4 == 0:
            est.update(BaroSample(t, 95461.0, 20.0, 500.0))
        if k % 20 == 0:
            est.update(GpsFix(t, 3, 44.8, 20.45, 500.0, 0.0, 0.0, math.nan, 10, 0.9))
        k += 1
    return est


def _check_fix(f: GpsFix) -> None:
    if f.valid:
        assert -90.0 <= f.lat_deg <= 90.0 or math.isnan(f.lat_deg), f
        assert -180.0 <= f.lon_deg <= 180.0 or math.isnan(f.lon_deg), f
        assert math.isfinite(f.alt_msl_m)


def _feed(est: Estimator, fixes: list[GpsFix]) -> None:
    e = copy.deepcopy(est)
    t = e.solution().t_s
    for f in fixes:
        t += 0.005
        e.update(ImuSample(t, 0.0, 0.0, -9.806, 0.0, 0.0, 0.0, 25.0))
        e.update(dataclasses.replace(f, t_s=t))
        s = e.solution()
        assert math.isfinite(s.alt_m) and math.isfinite(s.vz_down_mps) and math.isfinite(s.alt_std_m)


def _read(pty: Pty, rx: GpsReceiver, data: bytes) -> list[GpsFix]:
    fixes: list[GpsFix] = []
    view = memoryview(data)
    while view:
        n = os.write(pty.master, view[:1024])
        view = view[n:]
        fixes.extend(rx.read_available())
    fixes.extend(rx.read_available())
    return fixes


field_text = st.one_of(
    st.text(alphabet="0123456789.-+eE", max_size=12),
    st.sampled_from(["", "nan", "inf", "-inf", "1e308", "-0", "99999999", "4", "9", "0"]),
    st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126, blacklist_characters="$*,\r\n"),
            max_size=8),
)


@st.composite
def mutated_epoch(draw: Any) -> bytes:
    """A good epoch with fields replaced, dropped or duplicated, then re-checksummed."""
    out = []
    for body in GOOD_EPOCH:
        fields = body.split(",")
        for _ in range(draw(st.integers(0, 3))):
            i = draw(st.integers(1, len(fields) - 1))
            action = draw(st.sampled_from(["replace", "drop", "dup"]))
            if action == "replace":
                fields[i] = draw(field_text)
            elif action == "drop" and len(fields) > 2:
                del fields[i]
            else:
                fields.insert(i, fields[i])
        out.append(_sentence(",".join(fields)))
    return b"".join(draw(st.permutations(out)) if draw(st.booleans()) else out)


@FUZZ
@given(epochs=st.lists(mutated_epoch(), min_size=1, max_size=3))
def test_checksum_valid_nmea_with_hostile_fields(receiver: tuple[Pty, GpsReceiver], navigating: Estimator,
                                                 epochs: list[bytes]) -> None:
    pty, rx = receiver
    fixes = _read(pty, rx, b"".join(epochs) + b"".join(_sentence(b) for b in GOOD_EPOCH))
    for f in fixes:
        _check_fix(f)
    _feed(navigating, fixes)


@st.composite
def mutated_nav_pvt(draw: Any) -> bytes:
    payload = bytearray(draw(st.binary(min_size=ubx.NAV_PVT_LEN, max_size=ubx.NAV_PVT_LEN)))
    if draw(st.booleans()):  # a plausible fix with some fields hostile
        payload[20] = draw(st.sampled_from([2, 3, 4]))
        payload[21] |= 0x01
    length = draw(st.sampled_from([ubx.NAV_PVT_LEN, ubx.NAV_PVT_LEN, 0, 91, 93, 200]))
    body = bytes(payload[:length]) if length <= ubx.NAV_PVT_LEN else bytes(payload) + bytes(length - len(payload))
    return ubx.encode(ubx.CLS_NAV, ubx.ID_NAV_PVT, body)


@FUZZ
@given(frames=st.lists(mutated_nav_pvt(), min_size=1, max_size=4), cut=st.integers(0, 400))
def test_checksum_valid_ubx_with_hostile_payloads(receiver: tuple[Pty, GpsReceiver], navigating: Estimator,
                                                  frames: list[bytes], cut: int) -> None:
    pty, rx = receiver
    data = b"".join(frames)
    data = data[:cut] + data[cut + 1:]  # and one byte lost somewhere
    fixes = _read(pty, rx, data)
    for f in fixes:
        _check_fix(f)
    _feed(navigating, fixes)


# ------------------------------------------------------------------ MAVLink PARAM_SET into the service


@pytest.fixture(scope="module")
def service_params() -> Any:
    from hilnav.daemon import Service
    from hilnav.telemetry.params import ParamStore

    from .conftest import build_cfg

    svc = Service(build_cfg())
    return svc, ParamStore(svc.params())


values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3),
                   st.sampled_from([0.0, -0.0, 1e-300, 3.0, 2.9999999, 4.0, -1.0]))
names = st.one_of(st.sampled_from(["NAV_C1", "NAV_C2", "NAV_C3", "NAV_C1KF", "NAV_C2KF", "NAV_DMAX",
                                   "NAV_BARO_GATE", "NAV_GPS_GATE", "NAV_MODE"]),
                  st.text(max_size=20))


@FUZZ
@given(name=names, value=values, param_type=st.sampled_from([9, 9, 9, 6, 0, 255]))
def test_param_set_values_are_taken_or_refused_never_unstable(service_params: Any, name: str, value: float,
                                                              param_type: int) -> None:
    svc, store = service_params
    before = svc.estimator.cfg
    outcome = store.set(name, value, param_type)
    if outcome.refused:
        assert svc.estimator.cfg == before  # refused: nothing changed ...
        assert not outcome.refused.startswith("setter failed")  # ... and for a reason, not by a crash
    else:
        assert math.isfinite(value) and outcome.index is not None
    for i in range(store.count):
        assert math.isfinite(store.value(i))
    cfg = svc.estimator.cfg
    NavConfig(**{f: getattr(cfg, f) for f in cfg.__dataclass_fields__})  # still passes its own validation
