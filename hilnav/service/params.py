"""The estimator's tunables as MAVLink parameters (moved unchanged from ``hilnav.daemon.Service._params``).

A value that makes the loop unstable is refused (NavConfig validates Routh–Hurwitz), and PARAM_VALUE
then echoes what is really held.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from hilnav.nav import NavConfig
from hilnav.telemetry.params import Param

MODES = ("constant", "tanh", "sinh", "kalman")


def nav_params(current: Callable[[], NavConfig], reconfigure: Callable[..., None]) -> list[Param]:
    """``current()`` is the estimator's config now; ``reconfigure(**changes)`` applies a change or raises."""

    def getter(name: str) -> Callable[[], float]:
        return lambda: float(getattr(current(), name))

    def setter(name: str) -> Callable[[float], None]:
        def set_(value: float) -> None:
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number")
            reconfigure(**{name: float(value)})

        return set_

    def set_mode(value: float) -> None:
        i = round(value)
        if not 0 <= i < len(MODES) or abs(value - i) > 1e-6:
            raise ValueError("NAV_MODE must be 0 constant, 1 tanh, 2 sinh or 3 kalman")
        reconfigure(mode=MODES[i])

    table = [
        ("NAV_C1", "c1", "GPS-valid gain C1 (1/s)"),
        ("NAV_C2", "c2", "GPS-valid gain C2 (1/s^2, includes c0)"),
        ("NAV_C3", "c3", "GPS-valid gain C3 (1/s^3)"),
        ("NAV_C1KF", "c1_kf", "outage gain C1KF (1/s); 0 = Dmax rule"),
        ("NAV_C2KF", "c2_kf", "outage gain C2KF (1/s^2); 0 = Dmax rule"),
        ("NAV_DMAX", "dmax_m", "maximum expected altitude difference (m) of the Dmax rule"),
        ("NAV_BARO_GATE", "baro_gate_m", "baro innovation gate (m)"),
        ("NAV_GPS_GATE", "gps_gate_sigma", "GPS altitude gate (sigma)"),
    ]
    params = [Param(pid, getter(field_), setter(field_), doc) for pid, field_, doc in table]
    params.append(Param("NAV_MODE", lambda: float(MODES.index(current().mode)), set_mode,
                        "0 constant, 1 tanh, 2 sinh, 3 kalman"))
    return params




__all__ = ["MODES", "nav_params"]
