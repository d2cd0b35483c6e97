"""Sensor error models of the one-dimensional study (paper Table 1, SPEC §3 and §7), drawn for N runs.

Common random numbers: every run has its own independent streams (one per error source, spawned from
the scenario seed), and the study gives the same draws of a run to every compared row. Run ``i``'s
draws depend only on (seed, i), never on the number of runs or on how the time axis is cut into
blocks, so a 4-run test sees exactly the first four runs of a 100-run study.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class SensorErrors:
    """The truth's sensor errors (paper Table 1; SPEC §3 and §7 [A]). Biases are 1σ of a random constant."""

    accel_noise_mps2: float = 0.05
    accel_bias_mps2: float = 1e-4
    gps_alt_noise_m: float = 0.05
    gps_alt_bias_m: float = 1e-4
    gps_vel_noise_mps: float = 1e-3
    gps_vel_bias_mps: float = 1e-5
    baro_noise_m: float = 1.0
    #: Gauss–Markov bias: stationary 1σ (Table 1 "bias") and correlation time (SPEC §3 [A]: 300 s)
    baro_bias_sigma_m: float = 0.05
    baro_bias_tau_s: float = 300.0
    #: scale factor S of dh_B = B + S·h_T + v_B, a random constant; SPEC §3 [A]: none by default
    baro_scale_sigma: float = 0.0
    #: initial INS error, drawn per run (SPEC §7 [A]; the SPEC gives no size: one baro σ and 0.1 m/s)
    init_alt_sigma_m: float = 1.0
    init_vz_sigma_mps: float = 0.1

    def __post_init__(self) -> None:
        for name in self.__slots__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"errors.{name} must be a finite number >= 0, got {value}")
        if not self.baro_bias_tau_s > 0:
            raise ValueError(f"errors.baro_bias_tau_s must be > 0 s, got {self.baro_bias_tau_s}")


# the independent streams of one run, in spawn order (appending keeps old draws; reordering changes them)
_STREAMS = ("constants", "accel_noise", "baro_gm", "baro_noise", "gps_alt_noise", "gps_vel_noise")


class RunDraws:
    """The random errors of N runs, produced block by block along time.

    Arrays are shaped (N, n) for n consecutive samples of each run. The per-run constants are drawn at
    construction: ``accel_bias_mps2``, ``gps_alt_bias_m``, ``gps_vel_bias_mps``, ``baro_scale``,
    ``init_alt_err_m``, ``init_vz_err_mps`` (each (N,)), and the baro Gauss–Markov bias starts in its
    stationary distribution, B[0] ~ N(0, σB²) (SPEC §3).
    """

    def __init__(self, errors: SensorErrors, seed: int, runs: int, baro_dt_s: float) -> None:
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        if not baro_dt_s > 0:
            raise ValueError(f"baro_dt_s must be > 0, got {baro_dt_s}")
        self.errors = errors
        self.runs = runs
        children = np.random.SeedSequence(seed).spawn(runs)
        self._rngs: dict[str, list[np.random.Generator]] = {name: [] for name in _STREAMS}
        for child in children:
            for name, ss in zip(_STREAMS, child.spawn(len(_STREAMS))):
                self._rngs[name].append(np.random.Generator(np.random.PCG64(ss)))
        const = np.array([g.standard_normal(7) for g in self._rngs["constants"]]).reshape(runs, 7)
        e = errors
        self.accel_bias_mps2 = e.accel_bias_mps2 * const[:, 0]
        self.gps_alt_bias_m = e.gps_alt_bias_m * const[:, 1]
        self.gps_vel_bias_mps = e.gps_vel_bias_mps * const[:, 2]
        self.baro_scale = e.baro_scale_sigma * const[:, 3]
        self.init_alt_err_m = e.init_alt_sigma_m * const[:, 4]
        self.init_vz_err_mps = e.init_vz_sigma_mps * const[:, 5]
        # SPEC §3: B[k+1] = p B[k] + σB sqrt(1 - p²) n[k], p = exp(-T/τ)
        self._gm_p = math.exp(-baro_dt_s / e.baro_bias_tau_s)
        self._gm_q = e.baro_bias_sigma_m * math.sqrt(1.0 - self._gm_p**2)
        self._baro_bias_m = e.baro_bias_sigma_m * const[:, 6]

    def _normal(self, stream: str, n: int) -> np.ndarray:
        return np.stack([g.standard_normal(n) for g in self._rngs[stream]])

    def accel_error(self, n: int) -> np.ndarray:
        """Accelerometer error of the next n IMU samples: bias + white noise per sample, (N, n) m/s²."""
        return self.accel_bias_mps2[:, None] + self.errors.accel_noise_mps2 * self._normal("accel_noise", n)

    def baro_error(self, alt_true_m: np.ndarray) -> np.ndarray:
        """dh_B = B + S·h_T + v_B (SPEC eq. 1) of the next baro samples at true altitudes (n,), (N, n) m."""
        h = np.asarray(alt_true_m, dtype=float)
        n = h.shape[0]
        drive = self._normal("baro_gm", n)
        bias = np.empty((self.runs, n))
        b = self._baro_bias_m
        for k in range(n):
            bias[:, k] = b
            b = self._gm_p * b + self._gm_q * drive[:, k]
        self._baro_bias_m = b
        white = self.errors.baro_noise_m * self._normal("baro_noise", n)
        return bias + self.baro_scale[:, None] * h[None, :] + white

    def gps_alt_error(self, n: int) -> np.ndarray:
        """GPS altitude error of the next n fixes: bias + white noise, (N, n) m."""
        return self.gps_alt_bias_m[:, None] + self.errors.gps_alt_noise_m * self._normal("gps_alt_noise", n)

    def gps_vel_error(self, n: int) -> np.ndarray:
        """GPS vertical-velocity error (up) of the next n fixes: bias + white noise, (N, n) m/s."""
        return self.gps_vel_bias_mps[:, None] + self.errors.gps_vel_noise_mps * self._normal("gps_vel_noise", n)
