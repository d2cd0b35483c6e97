"""The adaptive laws u = C·f(x) of SPEC §5 and their gain multiplier f(x)/x.

``f`` is the identity (constant gains), tanh, or a sinh clamped beyond |x| = xc and continued
linearly with slope cosh(xc) (SPEC §9: sinh overflows near 710 and a steep slope breaks discrete
stability). All functions here work on floats and on numpy arrays.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any

import numpy as np


class Law(IntEnum):
    """The adaptive law f of the loop's outage gains (SPEC §5). An IntEnum so that a batch holds its
    filters' laws as one integer array (``law == Law.TANH`` elementwise)."""

    CONSTANT = 0
    TANH = 1
    SINH = 2

    @classmethod
    def parse(cls, name: str) -> Law:
        """The law named ``name`` (NavConfig.law: "constant", "tanh" or "sinh")."""
        try:
            return cls[name.upper()]
        except KeyError:
            raise ValueError(f"unknown law {name!r}; expected one of {', '.join(LAWS)}") from None


LAWS = tuple(law.name.lower() for law in Law)
# the members as module globals: an Enum member's attribute lookup (Law.TANH) costs 65 ns on CPython 3.11,
# a global's half of that, and multiplier_scalar runs 16 times per baro sample in an outage (_law_moments)
_CONSTANT, _TANH, _SINH = Law.CONSTANT, Law.TANH, Law.SINH


def _sinh_clamped_scalar(x: float, xc: float) -> float:
    ax = abs(x)
    if ax <= xc:
        return math.sinh(x)
    v = math.sinh(xc) + math.cosh(xc) * (ax - xc)
    return v if x > 0 else -v


def law_value(law: Law, x: float, sinh_clamp_x: float = 4.0) -> float:
    """f(x) for a scalar x."""
    if law is _CONSTANT:
        return x
    if law is _TANH:
        return math.tanh(x)
    return _sinh_clamped_scalar(x, sinh_clamp_x)


def multiplier_scalar(law: Law, x: float, sinh_clamp_x: float) -> float:
    """f(x)/x, continuous at x = 0 (= 1: the laws linearise to the constant loop, SPEC §5)."""
    if law is _CONSTANT:
        return 1.0
    ax = abs(x)
    if ax < 1e-6:
        return 1.0
    if law is _TANH:
        return math.tanh(ax) / ax
    if ax <= sinh_clamp_x:
        return math.sinh(ax) / ax
    return (math.sinh(sinh_clamp_x) + math.cosh(sinh_clamp_x) * (ax - sinh_clamp_x)) / ax


def multiplier_array(law: Any, x: Any, sinh_clamp_x: Any) -> Any:
    """Vectorised f(x)/x for a batch whose elements each use their own law (``law``: an integer array of
    :class:`Law` values, broadcast against x)."""
    ax = np.abs(x)
    small = ax < 1e-6
    safe = np.where(small, 1.0, ax)
    m_tanh = np.tanh(safe) / safe
    xc = sinh_clamp_x
    inside = safe <= xc
    m_sinh = np.where(
        inside,
        np.sinh(np.minimum(safe, xc)) / safe,
        (np.sinh(xc) + np.cosh(xc) * (safe - xc)) / safe,
    )
    m = np.where(law == _TANH, m_tanh, np.where(law == _SINH, m_sinh, 1.0))
    return np.where(small, 1.0, m)
