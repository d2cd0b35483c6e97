"""The MAVLink parameter protocol over a list of named, live values (reference/mavlink.md §1).

A :class:`Param` is a name, two callables and a hard range: ``get`` reads the value really held,
``set`` applies a new one or raises ``ValueError("reason")`` to refuse it (e.g. a gain set that breaks
the continuous or discrete-time stability conditions, checked by NavConfig); a value outside
``[lo, hi]`` is refused before ``set`` is called. :data:`NAV_PARAMS` are the estimator's tunables
with their ranges (docs/service.md lists them). :class:`ParamStore` answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ /
PARAM_SET with indices of PARAM_VALUEs to send; it never raises on what a peer sends.

Wire rules kept here: ids are 1..16 characters (no NUL at exactly 16, which pymavlink handles), the
type is always MAV_PARAM_TYPE_REAL32, and after every PARAM_SET the value really held is echoed —
refused or not — because ground stations resend a PARAM_SET until they see a PARAM_VALUE.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilnav.telemetry.encode import PARAM_TYPE_REAL32

#: MAVLink param_id is char[16]; letters, digits and '_' (upper case by convention) suit every ground station
PARAM_ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,15}$")


@dataclass(frozen=True)
class Param:
    """One parameter: ``name`` (its MAVLink id), ``get`` the held value, ``set`` (raise ValueError to refuse)."""

    name: str
    get: Callable[[], float]
    set: Callable[[float], None]
    doc: str = ""
    lo: float = -math.inf
    hi: float = math.inf

    @property
    def range_text(self) -> str:
        return f"{self.lo:g}..{self.hi:g}"


#: (parameter id, NavConfig field, description, lo, hi). The gain ranges span loop time constants from
#: 0.25 s to 1000 s for a triple pole (C1 = 3/τ, C2 = 3/τ², C3 = 1/τ³; SPEC eq. 5): faster would follow
#: the 20 Hz baro's noise sample by sample, slower never converges within a flight. 0 for the outage
#: gains selects the Dmax rule. Gates: a baro gate below 0.5 m rejects the MS5611's own noise (RMS
#: 0.1-0.3 m at OSR 4096, datasheet p.3), a GPS gate below 2σ rejects a good fix one time in twenty.
NAV_PARAMS: tuple[tuple[str, str, str, float, float], ...] = (
    ("NAV_C1", "c1", "GPS-valid gain C1 (1/s)", 1e-3, 12.0),
    ("NAV_C2", "c2", "GPS-valid gain C2 (1/s^2, includes c0)", 1e-6, 50.0),
    ("NAV_C3", "c3", "GPS-valid gain C3 (1/s^3)", 1e-10, 70.0),
    ("NAV_C1KF", "c1_kf", "outage gain C1KF (1/s); 0 = Dmax rule", 0.0, 12.0),
    ("NAV_C2KF", "c2_kf", "outage gain C2KF (1/s^2); 0 = Dmax rule", 0.0, 50.0),
    ("NAV_DMAX", "dmax_m", "maximum expected altitude difference (m) of the Dmax rule", 0.1, 100.0),
    ("NAV_BARO_GATE", "baro_gate_m", "baro innovation gate (m)", 0.5, 100.0),
    ("NAV_GPS_GATE", "gps_gate_sigma", "GPS altitude gate (sigma)", 2.0, 30.0),
)
NAV_MODES = ("constant", "tanh", "sinh", "kalman")


def nav_params(config: Callable[[], Any], reconfigure: Callable[..., None]) -> list[Param]:
    """The estimator's tunables as parameters: ``config()`` is the NavConfig in force, ``reconfigure(**changes)``
    applies changes (raising ValueError when the new config is refused, e.g. unstable)."""

    def getter(name: str) -> Callable[[], float]:
        return lambda: float(getattr(config(), name))

    def setter(name: str) -> Callable[[float], None]:
        return lambda value: reconfigure(**{name: float(value)})

    def set_mode(value: float) -> None:
        i = round(value)
        if abs(value - i) > 1e-6:
            raise ValueError("NAV_MODE must be 0 constant, 1 tanh, 2 sinh or 3 kalman")
        reconfigure(mode=NAV_MODES[i])

    params = [Param(pid, getter(f), setter(f), f"{doc}; range {lo:g}..{hi:g}", lo, hi)
              for pid, f, doc, lo, hi in NAV_PARAMS]
    params.append(Param("NAV_MODE", lambda: float(NAV_MODES.index(config().mode)), set_mode,
                        "0 constant, 1 tanh, 2 sinh, 3 kalman", 0.0, 3.0))
    return params


@dataclass(frozen=True)
class SetOutcome:
    """What a PARAM_SET did. ``index`` None: no such parameter (nothing to echo). ``refused``: why not."""

    index: int | None
    refused: str = ""


class ParamStore:
    """Parameter protocol state: the ordered list (index = position) and the id lookup."""

    def __init__(self, params: Iterable[Param]) -> None:
        self._params: list[Param] = list(params)
        self._index: dict[str, int] = {}
        for i, p in enumerate(self._params):
            if not PARAM_ID_RE.match(p.name):
                raise ValueError(
                    f"parameter id {p.name!r} is not 1..16 letters, digits or '_' starting with a letter"
                )
            if p.name in self._index:
                raise ValueError(f"parameter id {p.name!r} is declared twice")
            self._index[p.name] = i

    @property
    def count(self) -> int:
        return len(self._params)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def param(self, index: int) -> Param:
        return self._params[index]

    def value(self, index: int) -> float:
        """The held value as a float32 goes out on the wire; a getter that fails gives NaN."""
        try:
            v = float(self._params[index].get())
        except Exception:  # a failing getter must not take the protocol down; NaN shows it
            return math.nan
        return float(np.float32(v)) if math.isfinite(v) and abs(v) <= float(np.finfo(np.float32).max) else v

    def lookup(self, param_id: str) -> int | None:
        return self._index.get(param_id)

    def request_read(self, param_id: str, param_index: int) -> int | None:
        """PARAM_REQUEST_READ: by index when ``param_index >= 0``, by id when -1. None = no such parameter."""
        if param_index >= 0:
            return param_index if param_index < len(self._params) else None
        if param_index == -1:
            return self.lookup(param_id)
        return None

    def set(self, param_id: str, value: float, param_type: int) -> SetOutcome:
        """PARAM_SET: apply ``value`` unless it is not REAL32, not finite or the parameter refuses it."""
        index = self.lookup(param_id)
        if index is None:
            return SetOutcome(None, f"no parameter {param_id!r}")
        if param_type != PARAM_TYPE_REAL32:
            return SetOutcome(index, f"param_type {param_type}: only MAV_PARAM_TYPE_REAL32 (9) is used")
        if not isinstance(value, float | int) or not math.isfinite(value):
            return SetOutcome(index, f"value {value!r} is not a finite number")
        p = self._params[index]
        if not p.lo <= value <= p.hi:
            return SetOutcome(index, f"{param_id} = {value!r} is outside its range {p.range_text}")
        try:
            self._params[index].set(float(value))
        except ValueError as exc:
            return SetOutcome(index, str(exc) or "refused")
        except Exception as exc:  # a bug in a setter is refused and reported, never raised into the loop
            return SetOutcome(index, f"setter failed: {type(exc).__name__}: {exc}")
        return SetOutcome(index)
