"""Hardware-in-the-loop over MAVLink: sensors in from HIL_SENSOR / HIL_GPS, and out to a second hilnav.

In (``hilnav --hil-in URL``): :class:`HilSource` reads a link on which a simulator (a second hilnav
with ``--sim --hil-out``, or PX4's / ArduPilot's SITL bridge) sends

* HIL_SENSOR #107: body-FRD specific force (m/s²) and rates (rad/s), abs_pressure (hPa), temperature
  (°C); ``fields_updated`` says which fields are new: an IMU sample needs all six accel/gyro bits, a
  baro sample the abs_pressure bit; bit 31 (reset) means the simulation restarted its world;
* HIL_GPS #113: alt (mm MSL), vn/ve/vd (cm/s, vd down; -32768 = not known, hilnav's convention: the
  definition has no such value, and a receiver without vertical velocity must not read as 0 m/s),
  eph/epv (DOP x 100), fix_type;

and turns them into ImuSample / BaroSample / GpsFix stamped with ``time_usec`` (seconds): the estimator
runs on the simulator's time, whatever the transport's delay. Decoding is pure (:func:`decode`); a
message whose values are not finite or out of range is counted (``hil_rejected``) and never raised.

Out (``hilnav --sim --hil-out URL``): :class:`HilOut` sends every IMU sample the simulated devices
deliver (200 Hz) as a HIL_SENSOR with the accel/gyro bits, every baro sample as a HIL_SENSOR of its own
with the pressure bits (each at its own sample time, so the receiver's samples keep their times
exactly), and every GPS fix as a HIL_GPS, on its own link (sequence numbers of its own, signed when
signing is on).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from hilnav.atmosphere import G0_MPS2
from hilnav.samples import FIX_3D, BaroSample, GpsFix, ImuSample
from hilnav.telemetry import encode
from hilnav.telemetry.links import Link, Transport, open_transport
from hilnav.telemetry.mav import mavlink

Sample = ImuSample | BaroSample | GpsFix

#: a HIL link carries 210 messages a second (200 Hz IMU, 10 Hz GPS): this many per poll is 1.2 s of them
HIL_MESSAGES_PER_POLL = 256
#: plausibility of what a simulator sends (a value outside is a broken sender, not a flight)
MAX_ACCEL_MPS2 = 16 * G0_MPS2 * 2
MAX_RATE_RADPS = math.radians(4000.0)
MIN_PRESSURE_PA, MAX_PRESSURE_PA = 1000.0, 120000.0
_IMU_BITS = encode.HIL_IMU_FIELDS
_PRESSURE_BIT = mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE
_TEMPERATURE_BIT = encode.HIL_TEMPERATURE
#: HIL_GPS eph/epv "unknown"
UNKNOWN_DOP = 0xFFFF


class HilReset:
    """HIL_SENSOR with the reset bit: the simulator restarted; the service restarts the estimator."""

    def __init__(self, t_s: float) -> None:
        self.t_s = t_s


def decode(msg: Any, pressure_altitude_m: Callable[[float], float]) -> list[Sample | HilReset] | None:
    """The samples in one HIL_SENSOR or HIL_GPS ([] when it updates nothing we use; None when it is
    not plausible). ``pressure_altitude_m`` is the ISA altitude of a pressure in Pa (the baro driver's)."""
    kind = msg.get_type()
    t_s = int(msg.time_usec) / 1e6
    if not t_s > 0.0:
        return None
    if kind == "HIL_SENSOR":
        return _decode_sensor(msg, t_s, pressure_altitude_m)
    if kind == "HIL_GPS":
        return _decode_gps(msg, t_s)
    return []


def _decode_sensor(
    msg: Any, t_s: float, pressure_altitude_m: Callable[[float], float]
) -> list[Sample | HilReset] | None:
    fields = int(msg.fields_updated)
    out: list[Sample | HilReset] = []
    if fields & encode.HIL_SENSOR_RESET:
        out.append(HilReset(t_s))
    temp_c = float(msg.temperature) if fields & _TEMPERATURE_BIT else math.nan
    if fields & _IMU_BITS == _IMU_BITS:
        acc = (float(msg.xacc), float(msg.yacc), float(msg.zacc))
        gyr = (float(msg.xgyro), float(msg.ygyro), float(msg.zgyro))
        if not all(math.isfinite(v) and abs(v) <= MAX_ACCEL_MPS2 for v in acc):
            return None
        if not all(math.isfinite(v) and abs(v) <= MAX_RATE_RADPS for v in gyr):
            return None
        out.append(ImuSample(t_s, *acc, *gyr, temp_c=temp_c))
    if fields & _PRESSURE_BIT:
        p_pa = float(msg.abs_pressure) * 100.0
        if not (math.isfinite(p_pa) and MIN_PRESSURE_PA <= p_pa <= MAX_PRESSURE_PA):
            return None
        baro_temp = temp_c if math.isfinite(temp_c) else 15.0  # ISA sea-level temperature when not given
        out.append(BaroSample(t_s, p_pa, baro_temp, pressure_altitude_m(p_pa)))
    return out


def _decode_gps(msg: Any, t_s: float) -> list[Sample | HilReset] | None:
    fix_type = int(msg.fix_type)
    eph, epv = int(msg.eph), int(msg.epv)
    alt_m = int(msg.alt) / 1000.0 if fix_type >= FIX_3D else math.nan
    if fix_type >= FIX_3D and not -1000.0 <= alt_m <= 50000.0:
        return None
    def vel(cm_s: int) -> float:
        return math.nan if cm_s == encode.HIL_VEL_UNKNOWN else cm_s / 100.0

    fix = GpsFix(
        t_s, fix_type,
        lat_deg=int(msg.lat) / 1e7 if fix_type >= 2 else math.nan,
        lon_deg=int(msg.lon) / 1e7 if fix_type >= 2 else math.nan,
        alt_msl_m=alt_m,
        vn_mps=vel(int(msg.vn)), ve_mps=vel(int(msg.ve)), vz_down_mps=vel(int(msg.vd)),
        num_sv=int(msg.satellites_visible),
        hdop=eph / 100.0 if eph != UNKNOWN_DOP else math.nan,
        vdop=epv / 100.0 if epv != UNKNOWN_DOP else math.nan,
    )
    return [fix]


class HilSource:
    """Sensors from a HIL link: :meth:`read` returns the samples (in arrival order) received since the
    last call. ``mav_factory`` is the component's (identity and the shared signing state), so a signed
    HIL link is checked like any other; ``counters`` gets hil_* counts."""

    def __init__(self, url: str, mav_factory: Callable[[Link], Any], counters: dict[str, int],
                 pressure_altitude_m: Callable[[float], float],
                 opener: Callable[[str], Transport] = open_transport) -> None:
        for name in ("hil_sensor", "hil_gps", "hil_rejected", "hil_other", "hil_resets", "hil_dropped"):
            counters.setdefault(name, 0)
        counters.setdefault("link_errors", 0)
        counters.setdefault("sent", 0)
        counters.setdefault("dropped", 0)
        self.counters = counters
        self.link = Link(url, mav_factory, counters, opener)
        self._alt = pressure_altitude_m

    def open(self, now_s: float) -> bool:
        return self.link.ensure_open(now_s)

    def fileno(self) -> int | None:
        return self.link.fileno()

    def read(self, now_s: float) -> list[Sample | HilReset]:
        if not self.link.ensure_open(now_s):
            return []
        out: list[Sample | HilReset] = []
        mav = self.link.mav
        handled = 0
        for chunk, _source in self.link.read(now_s):
            if handled >= HIL_MESSAGES_PER_POLL:
                self.counters["hil_dropped"] += 1
                continue
            for msg in mav.parse_buffer(chunk) or []:
                handled += 1
                kind = msg.get_type()
                if kind not in ("HIL_SENSOR", "HIL_GPS"):
                    self.counters["hil_other"] += 1
                    continue
                try:
                    samples = decode(msg, self._alt)
                except (ValueError, TypeError, OverflowError):
                    samples = None
                if samples is None:
                    self.counters["hil_rejected"] += 1
                    continue
                self.counters["hil_sensor" if kind == "HIL_SENSOR" else "hil_gps"] += 1
                self.counters["hil_resets"] += sum(isinstance(s, HilReset) for s in samples)
                out.extend(samples)
            if self.link.datagram:
                mav.reset_parser()
        return out

    def close(self) -> None:
        self.link.close()


class HilOut:
    """The simulated sensors out: HIL_SENSOR per IMU sample and per baro sample, HIL_GPS per fix."""

    def __init__(self, url: str, mav_factory: Callable[[Link], Any], counters: dict[str, int],
                 opener: Callable[[str], Transport] = open_transport) -> None:
        self.counters = counters
        for name in ("sent", "dropped", "link_errors", "hil_out_sensor", "hil_out_gps"):
            counters.setdefault(name, 0)
        self.link = Link(url, mav_factory, counters, opener)

    def open(self, now_s: float) -> bool:
        return self.link.ensure_open(now_s)

    def put(self, sample: Sample, now_s: float) -> None:
        """One sample from the simulated devices, in time order."""
        if not self.link.ensure_open(now_s):
            return
        if isinstance(sample, ImuSample):
            msg = encode.hil_sensor(sample)
            self.counters["hil_out_sensor"] += 1
        elif isinstance(sample, BaroSample):
            msg = encode.hil_sensor_baro(sample)
            self.counters["hil_out_sensor"] += 1
        else:
            msg = encode.hil_gps(sample)
            self.counters["hil_out_gps"] += 1
        self.link.send(msg, now_s)

    def close(self) -> None:
        self.link.close()
