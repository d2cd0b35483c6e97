"""The noise model's file side: read the ``[nav]`` noise keys of a TOML file (a service config or
``hilnav calibrate`` output) as a :class:`~hilnav.nav.noise.NoiseModel`, and design from such a file."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hilnav.configload import ConfigError, from_mapping, read_toml
from hilnav.nav.config import NavConfig
from hilnav.nav.design import DEFAULT_BARO_RATE_HZ, DEFAULT_BIAS_HORIZON_S, GainDesign, design_gains
from hilnav.nav.noise import NOISE_KEYS, NoiseModel


def noise_from_mapping(data: Mapping[str, Any], source: str = "<noise>") -> NoiseModel:
    """From a ``[nav]``-shaped mapping. Every key is checked as a NavConfig key (so a typo is named);
    keys that are not noise keys (gains, gates...) are allowed and ignored here."""
    nav = from_mapping(NavConfig, data, source, prefix="nav")
    return NoiseModel.from_nav(nav)


def load_noise(path: str | Path) -> NoiseModel:
    """The noise model of a TOML file's ``[nav]`` table (a service config or ``hilnav calibrate`` output).

    Keys absent from the file take NavConfig's defaults; a file with no ``[nav]`` table is refused,
    since it would silently give Table 1's noise instead of the user's.
    """
    data = read_toml(path)
    nav = data.get("nav")
    if not isinstance(nav, Mapping):
        raise ConfigError("nav", str(path), "no [nav] table with the noise keys; write one with 'hilnav calibrate'")
    model = noise_from_mapping(nav, str(path))  # a typo is refused here, by name
    if not any(k in nav for k in NOISE_KEYS):
        raise ConfigError(
            "nav", str(path), "the [nav] table has none of the noise keys " + ", ".join(NOISE_KEYS)
        )
    return model


def design_from_file(path: str | Path, dmax_m: float = 2.0, baro_rate_hz: float = DEFAULT_BARO_RATE_HZ,
                     bias_horizon_s: float = DEFAULT_BIAS_HORIZON_S) -> GainDesign:
    """:func:`~hilnav.nav.design.design_gains` of the noise model in a TOML file's ``[nav]`` table
    (``hilnav calibrate`` output or a service config); a missing file or bad key is a ConfigError naming it."""
    return design_gains(load_noise(path), dmax_m, baro_rate_hz, bias_horizon_s)


__all__ = ["design_from_file", "load_noise", "noise_from_mapping"]
