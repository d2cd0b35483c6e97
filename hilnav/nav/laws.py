"""The adaptive laws u = C·f(x) of SPEC §5 and their gain multiplier f(x)/x.

``f`` is the identity (constant gains), tanh, or a sinh clamped beyond |x| = xc and continued
linearly with slope cosh(xc) (SPEC §9: sinh overflows near 710 and a steep slope breaks discrete
stability). All functions here work on floats and on numpy arrays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

LAWS = ("constant", "tanh", "sinh")


def _sinh_clamped_scalar(x: float, xc: float) -> float:
    ax = abs(x)
    if ax <= xc:
        return math.sinh(x)
    v = math.sinh(xc) + math.cosh(xc) * (ax - xc)
    return v if x > 0 else -v


def law_value(law: str, x: float, sinh_clamp_x: float = 4.0) -> float:
    """f(x) for a scalar x."""
    if law == "constant":
        return x
    if law == "tanh":
        return math.tanh(x)
    if law == "sinh":
        return _sinh_clamped_scalar(x, sinh_clamp_x)
    raise ValueError(f"unknown law {law!r}; expected one of {', '.join(LAWS)}")


def multiplier_scalar(law: str, x: float, sinh_clamp_x: float) -> float:
    """f(x)/x, continuous at x = 0 (= 1: the laws linearise to the constant loop, SPEC §5)."""
    if law == "constant":
        return 1.0
    ax = abs(x)
    if ax < 1e-6:
        return 1.0
    if law == "tanh":
        return math.tanh(ax) / ax
    if ax <= sinh_clamp_x:
        return math.sinh(ax) / ax
    return (math.sinh(sinh_clamp_x) + math.cosh(sinh_clamp_x) * (ax - sinh_clamp_x)) / ax


def multiplier_array(is_tanh: Any, is_sinh: Any, x: Any, sinh_clamp_x: Any) -> Any:
    """Vectorised f(x)/x for a batch whose elements each use constant, tanh or sinh."""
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
    m = np.where(is_tanh, m_tanh, np.where(is_sinh, m_sinh, 1.0))
    return np.where(small, 1.0, m)
