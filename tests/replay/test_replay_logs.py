"""The importers on the shared flight logs, both formats alike: units and sign conventions checked against
the logs' own relations (velocity against the derivative of altitude, the autopilot's estimate against
GPS), and a replay of each with outages (tests/replay/test_dataflash.py and test_ulog.py: each importer)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilnav.logdata import LogData
from hilnav.replay.run import ReplaySettings, replay
from tests.replay.conftest import DF_CUT_S, streams


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    return np.convolve(x, np.ones(n) / n, mode="same")


def _velocity_vs_altitude_rate(
    t: np.ndarray, alt: np.ndarray, vz_down: np.ndarray, rate_hz: float
) -> tuple[float, float]:
    """Correlation and slope of -d(alt)/dt against vz_down, both smoothed over ~1 s."""
    n = max(1, round(rate_hz))
    rate = _smooth(-np.gradient(alt, t), n)[n:-n]
    v = _smooth(vz_down, n)[n:-n]
    ok = np.isfinite(rate) & np.isfinite(v)
    return float(np.corrcoef(rate[ok], v[ok])[0, 1]), float(np.polyfit(v[ok], rate[ok], 1)[0])


@pytest.mark.parametrize("which", ["df", "ul"])
def test_time_order_rates_and_imu_frame(which: str, request: pytest.FixtureRequest) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    t = np.array([s.t_s for s in log.samples])
    assert np.all(np.diff(t) >= 0)
    imu, _, _ = streams(log)
    assert np.all(np.diff([s.t_s for s in imu]) > 0)  # duplicates dropped
    expected = {"df": (50.0, 10.0, 5.0), "ul": (250.0, 20.0, 19.2)}[which]
    for key, want in zip(("imu", "baro", "gps"), expected):
        assert log.rates_hz[key] == pytest.approx(want, rel=0.05), key
    # FRD with z down: a vehicle at rest on the ground reads f_z = -g, small x and y
    first = [s for s in imu if s.t_s < imu[0].t_s + 5.0]
    az = np.mean([s.az_mps2 for s in first])
    assert -10.3 < az < -9.2
    assert abs(np.mean([s.ax_mps2 for s in first])) < 1.5 and abs(np.mean([s.ay_mps2 for s in first])) < 1.5
    assert np.median([abs(s.gz_radps) for s in first]) < 0.05  # rad/s, not deg/s


@pytest.mark.parametrize("which", ["df", "ul"])
def test_gps_vertical_velocity_is_down_positive_and_in_mps(which: str, request: pytest.FixtureRequest) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    _, _, gps = streams(log)
    valid = [g for g in gps if g.valid]
    assert len(valid) > 100
    t = np.array([g.t_s for g in valid])
    corr, slope = _velocity_vs_altitude_rate(
        t, np.array([g.alt_msl_m for g in valid]), np.array([g.vz_down_mps for g in valid]), log.rates_hz["gps"]
    )
    assert corr > 0.9 and 0.85 < slope < 1.15


@pytest.mark.parametrize("which", ["df", "ul"])
def test_autopilot_estimate_is_amsl_and_down_positive(which: str, request: pytest.FixtureRequest) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    ref = log.reference
    assert ref is not None
    assert ref.name == {"df": "EKF1", "ul": "vehicle_local_position"}[which]
    rate = 1.0 / float(np.median(np.diff(ref.t_s)))
    corr, slope = _velocity_vs_altitude_rate(ref.t_s, ref.alt_m, ref.vz_down_mps, rate)
    assert corr > 0.5 and slope > 0.3  # a flipped sign would give a negative correlation
    _, _, gps = streams(log)
    valid = [g for g in gps if g.valid]
    # in flight (after the first 10 s of fixes) the estimate follows the GPS altitude AMSL
    valid = [g for g in valid if g.t_s > valid[0].t_s + 10.0 and g.t_s < log.t0_s + DF_CUT_S]
    ra, _ = ref.at(np.array([g.t_s for g in valid]))
    err = ra - np.array([g.alt_msl_m for g in valid])
    err = err[np.isfinite(err)]
    limit = {"df": 2.0, "ul": 0.5}[which]
    assert abs(np.median(err)) < limit / 2 and np.sqrt(np.mean(err**2)) < limit


@pytest.mark.parametrize(
    ("which", "windows", "cut", "limit_m"),
    # loose bounds: this checks the plumbing (a sign or datum error gives tens to hundreds of
    # metres), not the estimator's quality, which the nav tests and the report judge
    [("df", ((120.0, 150.0), (170.0, 185.0)), DF_CUT_S, 20.0), ("ul", ((15.0, 25.0),), None, 2.0)],
)
def test_replay_with_outages_all_modes(
    which: str, windows: tuple[tuple[float, float], ...], cut: float | None, limit_m: float,
    request: pytest.FixtureRequest,
) -> None:
    log: LogData = request.getfixturevalue(f"{which}_log")
    res = replay(log, ReplaySettings(modes=("constant", "tanh", "sinh", "kalman"), outages=windows, t_to_s=cut))
    assert res.gps_removed
    for mode, entry in res.stats["modes"].items():
        out = entry["outage"]
        assert out["n"] > 0, mode
        assert math.isfinite(out["alt_m"]["rms"]) and out["alt_m"]["rms"] < limit_m, mode
        assert out["vz_mps"]["rms"] < 1.5, mode
        assert "vs_autopilot" in entry
    ap = res.stats["autopilot"]["outage"]
    assert ap["n"] == res.stats["modes"]["sinh"]["outage"]["n"]
    assert ap["alt_m"]["rms"] < {"df": 1.0, "ul": 0.2}[which]  # the autopilot's own EKF, fixed
