"""Error statistics as the paper reports them (Table 2 / Table 3): max, min and rms.

One helper for the Monte Carlo study, replay and calibration, so the three report the same thing; and
:func:`clean_json`, which their JSON reports go through.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def error_stats(err: Any) -> dict[str, float]:
    """max, min and rms of an error sample (any shape; non-finite values are ignored).

    ``rms`` is sqrt(mean(err**2)) over all finite entries. An empty sample gives NaN for all three.
    """
    e = np.asarray(err, dtype=float).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        nan = float("nan")
        return {"max": nan, "min": nan, "rms": nan}
    return {"max": float(e.max()), "min": float(e.min()), "rms": float(np.sqrt(np.mean(e * e)))}


def clean_json(obj: Any) -> Any:
    """JSON has no NaN: missing statistics become null."""
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return clean_json(obj.item())
    return obj
