"""Issue 24: after an IMU gap too long to coast, navigation is back within 3 s every time, and sane.

Six of the shared flights have IMU gaps of 10–400 s (the logger stopped: the baro and GPS of the gap are
missing too), 17 in all. Each is fed to a fresh Estimator per mode; the recovery time is from the first
IMU sample after the gap to the first navigation solution after it. For the 5 s after that (and on to
the first GPS fix, where GPS comes back later: the logs' receivers take up to 13 s) the estimate must be
finite, its vertical speed plausible and its altitude near the GPS (the re-initialisation from the baro
with the attitude from before the gap, tried once, reached 100 m/s within 6 s: docs/estimator.md).
Skipped when the logs are absent.

``python tests/nav/test_corpus_imu_gaps.py`` prints the per-gap table (log, gap start, length, recovery,
the errors after) for every mode.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hilnav.logdata import LogData
from hilnav.nav import Estimator, NavConfig
from hilnav.nav.config import MODES
from hilnav.replay.detect import load_log
from hilnav.replay.run import mode_config
from hilnav.samples import PHASE_NAV, GpsFix, ImuSample

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("HILNAV_DATA", str(ROOT.parent / "shared" / "data")))
# the flights with IMU gaps longer than max_coast_s, and how many each has (so that a broken gap detection
# cannot pass by finding none)
GAP_LOGS = {"pxf_copter_09-10-2014_30.BIN": 3, "pxf_copter_09-10-2014_31.BIN": 5, "pxf_copter_11-2-2015_112.BIN": 2,
            "pxf_copter_14-11-2014_118.BIN": 2, "pxf_copter_6-11-2014_GPS_issues3.BIN": 3,
            "pxf_copter_8-10-2014_10.BIN": 2}
RECOVERY_MAX_S = 3.0
AFTER_S = 5.0  # the estimate is judged over this long after the recovery ...
GPS_WAIT_S = 30.0  # ... and on until the first GPS fix after it, if GPS comes back later (within this)
ALT_ERR_MAX_M = 10.0  # |h - GPS|: the in-flight alignment's 1σ is 5 m; the divergence reached 100s of m
VZ_MAX_MPS = 10.0  # these multirotors never climb or sink faster than 5 m/s (their GPS); the divergence: 100


@dataclass(frozen=True)
class Gap:
    start_s: float  # the last IMU sample before the gap, from the log start
    length_s: float
    recovery_s: float  # inf: not navigating again before the next gap or the log's end
    judged_s: float  # how long after the recovery the estimate was judged (AFTER_S, or until GPS was back)
    fixes: int  # the GPS fixes of that time
    alt_err_max_m: float  # against them (nan: none)
    vz_max_mps: float
    finite: bool


def _gps_reference(log: LogData) -> tuple[np.ndarray, np.ndarray]:
    fixes = [s for s in log.samples if isinstance(s, GpsFix) and s.valid]
    return np.array([f.t_s for f in fixes]), np.array([f.alt_msl_m for f in fixes])


def gap_recoveries(log: LogData, mode: str) -> list[Gap]:
    """Every IMU gap longer than ``max_coast_s`` in the log, with how navigation came back after it."""
    cfg = mode_config(NavConfig(), mode)
    est = Estimator(cfg)
    t_nav: list[float] = []  # every navigation step: time, altitude, vertical velocity
    h_nav: list[float] = []
    v_nav: list[float] = []
    spans: list[tuple[float, float]] = []  # (last IMU sample before the gap, first after)
    t_prev: float | None = None
    for s in log.samples:
        stepped = est.update(s)
        if type(s) is not ImuSample:
            continue
        if t_prev is not None and s.t_s - t_prev > cfg.max_coast_s:
            spans.append((t_prev, s.t_s))
        t_prev = s.t_s
        if stepped and est.phase == PHASE_NAV:
            vc = est.vc
            assert vc is not None
            t_nav.append(s.t_s)
            h_nav.append(vc.h)
            v_nav.append(vc.v)
    tn, hn, vn = np.array(t_nav), np.array(h_nav), np.array(v_nav)
    gt, ga = _gps_reference(log)
    gaps = []
    for k, (a, b) in enumerate(spans):
        until = spans[k + 1][0] if k + 1 < len(spans) else math.inf  # the next gap's start
        i = int(np.searchsorted(tn, b))
        if i == tn.size or tn[i] > until:
            gaps.append(Gap(a - log.t0_s, b - a, math.inf, 0.0, 0, math.nan, math.nan, True))
            continue
        t_rec = float(tn[i])
        # judged for AFTER_S, and on to the first fix after the recovery when GPS is not back by then
        later = gt[(gt >= t_rec) & (gt <= min(t_rec + GPS_WAIT_S, until))]
        t_end = min(max(t_rec + AFTER_S, float(later[0]) if later.size else t_rec), until)
        sel = (tn >= t_rec) & (tn <= t_end)
        fix = (gt >= t_rec) & (gt <= t_end)
        err = np.abs(np.interp(gt[fix], tn[sel], hn[sel]) - ga[fix])
        gaps.append(Gap(a - log.t0_s, b - a, t_rec - b, t_end - t_rec, int(err.size),
                        float(err.max()) if err.size else math.nan,
                        float(np.abs(vn[sel]).max()),
                        bool(np.all(np.isfinite(hn[sel])) and np.all(np.isfinite(vn[sel])))))
    return gaps


def _load(name: str) -> LogData:
    path = DATA / "flights" / name
    if not path.exists():
        pytest.skip(f"{path} not present")
    return load_log(path)


@pytest.mark.parametrize("name", sorted(GAP_LOGS))
def test_navigation_is_back_within_3_s_of_every_imu_gap_and_stays_near_gps(name: str) -> None:
    log = _load(name)
    for mode in MODES:
        gaps = gap_recoveries(log, mode)
        assert len(gaps) == GAP_LOGS[name], (mode, gaps)
        for g in gaps:
            assert g.recovery_s <= RECOVERY_MAX_S, (mode, g)
            assert g.finite, (mode, g)
            assert g.vz_max_mps <= VZ_MAX_MPS, (mode, g)
            # GPS is back within GPS_WAIT_S of every recovery on these logs, except where the next gap
            # comes first (09-10-2014_30 at 149 s: 2 s after the recovery)
            assert g.fixes > 0 or g.judged_s < AFTER_S, (mode, g)
            assert g.fixes == 0 or g.alt_err_max_m <= ALT_ERR_MAX_M, (mode, g)


if __name__ == "__main__":  # the per-gap table, every mode
    print(f"{'log':38s} {'mode':8s} {'gap at':>8s} {'length':>7s} {'back after':>10s} {'judged':>7s} "
          f"{'fixes':>5s} {'max|h-GPS|':>10s} {'max|vz|':>9s}")
    for name in sorted(GAP_LOGS):
        lg = load_log(DATA / "flights" / name)
        for mode in MODES:
            for g in gap_recoveries(lg, mode):
                print(f"{name:38s} {mode:8s} {g.start_s:7.1f}s {g.length_s:6.1f}s {g.recovery_s:9.2f}s "
                      f"{g.judged_s:6.1f}s {g.fixes:5d} {g.alt_err_max_m:9.2f}m {g.vz_max_mps:5.2f}m/s")
    sys.exit(0)
