"""The estimator's tunables as MAVLink parameters: :func:`hilnav.telemetry.params.nav_params`, the one
table (each NAV_* parameter with its hard range, docs/service.md). A value outside the range is refused
before the estimator sees it; one that makes the loop unstable is refused by NavConfig; PARAM_VALUE then
echoes what is really held."""

from __future__ import annotations

from hilnav.telemetry.params import NAV_MODES as MODES
from hilnav.telemetry.params import nav_params

__all__ = ["MODES", "nav_params"]
