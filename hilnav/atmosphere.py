"""The physical constants every layer shares: standard gravity, the WGS-84 ellipsoid, the ISA troposphere.

One module, at the bottom beside :mod:`hilnav.samples` (it imports nothing of hilnav's), so that the
baro driver, the simulators, the estimator and the tools all read the same numbers:

* standard gravity g0 (the ISA's, and the 1 g of an accelerometer's full scale, MPU-6050 RM 4.17);
* WGS-84 (SPEC §1): the ellipsoid, the Earth's rotation and Somigliana's normal gravity;
* the ISA troposphere (drivers.md §2, ICAO Doc 7488): p = P0 (1 - L h / T0)^(g0 M / (R L)), its inverse
  (the pressure altitude the baro driver reports) and the temperature T0 - L h.

A float stays a float in the ISA functions (the baro model asks for one value per conversion, and numpy
costs microseconds per scalar call); arrays are computed by numpy with the same expression.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: standard gravity (ISA; 1 g of the accelerometers' ranges)
G0_MPS2 = 9.80665

# WGS-84 (SPEC §1)
A_M = 6378137.0  # semi-major axis
F = 1.0 / 298.257223563  # flattening
E2 = 0.00669437999014  # first eccentricity squared
OMEGA_RADPS = 7.292115e-5  # Earth rotation rate
M_RATIO = 0.00344978650684  # m = omega^2 a^2 b / GM
GAMMA_E_MPS2 = 9.7803253359  # normal gravity at the equator
K_SOMIGLIANA = 0.00193185265241

# ISA troposphere (drivers.md §2)
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_PER_M = 0.0065
ISA_M_KG_PER_MOL = 0.0289644
ISA_R_J_PER_MOL_K = 8.31432
ISA_EXPONENT = ISA_R_J_PER_MOL_K * ISA_LAPSE_K_PER_M / (G0_MPS2 * ISA_M_KG_PER_MOL)  # 0.190263
ISA_SCALE_M = ISA_T0_K / ISA_LAPSE_K_PER_M  # 44330.77 m


def normal_gravity_mps2(lat_rad: float, alt_m: float = 0.0) -> float:
    """WGS-84 normal gravity (Somigliana) reduced to ellipsoidal height ``alt_m`` (second-order terms)."""
    s2 = math.sin(lat_rad) ** 2
    g0 = GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - (2.0 / A_M) * (1.0 + F + M_RATIO - 2.0 * F * s2) * alt_m + 3.0 * alt_m * alt_m / A_M**2)


def pressure_altitude_m(pressure_pa: float) -> float:
    """Geopotential pressure altitude of ``pressure_pa`` in the ISA troposphere (datum 101325 Pa)."""
    if not pressure_pa > 0.0:
        raise ValueError(f"pressure_altitude_m: pressure must be positive, got {pressure_pa!r} Pa")
    return ISA_SCALE_M * (1.0 - (pressure_pa / ISA_P0_PA) ** ISA_EXPONENT)


@overload
def isa_pressure_pa(alt_m: float) -> float: ...
@overload
def isa_pressure_pa(alt_m: ArrayLike) -> FloatArray: ...
def isa_pressure_pa(alt_m: ArrayLike) -> FloatArray | float:
    """Static pressure of the ISA troposphere at pressure altitude ``alt_m``."""
    h = alt_m if type(alt_m) is float else np.asarray(alt_m, dtype=float)
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_PER_M * h / ISA_T0_K) ** (1.0 / ISA_EXPONENT)


def isa_altitude_m(pressure_pa: ArrayLike) -> FloatArray:
    """Pressure altitude of an array of pressures: h = (T0/L) (1 - (P/P0)^(R L / (g0 M)))."""
    p = np.asarray(pressure_pa, dtype=float)
    return (ISA_T0_K / ISA_LAPSE_K_PER_M) * (1.0 - (p / ISA_P0_PA) ** ISA_EXPONENT)


@overload
def isa_temperature_c(alt_m: float) -> float: ...
@overload
def isa_temperature_c(alt_m: ArrayLike) -> FloatArray: ...
def isa_temperature_c(alt_m: ArrayLike) -> FloatArray | float:
    """ISA air temperature at ``alt_m``."""
    h = alt_m if type(alt_m) is float else np.asarray(alt_m, dtype=float)
    return ISA_T0_K - ISA_LAPSE_K_PER_M * h - 273.15


__all__ = [
    "A_M",
    "E2",
    "G0_MPS2",
    "GAMMA_E_MPS2",
    "ISA_EXPONENT",
    "ISA_LAPSE_K_PER_M",
    "ISA_M_KG_PER_MOL",
    "ISA_P0_PA",
    "ISA_R_J_PER_MOL_K",
    "ISA_SCALE_M",
    "ISA_T0_K",
    "K_SOMIGLIANA",
    "M_RATIO",
    "OMEGA_RADPS",
    "F",
    "isa_altitude_m",
    "isa_pressure_pa",
    "isa_temperature_c",
    "normal_gravity_mps2",
    "pressure_altitude_m",
]
