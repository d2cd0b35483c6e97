"""The noise model of the vertical channel: exactly the noise keys of the ``[nav]`` table (NavConfig).

``hilnav calibrate`` writes it (hilnav.calib.identify), :func:`hilnav.nav.design.design_gains` designs
the loop's gains from it, :func:`hilnav.calib.model.load_noise` reads it from a file. The defaults are
NavConfig's (Table 1 of the paper, SPEC §7), taken from NavConfig itself so that the two can never
disagree. Pure: no file, no TOML (the loader is in hilnav.calib.model).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from hilnav.nav.config import NavConfig

_NAV = NavConfig()

#: the NavConfig fields that describe the sensors (not the filter); NoiseModel has exactly these
NOISE_KEYS: tuple[str, ...] = (
    "accel_noise_mps2",
    "accel_rate_hz",
    "accel_bias_sigma_mps2",
    "accel_bias_rw_mps2_sqrt_s",
    "baro_noise_m",
    "baro_bias_sigma_m",
    "baro_bias_tau_s",
    "gps_alt_noise_m",
    "gps_vel_noise_mps",
)


@dataclass(frozen=True, slots=True)
class NoiseModel:
    """Stochastic models of the three sensors (SPEC §3, §6, §7), in the units of NavConfig.

    accel_noise_mps2           white accelerometer noise, 1σ per sample at ``accel_rate_hz``
                               (velocity random walk N = accel_noise_mps2 / sqrt(accel_rate_hz))
    accel_bias_sigma_mps2      1σ of the vertical accelerometer bias (random constant / in-run wander)
    accel_bias_rw_mps2_sqrt_s  random walk of that bias (Allan "rate random walk" K, PSD sqrt)
    baro_noise_m               white baro altitude noise, 1σ per sample
    baro_bias_sigma_m, baro_bias_tau_s   the baro's first-order Gauss–Markov bias (SPEC §3, eq. 1)
    gps_alt_noise_m, gps_vel_noise_mps   white GPS altitude and vertical-velocity noise, 1σ per fix
    """

    accel_noise_mps2: float = _NAV.accel_noise_mps2
    accel_rate_hz: float = _NAV.accel_rate_hz
    accel_bias_sigma_mps2: float = _NAV.accel_bias_sigma_mps2
    accel_bias_rw_mps2_sqrt_s: float = _NAV.accel_bias_rw_mps2_sqrt_s
    baro_noise_m: float = _NAV.baro_noise_m
    baro_bias_sigma_m: float = _NAV.baro_bias_sigma_m
    baro_bias_tau_s: float = _NAV.baro_bias_tau_s
    gps_alt_noise_m: float = _NAV.gps_alt_noise_m
    gps_vel_noise_mps: float = _NAV.gps_vel_noise_mps

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"noise model: {f.name} must be a finite number >= 0, got {value!r}")
        for name in ("accel_rate_hz", "baro_noise_m", "baro_bias_tau_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"noise model: {name} must be > 0, got {getattr(self, name)!r}")

    @property
    def accel_vrw_mps_sqrt_s(self) -> float:
        """Velocity random walk (white-noise PSD sqrt, m/s/√s) of the per-sample sigma."""
        return self.accel_noise_mps2 / math.sqrt(self.accel_rate_hz)

    @classmethod
    def from_nav(cls, cfg: NavConfig) -> NoiseModel:
        return cls(**{k: getattr(cfg, k) for k in NOISE_KEYS})

    def apply_to(self, cfg: NavConfig) -> NavConfig:
        """``cfg`` with its noise keys replaced by this model's (validated like a new config)."""
        return cfg.with_(**self.nav_table())

    def nav_table(self) -> dict[str, float]:
        """The ``[nav]`` keys of this model, ready for :func:`hilnav.configload.dumps_toml`."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


__all__ = ["NOISE_KEYS", "NoiseModel"]
