"""The truth's sensor errors of the Monte Carlo study: the ``[errors]`` table of a scenario.

The error models are the device simulators' own (sim.errmodels, Table 1, SPEC §3); the draws of N runs
(:mod:`hilnav.study.draws`), the stratified design (:mod:`hilnav.study.strata`) and the exact covariance
(:mod:`hilnav.study.exact`) all read this one table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim.errmodels import BaroErrors, GpsErrors, ImuErrors


@dataclass(frozen=True, slots=True)
class SensorErrors:
    """The truth's sensor errors: the [errors] table of a scenario (Table 1 defaults, SPEC §7).

    Only the accelerometer fields of ``imu`` matter in one dimension (the vertical axis); biases are
    random constants per run with the given 1σ, the baro bias is Gauss–Markov (SPEC §3).
    """

    imu: ImuErrors = field(default_factory=ImuErrors)
    baro: BaroErrors = field(default_factory=BaroErrors)
    gps: GpsErrors = field(default_factory=GpsErrors)
    #: initial INS error, drawn per run (SPEC §7 [A]; the SPEC gives no size: one baro σ and 0.1 m/s)
    init_alt_sigma_m: float = 1.0
    init_vz_sigma_mps: float = 0.1

    def __post_init__(self) -> None:
        for name in ("init_alt_sigma_m", "init_vz_sigma_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"errors.{name} must be a finite number >= 0, got {value}")


__all__ = ["SensorErrors"]
