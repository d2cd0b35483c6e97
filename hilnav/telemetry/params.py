"""The MAVLink parameter protocol over a list of named, live values (reference/mavlink.md §1).

A :class:`Param` is a name and two callables: ``get`` reads the value really held, ``set`` applies a
new one or raises ``ValueError("reason")`` to refuse it (e.g. a gain that breaks the Routh-Hurwitz
conditions of SPEC §2). :class:`ParamStore` answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ /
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
        try:
            self._params[index].set(float(value))
        except ValueError as exc:
            return SetOutcome(index, str(exc) or "refused")
        except Exception as exc:  # a bug in a setter is refused and reported, never raised into the loop
            return SetOutcome(index, f"setter failed: {type(exc).__name__}: {exc}")
        return SetOutcome(index)
