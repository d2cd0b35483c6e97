"""A vehicle's model fitted from its own logs (``hilnav fit``), and leave-one-flight-out (``evaluate --cv``).

**What is fitted.** A board's sensors and its airframe's vibration decide the noise model, so the fit
starts from what :func:`hilnav.calib.fromlog.identify_log` finds in each log: the in-flight
accelerometer noise, the baro's, the GPS altitude's (its correlation included) and velocity's; the
fit keeps the median over the logs of each (a log that does not show one does not vote).

The accelerometer bias's random walk is the exception. Its Allan fit (hilnav.calib.biaswalk) is the
physical wander of the error the channel integrates, 0.003–0.05 m/s²/√s on the corpus, but a log holds
only 100–200 s of GPS-valid flight, too little to pin K in one log (the rising part of the Allan curve
starts at tens of seconds), and the residual it is read from also carries the receiver's velocity lag
and manoeuvre effects the filter cannot separate from a bias. So the bias walk the filter runs with
is chosen from a grid (:data:`RW_GRID`, a decade in half-decade steps around the Allan figures) by
what it is for: the outage error. Each candidate runs every training log's outage windows (with the
causal ``--noise auto`` a user gets on top), each window scores √(alt ratio · vz ratio) against the
naive baselines, and the candidate and mode with the smallest geometric mean win. The Allan figure of
each log is reported beside the choice.

The choice is bounded below by physics (:func:`walk_floor`): never more than a decade under the
smallest Allan figure of the logs fitted on.

**Leave-one-flight-out.** For each log: the fit on the other logs only (their medians, their scores
choose the bias walk and the mode), then that log evaluated with it. A log's own data never enters
its fold's fit; :func:`fold_fit` is the one function both ``hilnav fit`` and the CV call, so a test can
check that.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hilnav.calib.barobias import pooled_baro_bias
from hilnav.calib.fromlog import LogNoise, apply_noise, clip_identified, identify_log
from hilnav.logdata import LogData
from hilnav.nav.config import NavConfig
from hilnav.nav.noise import NOISE_KEYS
from hilnav.replay.evaluate import Configure, EvalSettings, LogResult, evaluate_log, summary, with_mode

#: candidate random walks of the accelerometer bias (m/s²/√s)
RW_GRID: tuple[float, ...] = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)
#: a window a candidate fails on scores as if its error were this many times the baseline's
FAILED_RATIO = 10.0

#: the LogNoise fields that vote for each [nav] key (the median over the logs that show it)
_VOTES: dict[str, str] = {
    "accel_noise_mps2": "accel_flight_mps2",
    "accel_rate_hz": "imu_rate_hz",
    "baro_noise_m": "baro_noise_m",
    "baro_rate_hz": "baro_rate_hz",
    "gps_alt_noise_m": "gps_alt_noise_m",
    "gps_vel_noise_mps": "gps_vel_noise_mps",
}


def window_score(alt_ratio: float | None, vz_ratio: float | None) -> float:
    """log √(alt ratio · vz ratio): altitude and vertical velocity counted alike; a failure is FAILED_RATIO."""
    a = alt_ratio if alt_ratio is not None and alt_ratio > 0 else FAILED_RATIO
    v = vz_ratio if vz_ratio is not None and vz_ratio > 0 else FAILED_RATIO
    return 0.5 * (math.log(a) + math.log(v))


def log_scores(result: LogResult, modes: Sequence[str]) -> dict[str, list[float]]:
    """Each mode's window scores on one evaluated log."""
    out: dict[str, list[float]] = {m: [] for m in modes}
    for w in result.windows:
        base_a = w.baselines["baro_offset"]["alt_rms_m"]
        base_v = w.baselines["baro_derivative"]["vz_rms_mps"]
        for m in modes:
            e = w.modes[m]
            ra = e["alt_rms_m"] / base_a if e.get("alt_rms_m") is not None and base_a else None
            rv = e["vz_rms_mps"] / base_v if e.get("vz_rms_mps") is not None and base_v else None
            out[m].append(window_score(ra, rv))
    return out


def causal_configure(per_mode: dict[str, NavConfig], identify: bool = True) -> Configure:
    """An :func:`evaluate_log` configure: each mode's base config, with what ``--noise auto`` learns from
    the log it is given when ``identify`` (evaluate_log hands it the samples before the first window);
    without, each base as it is (``--noise config``)."""

    def configure(log: LogData, nav: NavConfig, modes: Sequence[str]) -> tuple[dict[str, NavConfig | str],
                                                                               dict[str, Any]]:
        del nav  # each mode has its own base
        out: dict[str, NavConfig | str] = {}
        if not identify:
            for m in modes:
                out[m] = with_mode(per_mode[m], m)
            return out, {}
        found = identify_log(log.samples, per_mode[modes[0]])
        for m in modes:
            try:
                out[m] = apply_noise(per_mode[m].with_(mode=m), found)
            except ValueError as exc:
                out[m] = f"the gains designed from the identified noise are refused: {exc}"
        return out, found.as_json()

    return configure


@dataclass
class Candidates:
    """Every log's window scores under each bias-walk candidate: ``scores[k][i][mode]``, k the RW_GRID index."""

    grid: tuple[float, ...]
    scores: list[list[dict[str, list[float]]]]
    wall_s: float


def score_candidates(logs: Sequence[LogData], base: NavConfig, settings: EvalSettings,
                     grid: Sequence[float] = RW_GRID, progress: Callable[[str], None] | None = None) -> Candidates:
    """Run every candidate over every log (each log scored on its own: no log's score depends on another)."""
    start = time.perf_counter()
    scores: list[list[dict[str, list[float]]]] = []
    for rw in grid:
        nav = base.with_(accel_bias_rw_mps2_sqrt_s=rw)
        per_mode = dict.fromkeys(settings.modes, nav)
        row = []
        for log in logs:
            res = evaluate_log(log, settings, causal_configure(per_mode, settings.noise == "auto"))
            row.append(log_scores(res, settings.modes))
            if progress is not None:
                progress(f"rw {rw:g}: {log.path}")
        scores.append(row)
    return Candidates(tuple(grid), scores, time.perf_counter() - start)


#: the walk the filter runs with is at most this factor below the smallest the Allan analysis shows
ALLAN_FLOOR_FACTOR = 0.1


def walk_floor(allan_rw: Sequence[float | None]) -> float:
    """The smallest walk a fit may choose: a decade below the smallest Allan figure of its logs (0 when
    none shows one). The Allan figure is an upper estimate of the bias's walk (its residual also holds
    the receiver's lag and manoeuvres, which the filter's windows reward ignoring), so the filter may run
    with less; but a walk far below what every flight shows is a bias frozen against the physics, which
    the windows of vibrating flights cannot tell from a moving one, and which a quiet flight pays for
    (15-12-2014_16 held out: vz ratio 0.98 at 1e-4, 0.83 at 1e-3)."""
    shown = [x for x in allan_rw if x is not None and math.isfinite(x) and x > 0]
    return ALLAN_FLOOR_FACTOR * min(shown) if shown else 0.0


def choose_walk(scores: Sequence[Sequence[float]]) -> int | None:
    """The grid index to run with, from each candidate's window scores (the same windows, in the same
    order, for every candidate): the largest walk whose mean score is within one standard error of the
    best's (the one-standard-error rule, Breiman et al. 1984), the error of the mean of the paired
    window differences. Between walks the training windows cannot tell apart, the larger is the one
    nearer the walk the Allan analysis shows (3e-3..5e-2 m/s²/√s on the corpus) and the one whose 1σ
    grows as the error does; a smaller one wins only where the windows say it does."""
    means = [sum(v) / len(v) if v else math.inf for v in scores]
    best = min(range(len(scores)), key=lambda k: means[k])
    if not math.isfinite(means[best]):
        return None
    chosen = best
    for k, v in enumerate(scores):
        if k <= chosen or len(v) != len(scores[best]):
            continue
        d = [a - b for a, b in zip(v, scores[best], strict=True)]
        n = len(d)
        mean = sum(d) / n
        se = statistics.stdev(d) / math.sqrt(n) if n > 1 else math.inf
        if mean <= se:
            chosen = k
    return chosen


@dataclass
class VehicleFit:
    """What ``hilnav fit`` writes: the [nav] keys, and how they were chosen."""

    nav: dict[str, Any]  # the [nav] table (mode, gain_source, the noise keys)
    rw_by_mode: dict[str, float]  # the bias walk each mode scored best with
    score_by_mode: dict[str, float]  # its geometric-mean score (exp of the mean log score)
    mode: str
    paths: list[str]  # the logs fitted on
    allan_rw: list[float | None] = field(default_factory=list)  # each log's Allan figure (None: not shown)
    #: how GPS − baro wanders in the logs, pooled (hilnav.calib.barobias): the 1σ's altitude consider term.
    #: The filter's own baro-bias model stays the config's: a Gauss–Markov bias that size makes the outage
    #: error worse under leave-one-flight-out (docs/calibration.md)
    baro_bias: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        return dict(vars(self))


def pooled_noise(found: Sequence[LogNoise], base: NavConfig) -> dict[str, float]:
    """The median over the logs of each identified noise key (keys no log shows keep ``base``'s)."""
    out: dict[str, float] = {}
    for key, attr in _VOTES.items():
        votes = [float(v) for f in found if (v := getattr(f, attr)) is not None and math.isfinite(v) and v > 0]
        out[key] = statistics.median(votes) if votes else float(getattr(base, key))
    out.update(consider_terms(found, base))
    return out


def consider_terms(found: Sequence[LogNoise], base: NavConfig) -> dict[str, float]:
    """The 1σ's consider terms (NavConfig ``outage_*``): the altitude wander from the logs' GPS − baro
    structure functions pooled (each log alone is too short to separate its level from its time
    constant), the velocity's from the median over the logs of the Allan white term of the in-flight
    specific-force residual (hilnav.calib.biaswalk; a log whose fit needs none votes 0). Keys no log
    shows keep ``base``'s."""
    out: dict[str, float] = {}
    wander = pooled_baro_bias([f.baro_bias for f in found])
    sigma = clip_identified("outage_alt_wander_m", wander.sigma_m, [])
    tau = clip_identified("outage_alt_wander_tau_s", wander.tau_s, [])
    if sigma is not None and tau is not None:
        out["outage_alt_wander_m"], out["outage_alt_wander_tau_s"] = sigma, tau
    else:
        out["outage_alt_wander_m"] = base.outage_alt_wander_m
        out["outage_alt_wander_tau_s"] = base.outage_alt_wander_tau_s
    votes = [float(v) for f in found if isinstance(v := f.accel_bias_walk.get("white_mps_sqrt_s"), float)
             and math.isfinite(v)]
    vrw = clip_identified("outage_vrw_mps_sqrt_s", statistics.median(votes) if votes else None, [])
    out["outage_vrw_mps_sqrt_s"] = base.outage_vrw_mps_sqrt_s if vrw is None else vrw
    return out


def fold_fit(train: Sequence[int], logs: Sequence[LogData], found: Sequence[LogNoise], cands: Candidates,
             base: NavConfig, modes: Sequence[str]) -> VehicleFit:
    """The fit on the logs whose indices are in ``train`` (and on nothing else)."""
    if not train:
        raise ValueError("a fit needs at least one log")
    noise = pooled_noise([found[i] for i in train], base)
    floor = walk_floor([found[i].accel_bias_rw_mps2_sqrt_s for i in train])
    allowed = [k for k, rw in enumerate(cands.grid) if rw >= floor] or list(range(len(cands.grid)))
    rw_by_mode: dict[str, float] = {}
    score_by_mode: dict[str, float] = {}
    for m in modes:
        sub = choose_walk([[x for i in train for x in cands.scores[k][i][m]] for k in allowed])
        k = None if sub is None else allowed[sub]
        if k is None:
            rw_by_mode[m], score_by_mode[m] = base.accel_bias_rw_mps2_sqrt_s, math.inf
            continue
        vals = [x for i in train for x in cands.scores[k][i][m]]
        rw_by_mode[m], score_by_mode[m] = cands.grid[k], math.exp(sum(vals) / len(vals))
    mode = min(modes, key=lambda m: score_by_mode[m])
    nav: dict[str, Any] = {"mode": mode, "gain_source": "noise", **noise,
                           "accel_bias_rw_mps2_sqrt_s": rw_by_mode[mode]}
    for key in NOISE_KEYS:  # the rest of the noise model stays the base's
        nav.setdefault(key, getattr(base, key))
    return VehicleFit(nav, rw_by_mode, score_by_mode, mode, [logs[i].path for i in train],
                      [found[i].accel_bias_rw_mps2_sqrt_s for i in train],
                      pooled_baro_bias([found[i].baro_bias for i in train]).as_json())


def mode_bases(fit: VehicleFit, base: NavConfig, modes: Sequence[str]) -> dict[str, NavConfig]:
    """Each mode's config under a fit: the fit's [nav] keys with that mode's own best bias walk."""
    nav = {k: v for k, v in fit.nav.items() if k != "mode"}
    return {m: base.with_(**{**nav, "accel_bias_rw_mps2_sqrt_s": fit.rw_by_mode[m]}) for m in modes}


def identify_all(logs: Sequence[LogData], base: NavConfig) -> list[LogNoise]:
    return [identify_log(log.samples, base) for log in logs]


def fit_vehicle(logs: Sequence[LogData], base: NavConfig, settings: EvalSettings,
                progress: Callable[[str], None] | None = None) -> tuple[VehicleFit, Candidates]:
    """``hilnav fit``: the fit on every given log."""
    found = identify_all(logs, base)
    cands = score_candidates(logs, base, settings, progress=progress)
    return fold_fit(list(range(len(logs))), logs, found, cands, base, settings.modes), cands


def cross_validate(logs: Sequence[LogData], base: NavConfig, settings: EvalSettings,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Leave-one-flight-out: each log evaluated with the fit on the others (module docstring). The
    ``evaluate --json`` layout, with ``settings.cv`` true, each fold's fit, and per-log ratios."""
    start = time.perf_counter()
    found = identify_all(logs, base)
    cands = score_candidates(logs, base, settings, progress=progress)
    results: list[LogResult] = []
    folds: list[dict[str, Any]] = []
    for i, log in enumerate(logs):
        train = [j for j in range(len(logs)) if j != i]
        fit = fold_fit(train, logs, found, cands, base, settings.modes) if train else None
        bases = mode_bases(fit, base, settings.modes) if fit else dict.fromkeys(settings.modes, base)
        res = evaluate_log(log, settings, causal_configure(bases, settings.noise == "auto"))
        results.append(res)
        folds.append({"path": log.path, "fit": fit.as_json() if fit else None})
        if progress is not None:
            progress(f"held out: {log.path}")
    return {"results": results, "folds": folds, "summary": summary(results, settings.modes),
            "per_log": [{"path": r.path, "summary": summary([r], settings.modes)} for r in results],
            "candidates_wall_s": cands.wall_s, "wall_s": time.perf_counter() - start}


__all__ = [
    "ALLAN_FLOOR_FACTOR",
    "RW_GRID",
    "Candidates",
    "VehicleFit",
    "choose_walk",
    "cross_validate",
    "fit_vehicle",
    "fold_fit",
    "log_scores",
    "mode_bases",
    "pooled_noise",
    "score_candidates",
    "walk_floor",
    "window_score",
]
