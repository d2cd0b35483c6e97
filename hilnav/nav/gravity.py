"""Normal gravity with altitude at the vehicle's latitude and the Earth radii (SPEC §1; the WGS-84
constants are :mod:`hilnav.atmosphere`'s).

Pure math, floats in and out; the vertical channel evaluates :class:`GravityModel` at its own
altitude each IMU step (SPEC §9: "gravity at the INS altitude").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hilnav.atmosphere import A_M, E2, G0_MPS2, GAMMA_E_MPS2, K_SOMIGLIANA, M_RATIO, OMEGA_RADPS, F

#: the free vertical channel's destabilising coefficient c0 = 2 g / R0 ≈ 3.075e-6 1/s² (SPEC §1, eq. 4),
#: with standard gravity as the SPEC does; the filter uses the local value (GravityModel.c0_per_s2)
C0_PER_S2 = 2.0 * G0_MPS2 / A_M


def radii_m(lat_rad: float) -> tuple[float, float]:
    """Meridian and transverse radii of curvature (R_M, R_N)."""
    s2 = math.sin(lat_rad) ** 2
    w = 1.0 - E2 * s2
    return A_M * (1.0 - E2) / w**1.5, A_M / math.sqrt(w)


@dataclass(frozen=True, slots=True)
class GravityModel:
    """g(h) = g0 (1 - k1 h + k2 h²) at a fixed latitude: the same formula as
    :func:`hilnav.atmosphere.normal_gravity_mps2`, with the latitude terms precomputed so that the per-sample cost is
    three multiplications (works on floats and numpy arrays alike)."""

    lat_rad: float
    g0_mps2: float
    k1_per_m: float
    k2_per_m2: float
    # radii_m(lat_rad) and cos(lat_rad), computed once for transport_up_mps2 (every GPS fix)
    rm_m: float
    rn_m: float
    cos_lat: float

    @classmethod
    def at(cls, lat_deg: float) -> GravityModel:
        lat = math.radians(lat_deg)
        s2 = math.sin(lat) ** 2
        g0 = GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2 * s2)
        k1 = (2.0 / A_M) * (1.0 + F + M_RATIO - 2.0 * F * s2)
        return cls(lat, g0, k1, 3.0 / A_M**2, *radii_m(lat), math.cos(lat))

    def g(self, alt_m: Any) -> Any:
        return self.g0_mps2 * (1.0 - self.k1_per_m * alt_m + self.k2_per_m2 * alt_m * alt_m)

    @property
    def c0_per_s2(self) -> float:
        """-dg/dh at h = 0: the local c0 (≈ 2 g / R0)."""
        return self.g0_mps2 * self.k1_per_m

    def transport_up_mps2(self, vn_mps: float, ve_mps: float, alt_m: float) -> float:
        """The Coriolis and centripetal terms of the up acceleration (SPEC §2, sign for up-positive):
        V_U' = a_U - g + V_N²/(R_M+h) + V_E²/(R_N+h) + 2 Ω V_E cos φ."""
        return (
            vn_mps * vn_mps / (self.rm_m + alt_m)
            + ve_mps * ve_mps / (self.rn_m + alt_m)
            + 2.0 * OMEGA_RADPS * ve_mps * self.cos_lat
        )
