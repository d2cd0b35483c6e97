"""The random sensor errors of N Monte Carlo runs, from the simulators' error models (sim.errmodels).

The error models themselves (Table 1, SPEC §3) are the ones the device simulators use; this module
only gives each run its own models and generators, so that:

* every run has independent streams (one per sensor), spawned from the scenario seed: run ``i``'s
  draws depend only on (seed, i), never on the number of runs, so a 4-run test sees exactly the first
  four runs of a 100-run study;
* the study hands the same draws of a run to every compared row (common random numbers, SPEC §7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.errmodels import AxisErrorModel, BaroErrorModel, BaroErrors, GpsErrorModel, GpsErrors, ImuErrors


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


# the independent streams of one run, in spawn order (appending keeps old draws; reordering changes them)
_STREAMS = ("initial", "accel", "baro", "gps")


class RunDraws:
    """Sensor measurements of N runs, block by block along time; arrays are (N, n) for n samples.

    ``init_alt_err_m`` and ``init_vz_err_mps`` (N,) are the initial INS errors.
    """

    def __init__(self, errors: SensorErrors, seed: int, runs: int) -> None:
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        self.errors = errors
        self.runs = runs
        imu = errors.imu
        self._accel: list[AxisErrorModel] = []
        self._baro: list[BaroErrorModel] = []
        self._gps: list[GpsErrorModel] = []
        init = np.empty((runs, 2))
        for i, child in enumerate(np.random.SeedSequence(seed).spawn(runs)):
            rng = dict(zip(_STREAMS, (np.random.Generator(np.random.PCG64(s))
                                      for s in child.spawn(len(_STREAMS)))))
            init[i] = rng["initial"].standard_normal(2)
            # the vertical accelerometer axis of the IMU model
            self._accel.append(AxisErrorModel(
                rng["accel"], noise_std=imu.accel_noise_mps2, bias_std=imu.accel_bias_mps2,
                bias_walk_per_rts=imu.accel_bias_walk_mps2_per_rts, scale_std=imu.accel_scale_std))
            self._baro.append(BaroErrorModel(errors.baro, rng["baro"]))
            self._gps.append(GpsErrorModel(errors.gps, rng["gps"]))
        self.init_alt_err_m = errors.init_alt_sigma_m * init[:, 0]
        self.init_vz_err_mps = errors.init_vz_sigma_mps * init[:, 1]

    @property
    def accel_bias_mps2(self) -> np.ndarray:
        """The accelerometer bias of each run now (N,)."""
        return np.array([float(m.bias) for m in self._accel])

    def accel(self, f_up_true_mps2: np.ndarray, dt_s: float) -> np.ndarray:
        """Measured upward specific force of the next samples, from the truth's (n,), (N, n) m/s²."""
        return np.stack([m.apply(f_up_true_mps2, dt_s) for m in self._accel])

    def baro(self, alt_true_m: np.ndarray, dt_s: float) -> np.ndarray:
        """Baro altitude h_T + B + S·h_T + v (SPEC eq. 1) of the next samples, (N, n) m."""
        return np.stack([m.apply(alt_true_m, dt_s) for m in self._baro])

    def gps(self, alt_true_m: np.ndarray, vz_up_true_mps: np.ndarray,
            dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """GPS altitude (m) and vertical velocity up (m/s) of the next fixes, each (N, n).

        Both are drawn for every epoch, outages included, so that the draws of a run do not depend on
        the outage windows (the outage sweep stays paired across lengths).
        """
        alt = np.stack([m.alt.apply(alt_true_m, dt_s) for m in self._gps])
        vz = np.stack([m.vz.apply(vz_up_true_mps, dt_s) for m in self._gps])
        return alt, vz
