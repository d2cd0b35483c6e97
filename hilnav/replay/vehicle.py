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
from functools import partial
from typing import Any

from hilnav.calib.barobias import pooled_baro_bias
from hilnav.calib.fromlog import LogNoise, apply_noise, clip_identified, identify_log, nav_from_log
from hilnav.logdata import LogData
from hilnav.nav.config import NavConfig
from hilnav.nav.noise import NOISE_KEYS
from hilnav.parallel import Engine, run_units
from hilnav.replay.detect import load_log
from hilnav.replay.evaluate import Configure, EvalSettings, LogResult, evaluate_log, summary, with_mode

#: a log as a unit takes it: its path (the worker reads it; pickling samples is slower than parsing) or,
#: in this process, the log itself
LogSource = LogData | str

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
    """Every log's window scores under each bias-walk candidate: ``scores[k][i][mode]``, k the RW_GRID index.
    ``failed``: the logs that could not be scored (path, why), left out of ``scores``."""

    grid: tuple[float, ...]
    scores: list[list[dict[str, list[float]]]]
    wall_s: float
    failed: list[tuple[str, str]] = field(default_factory=list)


def source_name(src: LogSource) -> str:
    return src.path if isinstance(src, LogData) else str(src)


def _load(src: LogSource) -> LogData:
    return src if isinstance(src, LogData) else load_log(src)


def evaluate_source(src: LogSource, settings: EvalSettings) -> LogResult:
    """One log read and evaluated as ``hilnav evaluate`` does (``--noise auto``: the noise identified
    causally from the log): its parallel unit, the worker reading the log."""
    return evaluate_log(_load(src), settings, nav_from_log if settings.noise == "auto" else None)


@dataclass(frozen=True)
class LogStage:
    """What the fit needs of one log, from that log alone: its identified noise and, per grid entry,
    its window scores (one parallel unit of ``hilnav fit`` and ``evaluate --cv``)."""

    path: str
    found: LogNoise
    scores: list[dict[str, list[float]]]


def stage_log(src: LogSource, base: NavConfig, settings: EvalSettings,
              grid: Sequence[float] = RW_GRID) -> LogStage:
    """Identify one log and run every candidate over it (no log's score depends on another)."""
    log = _load(src)
    scores = []
    for rw in grid:
        per_mode = dict.fromkeys(settings.modes, base.with_(accel_bias_rw_mps2_sqrt_s=rw))
        res = evaluate_log(log, settings, causal_configure(per_mode, settings.noise == "auto"))
        scores.append(log_scores(res, settings.modes))
    return LogStage(log.path, identify_log(log.samples, base), scores)


def stage_logs(sources: Sequence[LogSource], base: NavConfig, settings: EvalSettings,
               grid: Sequence[float] = RW_GRID, progress: Callable[[str], None] | None = None,
               engine: Engine | None = None) -> tuple[list[int], list[LogStage], Candidates]:
    """:func:`stage_log` of every log on ``engine`` (default: this process), in the logs' order: the
    indices of the logs scored, their stages, the candidates; a log that fails is named in
    ``Candidates.failed`` and left out."""
    start = time.perf_counter()
    names = [source_name(s) for s in sources]
    outcomes = run_units(partial(stage_log, base=base, settings=settings, grid=tuple(grid)), sources,
                         engine or Engine(), progress, [f"scored: {n}" for n in names])
    kept = [i for i, o in enumerate(outcomes) if o.ok]
    stages = [outcomes[i].value for i in kept]
    failed = [(n, str(o.error)) for n, o in zip(names, outcomes, strict=True) if not o.ok]
    scores = [[st.scores[k] for st in stages] for k in range(len(grid))]
    return kept, stages, Candidates(tuple(grid), scores, time.perf_counter() - start, failed)


def score_candidates(logs: Sequence[LogSource], base: NavConfig, settings: EvalSettings,
                     grid: Sequence[float] = RW_GRID, progress: Callable[[str], None] | None = None,
                     engine: Engine | None = None) -> Candidates:
    """Run every candidate over every log (each log scored on its own: no log's score depends on another)."""
    return stage_logs(logs, base, settings, grid, progress, engine)[2]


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


def fold_fit(train: Sequence[int], paths: Sequence[str], found: Sequence[LogNoise], cands: Candidates,
             base: NavConfig, modes: Sequence[str]) -> VehicleFit:
    """The fit on the logs whose indices are in ``train`` (and on nothing else); ``paths`` name them."""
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
    return VehicleFit(nav, rw_by_mode, score_by_mode, mode, [paths[i] for i in train],
                      [found[i].accel_bias_rw_mps2_sqrt_s for i in train],
                      pooled_baro_bias([found[i].baro_bias for i in train]).as_json())


def mode_bases(fit: VehicleFit, base: NavConfig, modes: Sequence[str]) -> dict[str, NavConfig]:
    """Each mode's config under a fit: the fit's [nav] keys with that mode's own best bias walk."""
    nav = {k: v for k, v in fit.nav.items() if k != "mode"}
    return {m: base.with_(**{**nav, "accel_bias_rw_mps2_sqrt_s": fit.rw_by_mode[m]}) for m in modes}


def fit_vehicle(logs: Sequence[LogSource], base: NavConfig, settings: EvalSettings,
                progress: Callable[[str], None] | None = None,
                engine: Engine | None = None) -> tuple[VehicleFit, Candidates]:
    """``hilnav fit``: the fit on every given log (that could be scored: ``Candidates.failed``)."""
    _, stages, cands = stage_logs(logs, base, settings, progress=progress, engine=engine)
    if not stages:
        why = "; ".join(f"{p}: {e}" for p, e in cands.failed)
        raise ValueError(f"no log could be scored: nothing to fit ({why})")
    fit = fold_fit(list(range(len(stages))), [st.path for st in stages], [st.found for st in stages], cands, base,
                   settings.modes)
    return fit, cands


def stage_fold(item: tuple[LogSource, dict[str, NavConfig]], settings: EvalSettings) -> LogResult:
    """One held-out log evaluated with its fold's per-mode bases (a parallel unit of ``evaluate --cv``)."""
    src, bases = item
    return evaluate_log(_load(src), settings, causal_configure(bases, settings.noise == "auto"))


def cross_validate(logs: Sequence[LogSource], base: NavConfig, settings: EvalSettings,
                   progress: Callable[[str], None] | None = None, engine: Engine | None = None) -> dict[str, Any]:
    """Leave-one-flight-out: each log evaluated with the fit on the others (module docstring). The
    ``evaluate --json`` layout, with ``settings.cv`` true, each fold's fit, and per-log ratios; ``failed``
    the logs (path, why) left out. Both stages run their units on ``engine`` (one per log each)."""
    start = time.perf_counter()
    engine = engine or Engine()
    kept_at, stages, cands = stage_logs(logs, base, settings, progress=progress, engine=engine)
    failed = list(cands.failed)
    kept = [logs[i] for i in kept_at]
    paths = [st.path for st in stages]
    found = [st.found for st in stages]
    fits: list[VehicleFit | None] = []
    items = []
    for i, src in enumerate(kept):
        train = [j for j in range(len(kept)) if j != i]
        fit = fold_fit(train, paths, found, cands, base, settings.modes) if train else None
        fits.append(fit)
        items.append((src, mode_bases(fit, base, settings.modes) if fit else dict.fromkeys(settings.modes, base)))
    outcomes = run_units(partial(stage_fold, settings=settings), items, engine, progress,
                         [f"held out: {p}" for p in paths])
    results: list[LogResult] = []
    folds: list[dict[str, Any]] = []
    for path, fit, out in zip(paths, fits, outcomes, strict=True):
        if not out.ok:
            failed.append((path, str(out.error)))
            continue
        results.append(out.value)
        folds.append({"path": path, "fit": fit.as_json() if fit else None})
    return {"results": results, "folds": folds, "summary": summary(results, settings.modes),
            "per_log": [{"path": r.path, "summary": summary([r], settings.modes)} for r in results],
            "candidates_wall_s": cands.wall_s, "wall_s": time.perf_counter() - start, "failed": failed}


__all__ = [
    "ALLAN_FLOOR_FACTOR",
    "RW_GRID",
    "Candidates",
    "LogSource",
    "LogStage",
    "VehicleFit",
    "choose_walk",
    "cross_validate",
    "evaluate_source",
    "fit_vehicle",
    "fold_fit",
    "log_scores",
    "mode_bases",
    "pooled_noise",
    "score_candidates",
    "source_name",
    "stage_fold",
    "stage_log",
    "stage_logs",
    "walk_floor",
    "window_score",
]
