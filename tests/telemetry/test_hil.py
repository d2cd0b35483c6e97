"""HIL in and out: HIL_SENSOR / HIL_GPS encode and decode to the same samples, bad values are refused."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hilnav.samples import BaroSample, GpsFix, ImuSample
from hilnav.telemetry import encode
from hilnav.telemetry.hil import HilOut, HilReset, HilSource, decode
from hilnav.telemetry.links import Link
from hilnav.telemetry.mav import mavlink as m
from hilnav.telemetry.signing import SigningMAVLink
from tests.telemetry.conftest import MemoryTransport


def isa_alt(p_pa: float) -> float:
    return 44330.77 * (1.0 - (p_pa / 101325.0) ** 0.190263)


def wire(msg: Any) -> Any:
    """Through the wire (pack, parse): float32 fields, as a receiver sees them."""
    mav = m.MAVLink(None, 1, 191)
    (out,) = m.MAVLink(None, 2, 1).parse_buffer(bytes(msg.pack(mav)))
    return out


def test_imu_baro_gps_round_trip() -> None:
    imu = ImuSample(12.345, 0.1, -0.2, -9.81, 0.01, -0.02, 0.03, temp_c=31.5)
    (got,) = decode(wire(encode.hil_sensor(imu)), isa_alt)
    assert isinstance(got, ImuSample) and got.t_s == pytest.approx(12.345, abs=1e-6)
    assert (got.ax_mps2, got.az_mps2, got.gz_radps) == pytest.approx((0.1, -9.81, 0.03), rel=1e-6)
    baro = BaroSample(12.35, 95461.25, 24.5, isa_alt(95461.25))
    (b,) = decode(wire(encode.hil_sensor_baro(baro)), isa_alt)
    assert isinstance(b, BaroSample) and b.pressure_pa == pytest.approx(95461.25, abs=0.01)
    assert b.alt_m == pytest.approx(baro.alt_m, abs=0.01) and b.temp_c == pytest.approx(24.5)
    fix = GpsFix(12.4, 3, 44.8, 20.45, 512.345, 1.5, -0.5, -2.25, 9, 0.9, 1.4)
    (g,) = decode(wire(encode.hil_gps(fix)), isa_alt)
    assert isinstance(g, GpsFix) and g.valid and g.alt_msl_m == pytest.approx(512.345, abs=1e-3)
    assert g.vz_down_mps == pytest.approx(-2.25) and g.vdop == pytest.approx(1.4) and g.num_sv == 9
    # NMEA gives no vertical velocity: it stays unknown through HIL, never 0 m/s
    (g,) = decode(wire(encode.hil_gps(GpsFix(12.5, 3, 44.8, 20.45, 512.0, 1.5, -0.5))), isa_alt)
    assert math.isnan(g.vz_down_mps) and g.vn_mps == pytest.approx(1.5)


def test_fields_updated_and_reset_bit_are_honoured() -> None:
    msg = m.MAVLink_hil_sensor_message(2_000_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 1000.0, 0, 0, 20.0,
                                       encode.HIL_BARO_FIELDS | encode.HIL_SENSOR_RESET)
    out = decode(wire(msg), isa_alt)
    assert out is not None and isinstance(out[0], HilReset) and isinstance(out[1], BaroSample) and len(out) == 2
    # accel bits without the gyro bits: no IMU sample (a half-updated sample is not a sample)
    msg = m.MAVLink_hil_sensor_message(2_000_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x7)
    assert decode(wire(msg), isa_alt) == []


@pytest.mark.parametrize(
    "msg",
    [
        m.MAVLink_hil_sensor_message(1, 0, 0, 1e9, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, encode.HIL_IMU_FIELDS),
        m.MAVLink_hil_sensor_message(1, 0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, encode.HIL_IMU_FIELDS),
        m.MAVLink_hil_sensor_message(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 5.0, 0, 0, 0, encode.HIL_BARO_FIELDS),
        m.MAVLink_hil_sensor_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, encode.HIL_IMU_FIELDS),
        m.MAVLink_hil_gps_message(1, 3, 0, 0, 2**31 - 1, 0, 0, 0, 0, 0, 0, 0, 0),
    ],
)
def test_implausible_values_are_refused(msg: Any) -> None:
    assert decode(wire(msg), isa_alt) is None


def test_source_and_out_over_a_link() -> None:
    """HilOut's packets, fed to a HilSource, come out as the samples that went in (bad ones counted)."""
    out_t, in_t = MemoryTransport(datagram=True), MemoryTransport(datagram=True)
    counters: dict[str, int] = {}

    def factory(link: Link) -> SigningMAVLink:
        return SigningMAVLink(link, 1, 191)

    out = HilOut("udpout:127.0.0.1:14560", factory, counters, opener=lambda url: out_t)
    src = HilSource("udpin:127.0.0.1:14560", factory, counters, isa_alt, opener=lambda url: in_t)
    samples: list[Any] = []
    for i in range(200):
        t = 1.0 + i * 0.005
        samples.append(ImuSample(t, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0))
        if i % 10 == 0:
            samples.append(BaroSample(t, 95000.0 + i, 20.0, isa_alt(95000.0 + i)))
        if i % 20 == 0:
            samples.append(GpsFix(t, 3, 44.8, 20.45, 500.0 + i * 0.01))
    for s in samples:
        out.put(s, 0.0)
    in_t.inbox = [*out_t.outbox, b"\xfd\x09garbage"]
    got = src.read(0.0)
    assert [type(s) for s in got] == [type(s) for s in samples]
    assert [round(s.t_s, 6) for s in got] == [round(s.t_s, 6) for s in samples]
    assert counters["hil_sensor"] == 220 and counters["hil_gps"] == 10 and counters["hil_out_sensor"] == 220
