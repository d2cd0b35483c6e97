"""Named presets of the ``[nav]`` settings: ``--preset NAME`` of the service, replay and evaluate.

A preset is a set of ``[nav]`` keys laid over the config (the file's, or the defaults): the keys it
names win, every other key stays the config's. The shipped defaults of :class:`~hilnav.nav.NavConfig`
are a real board of this hardware class (measured on the flight corpus); ``paper`` is the paper's
*simulation* (Table 1 and the simulation gain set, SPEC §4, §7), which no real vehicle has: use it to
compare with the paper, not to fly.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hilnav.nav.config import NavConfig


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    nav: Mapping[str, Any]

    def apply(self, cfg: NavConfig | None = None) -> NavConfig:
        """``cfg`` (default: NavConfig()) with this preset's keys."""
        return (cfg or NavConfig()).with_(**dict(self.nav))


#: the paper's simulation (SPEC §4 gain set, §7 / Table 1 noise, §3 [A] baro bias τ)
PAPER = Preset(
    "paper",
    "the paper's simulation: Table 1 noise (accel 0.05 m/s², baro 1 m, GPS 5 cm) and its gain set "
    "C = (0.03, 3.124e-4, 1.2e-6), sinh mode",
    {
        "mode": "sinh",
        "gain_source": "manual",
        "c1": 0.03,
        "c2": 3.124e-4,
        "c3": 1.2e-6,
        "c1_kf": 0.0,
        "c2_kf": 0.0,
        "dmax_m": 2.0,
        "b_per_m": 1.0,
        "accel_noise_mps2": 0.05,
        "accel_rate_hz": 100.0,
        "accel_bias_sigma_mps2": 1e-3,
        "accel_bias_rw_mps2_sqrt_s": 1e-5,
        "baro_noise_m": 1.0,
        "baro_bias_sigma_m": 0.05,
        "baro_bias_tau_s": 300.0,
        "baro_rate_hz": 10.0,
        "gps_alt_noise_m": 0.05,
        "gps_vel_noise_mps": 1e-3,
        "gps_vel_noise_floor_mps": 0.05,
        "baro_offset_tau_s": 0.0,
        # the simulation's model is exact: no consider terms in its 1σ
        "outage_alt_wander_m": 0.0,
        "outage_vrw_mps_sqrt_s": 0.0,
        "sinh_clamp_x": 4.0,
        "tilt_gate_mps2": 0.5,
        "tilt_turn_gate_radps": 0.05,
    },
)

#: the paper's experiment (SPEC §8, Table 3 gains; issue 14): the gains only, the noise keys stay the
#: config's (the paper measured its own board's by Allan variance and does not give them). sinh: the Dmax
#: rule at 1.25 m gives sinh's C1KF ≈ 0.031 (the paper's 0.035); under tanh these outage gains floored at
#: adaptive_min_ratio are unstable. ``hilnav replay --preset paper-experiment`` also runs the experiment's
#: protocol (two outages of 11 s and 25 s, 10 s apart, after the initialisation: hilnav.study.experiment).
PAPER_EXPERIMENT = Preset(
    "paper-experiment",
    "the paper's experiment (Table 3): C = (0.04, 0.8e-3, 1.25e-6), outage set C1KF = 0.035, C2KF = 3.2e-4, "
    "Dmax 1.25 m, sinh mode; with replay also its protocol (outages of 11 s and 25 s, 10 s apart)",
    {
        "mode": "sinh",
        "gain_source": "manual",
        "c1": 0.04,
        "c2": 0.8e-3,  # the paper prints 0.8: a lost exponent (SPEC §4 errata)
        "c3": 1.25e-6,
        "c1_kf": 0.035,
        "c2_kf": 3.2e-4,
        "dmax_m": 1.25,
        "b_per_m": 1.0,
        # the paper's literal loop, as in the paper preset: no house extension, sinh clamped at x = 4
        "baro_offset_tau_s": 0.0,
        "sinh_clamp_x": 4.0,
    },
)

PRESETS: dict[str, Preset] = {PAPER.name: PAPER, PAPER_EXPERIMENT.name: PAPER_EXPERIMENT}


def get(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}: choose from {', '.join(PRESETS)}") from None


def nav_for(preset: str | None, cfg: NavConfig | None = None) -> NavConfig:
    """The config a command runs with: ``cfg`` (default NavConfig()) with the named preset laid over it."""
    base = cfg or NavConfig()
    return base if preset is None else get(preset).apply(base)


def add_preset_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--preset", choices=tuple(PRESETS), default=None,
        help="lay a named [nav] preset over the config: " + "; ".join(f"{p.name}: {p.description}"
                                                                    for p in PRESETS.values()),
    )


__all__ = ["PAPER", "PAPER_EXPERIMENT", "PRESETS", "Preset", "add_preset_argument", "get", "nav_for"]
