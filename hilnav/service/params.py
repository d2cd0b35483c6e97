"""The estimator's tunables as MAVLink parameters: :func:`hilnav.telemetry.params.nav_params`, the one
table (each NAV_* parameter with its hard range, docs/service.md). A value outside the range is refused
before the estimator sees it; one that makes the loop unstable is refused by NavConfig; PARAM_VALUE then
echoes what is really held."""

from __future__ import annotations

from hilnav.service.fusion import EstimatorSlot
from hilnav.telemetry.params import NAV_MODES as MODES
from hilnav.telemetry.params import Param, nav_params


def fusion_params(slot: EstimatorSlot) -> list[Param]:
    """The table for the fusion step's estimator (whichever one runs: a new one after a fault too);
    a PARAM_SET goes through ``slot.reconfigure``."""
    return nav_params(lambda: slot.estimator.cfg, slot.reconfigure)


__all__ = ["MODES", "fusion_params", "nav_params"]
