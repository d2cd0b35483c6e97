"""The data that flows through hilnav: sensor samples in, navigation solutions out.

Every field carries its unit in its name. ``t_s`` is the *sample* time in seconds on a monotonic
clock (the sensor's own clock where it has one, e.g. the MPU-6050 FIFO cadence; the receive time
otherwise); it is never the time a sample was published or processed. The estimator takes time only
from these fields, so replay and simulation run faster than real time with the same code.

Frames: the body frame is FRD (x forward, y right, z down); the navigation frame is NED. An
accelerometer measures specific force, so a level vehicle at rest reads ``az_mps2 = -g``.
Unknown values are ``nan`` rather than ``None`` so that every field is a plain float.

This module imports nothing of hilnav's own (ARCHITECTURE.md, dependency direction).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

NAN = math.nan


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One accelerometer + gyro sample, body frame FRD."""

    t_s: float
    ax_mps2: float
    ay_mps2: float
    az_mps2: float
    gx_radps: float
    gy_radps: float
    gz_radps: float
    temp_c: float = NAN
    device_id: str = "imu0"


@dataclass(frozen=True, slots=True)
class BaroSample:
    """One compensated barometer reading.

    ``alt_m`` is the pressure altitude of ``pressure_pa`` in the ISA troposphere (datum 101325 Pa),
    before any alignment to GPS: the estimator learns that datum.
    """

    t_s: float
    pressure_pa: float
    temp_c: float
    alt_m: float
    device_id: str = "baro0"


# GpsFix.fix_type values, as in MAVLink GPS_FIX_TYPE
FIX_NONE = 0
FIX_2D = 2
FIX_3D = 3


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One receiver epoch. Vertical velocity only where the receiver gives it (UBX NAV-PVT velD)."""

    t_s: float
    fix_type: int
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_msl_m: float = NAN
    vn_mps: float = NAN
    ve_mps: float = NAN
    vz_down_mps: float = NAN
    num_sv: int = 0
    hdop: float = NAN
    vdop: float = NAN
    alt_std_m: float = NAN
    vz_std_mps: float = NAN
    device_id: str = "gps0"

    @property
    def valid(self) -> bool:
        """A 3-D fix with a finite altitude: the only kind the vertical channel can use."""
        return self.fix_type >= FIX_3D and math.isfinite(self.alt_msl_m)


# NavSolution.phase values
PHASE_ALIGN = "align"
PHASE_NAV = "nav"


@dataclass(frozen=True, slots=True)
class NavSolution:
    """The fused vertical solution at the time of an IMU sample (SPEC eq. 16)."""

    t_s: float
    alt_m: float
    vz_down_mps: float
    alt_std_m: float
    vz_std_mps: float
    mode: str
    phase: str
    gps_valid: bool
    accel_bias_mps2: float = 0.0
    baro_bias_m: float = 0.0
    baro_alt_m: float = NAN
    lat_deg: float = NAN
    lon_deg: float = NAN
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    # normalized innovation (|nu| / sqrt(S)) of the last vertical-position update; >1 is outside 1 sigma
    alt_innov_ratio: float = 0.0
    # loop gains in force at this instant (C1 1/s, C2 1/s^2, C3 1/s^3), effective after the adaptive law
    c1: float = 0.0
    c2: float = 0.0
    c3: float = 0.0
    # the estimator's own health (docs/estimator.md, "Faults"): input samples it refused (non-finite, out of
    # physical range, time going backwards, duplicates) and internal numerical faults it repaired (a
    # non-finite state, a covariance that was not positive definite, a non-positive innovation variance),
    # both counted since start-up; ``degraded`` while a repair or a re-initialisation is recent
    inputs_rejected: int = 0
    repairs: int = 0
    degraded: bool = False


def builder(cls: type) -> Callable[..., Any]:
    """A constructor of ``cls`` (one of the frozen ``slots=True`` dataclasses above) that takes every
    field, positionally or by name, and runs about three times quicker than ``cls(...)``: for the
    hot paths that build one object per record (the recording reader) or per output (the estimator).

    A frozen dataclass's ``__init__`` stores each field through ``object.__setattr__`` (its own
    ``__setattr__`` raises), ~0.1 µs a field. The builder is a plain class with the same slots, so its
    ``__init__`` stores them directly, then moves the instance to ``cls``: CPython allows assigning
    ``__class__`` between classes of the same layout (same base, same ``__slots__``, no ``__dict__``).
    The result is an ordinary, immutable ``cls`` instance (``type(x) is cls``, equal, hashable, pickled
    as any other). There are no defaults and no ``__post_init__``: every field must be given.

    Kept on this measurement (x86-64 VM, CPython 3.11, 2 shared cores; no board measured), per object::

        S="from hilnav.samples import NavSolution, builder; import dataclasses;
           b = builder(NavSolution); a = dataclasses.astuple(NavSolution(*range(22)))"
        python -m timeit -s "$S" "NavSolution(*a)"   # 1.78-1.99 µs (22 fields)
        python -m timeit -s "$S" "b(*a)"             # 0.23-0.28 µs
        # ImuSample (9 fields), the same way: 0.77-1.36 µs plain, 0.15 µs built

    and end to end, ``hilnav bench --what nav --jobs 1`` "NavSolution every sample", µs per IMU sample,
    two runs each with ``hilnav.nav.estimator._new_solution`` set to the class itself: 6.1-15.3 plain,
    4.8-7.6 built (the 50 Hz output rate of the service: 2.7-7.3 plain, 2.3-3.3 built).
    """
    names = tuple(f.name for f in fields(cls))
    slots = getattr(cls, "__slots__", None)
    if tuple(slots or ()) != names or "__post_init__" in vars(cls) or cls.__dictoffset__:
        raise TypeError(f"{cls.__name__}: a builder needs a slots dataclass without __post_init__")
    args = ", ".join(names)
    body = "".join(f"    self.{n} = {n}\n" for n in names)
    namespace: dict[str, Any] = {"_cls": cls}
    # generated source, as dataclasses generate __init__: one plain store per field, no loop
    exec(f"def __init__(self, {args}):\n{body}    self.__class__ = _cls\n", namespace)
    return type(f"_{cls.__name__}Builder", (), {"__slots__": slots, "__init__": namespace["__init__"]})


#: one builder per sample type, made once for every path that builds them by the thousand (the log
#: importers, the recording reader, the estimator's solutions)
BUILDERS: dict[type, Callable[..., Any]] = {cls: builder(cls) for cls in (ImuSample, BaroSample, GpsFix, NavSolution)}
