"""Issue 12 on real flights: every mode on every shared log (log171 to 215 s, the PX4 ULog and the nine
dirty Raspberry Pi flights) finishes with finite figures, a positive 1σ, no caught exception, and stays
with the GPS it is fed (no divergence). All logs × all modes with the default config; the service's
config (systemd/hilnav.toml) on two of the hardest logs (the full matrix takes about a minute alone: run
``python tests/replay/test_corpus_robust.py`` for it). Skipped when the logs are absent."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from hilnav.cmd.replay import load_nav_config
from hilnav.nav.config import MODES
from hilnav.replay.detect import load_log
from hilnav.replay.run import ReplayResult, ReplaySettings, replay
from hilnav.samples import GpsFix

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("HILNAV_DATA", str(ROOT.parent / "shared" / "data")))
LOGS = {"log171.bin": 215.0, "sample_px4_events.ulg": None}
FLIGHTS = sorted(p.name for p in (DATA / "flights").glob("*.BIN")) if (DATA / "flights").is_dir() else []
# the hardest for the service's config: a GPS excursion of hundreds of metres, a vibrating frame (09-10-2014_31,
# with its IMU gaps and re-initialisations, is the slowest: left to the full matrix)
HARD = ("pxf_copter_26-11-2014_181.BIN", "pxf_copter_8-10-2014_10.BIN")


def _path(name: str) -> Path:
    return DATA / name if name in LOGS else DATA / "flights" / name


def _replay(name: str, config: str | None) -> ReplayResult:
    path = _path(name)
    if not path.exists():
        pytest.skip(f"{path} not present")
    nav = load_nav_config(None if config is None else str(ROOT / config))
    return replay(load_log(path), ReplaySettings(nav=nav, modes=tuple(MODES), t_to_s=LOGS.get(name)))


def _check(res: ReplayResult) -> dict[str, dict[str, float]]:
    fixes = [f for f in res.gps_fed if isinstance(f, GpsFix) and f.valid]
    gt = np.array([f.t_s for f in fixes])
    ga = np.array([f.alt_msl_m for f in fixes])
    out = {}
    for mode, mr in res.modes.items():
        assert mr.t_s.size > 0, mode
        for col in (mr.alt_m, mr.vz_down_mps, mr.alt_std_m, mr.vz_std_mps):
            assert np.all(np.isfinite(col)), mode
        assert np.all(mr.alt_std_m > 0) and np.all(mr.vz_std_mps > 0), mode
        faults = res.stats["modes"][mode]["faults"]
        assert faults["exceptions"] == 0, (mode, faults)
        est, _ = mr.at(gt)
        err = np.abs(est - ga)
        err = err[np.isfinite(err)]
        # no divergence: half the time within 20 m of the (dirty, jumping) GPS it is fed
        assert np.median(err) < 20.0, (mode, float(np.median(err)))
        out[mode] = {"median_m": float(np.median(err)), "repairs": faults["repairs"],
                     "inputs_rejected": faults["inputs_rejected"], "reinits": faults["reinits"]}
    return out


@pytest.mark.parametrize("name", [*LOGS, *FLIGHTS])
def test_every_mode_survives_the_log_with_the_default_config(name: str) -> None:
    _check(_replay(name, None))


@pytest.mark.parametrize("name", HARD)
def test_every_mode_survives_the_hardest_logs_with_the_service_config(name: str) -> None:
    _check(_replay(name, "systemd/hilnav.toml"))


if __name__ == "__main__":  # the full matrix, with the repaired-fault counts per log and mode
    for config in (None, "systemd/hilnav.toml"):
        for name in [*LOGS, *FLIGHTS]:
            for mode, r in _check(_replay(name, config)).items():
                print(f"{config or 'default':20s} {name:38s} {mode:9s} median |alt - GPS| {r['median_m']:6.2f} m  "
                      f"repairs {r['repairs']:3d}  inputs refused {r['inputs_rejected']:4d}  re-inits {r['reinits']}")
    sys.exit(0)
