"""The batched Monte Carlo run: every row × every run in one VerticalChannel batch (the service's equations).

Batch element ``r * runs + i`` is row r in run i; all rows of run i receive the very same sensor samples
(common random numbers, SPEC §7), so the comparison between rows is paired. The truth is one exact
trajectory (:meth:`Profile.truth`) shared by all runs; the IMU gives, per sample, the mean specific
force over its interval (what a delta-velocity IMU reports), so the INS velocity would be exact with
perfect sensors and gravity, and every error in the table comes from the sensor errors and the filter.

Beside the rows: the ``optimum`` row (:class:`hilnav.study.exact.OptimalFilter`, the exact discrete Kalman
filter of the truth's model, on the same samples) and, for every row with data-independent gains, the
exact variance of its errors from the closed loop's covariance recursion (``exact``), both when the
scenario asks for them (``optimum_row``, ``exact``) and the truth is linear-Gaussian.

Schedule of one IMU step k (t = k / imu_hz, k = 1 .. K): propagate; at a baro instant the damping
loop's update (SPEC §6 steps 2-4) with ``gps_valid`` = outside the outage windows; at a GPS instant
outside the outages the EKF update (step 5); at a statistics instant the errors are recorded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilnav.nav.gravity import GravityModel
from hilnav.nav.vertical import VerticalChannel
from hilnav.study import exact as ex
from hilnav.study import strata
from hilnav.study.draws import RunDraws
from hilnav.study.scenario import OPTIMUM_ROW, Scenario

#: IMU steps per block of pre-drawn samples: bounds memory at (rows·runs × block) floats
BLOCK_STEPS = 1000


@dataclass(frozen=True)
class StudyResult:
    """The recorded errors of a study. Arrays are (rows, runs, times) unless stated. Its figures (the
    table, the NEES, the exact check, the rms curves) are those of its reductions,
    :meth:`hilnav.study.stats.StudyStats.of`."""

    scenario: Scenario
    names: tuple[str, ...]
    t_s: np.ndarray  # (times,) the statistics instants
    alt_true_m: np.ndarray  # (times,)
    vz_true_mps: np.ndarray  # (times,)
    err_alt_m: np.ndarray  # estimate - truth
    err_vz_mps: np.ndarray  # estimate - truth, up-positive
    alt_std_m: np.ndarray  # the filter's own 1σ
    vz_std_mps: np.ndarray
    baro_t_s: np.ndarray  # (baro samples,) for Fig. 3
    baro_err_run0_m: np.ndarray  # (baro samples,) dh_B of run 0
    #: (rows, baro samples, 4) the damping loop of run 0 at each baro sample (Fig. 4): Dh (m) and the
    #: coefficients in force C1, C2, C3 (kalman: its gains per second); u_i = C_i·Dh
    loop_run0: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4)))
    counters: dict[str, dict[str, int]] = field(default_factory=dict)
    #: exact variances (altitude m², velocity m²/s²) at t_s of the rows that have them (hilnav.study.exact)
    exact_var: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: why the optimum row and the exact variances are absent, when they are
    exact_note: str | None = None
    wall_s: float = 0.0


#: run_study's default ``design``: computed from the scenario in the call
COMPUTE: Any = object()


def study_design(scen: Scenario) -> strata.Design | None:
    """The stratified design of ``scen`` (None under iid sampling): the reference row's loop gives the
    directions (hilnav.study.strata)."""
    if scen.sampling != "stratified":
        return None
    rates = scen.rates
    return strata.design(scen.errors, rates.imu_hz, rates.baro_hz, scen.profile.lat_deg,
                         round(scen.profile.duration_s * rates.imu_hz), scen.outages, scen.row(scen.reference_row).nav)


def linear_rows(scen: Scenario) -> tuple[int, ...]:
    """The rows whose exact variances the study computes: those with data-independent gains
    (hilnav.study.exact.LINEAR_MODES), when the scenario asks for them and its truth is linear-Gaussian."""
    if not scen.exact or ex.not_linear_gaussian(scen.errors):
        return ()
    return tuple(r for r, row in enumerate(scen.rows) if row.nav.mode in ex.LINEAR_MODES)


def _elements(x: np.ndarray, n_rows: int, n_extra: int) -> np.ndarray:
    """Per batch element, from the runs along the last axis (..., runs): every row's copy of the runs,
    then run 0's once more for each of ``n_extra`` elements (an exact row's gains, run_study's
    ``exact_rows``)."""
    tiled = np.tile(x, (1,) * (x.ndim - 1) + (n_rows,))
    if not n_extra:
        return tiled
    return np.concatenate([tiled, np.repeat(x[..., :1], n_extra, axis=-1)], axis=-1)


def run_study(scen: Scenario, progress: Callable[[float], None] | None = None,
              part: tuple[int, int] | None = None, design: Any = COMPUTE,
              rows: tuple[int, int] | None = None, exact_rows: tuple[int, ...] | None = None) -> StudyResult:
    """Run every row of ``scen`` over ``scen.runs`` runs in one batch; ``progress(fraction)`` per block.

    ``part`` (lo, hi): only runs lo .. hi-1 of the study, drawn as in the whole batch (each batch
    element's arithmetic is its own), so that parts run apart and put side by side
    (hilnav.study.parts) are the whole batch's result. Run 0's records and the exact covariances
    come from the part holding run 0; the other parts' are of their own first run, and have none.
    ``design``: :func:`study_design` of ``scen`` computed once for all parts (its eigenvectors depend in
    the last bit on the BLAS threads of the process that computes them). ``rows`` (lo, hi): only the
    rows lo .. hi-1 of ``scen.rows`` (the optimum row with the group that ends at the last row): a row's
    batch elements are its own, so groups of rows run apart and put one above the other are the whole
    study too; each group still steps the whole profile, which is the fixed part of a study's cost.
    ``exact_rows``: the rows (indices of ``scen.rows``) whose exact variances this call computes, of those
    with data-independent gains (default: its own): a group computes them for rows it does not hold by
    stepping run 0 of each as one more batch element, for its gains (an element's arithmetic is its
    own, so the same gains), and the exact recursion's fixed cost is paid by one group, not by each."""
    started = time.perf_counter()
    rates = scen.rates
    dt_s = 1.0 / rates.imu_hz
    n_steps = round(scen.profile.duration_s * rates.imu_hz)
    baro_div, gps_div, stats_div = (rates.decimation(n) for n in ("baro_hz", "gps_hz", "stats_hz"))
    baro_dt_s = baro_div * dt_s
    gps_dt_s = gps_div * dt_s
    lo, hi = part if part is not None else (0, scen.runs)
    runs = hi - lo
    r_lo, r_hi = rows if rows is not None else (0, len(scen.rows))
    if not 0 <= r_lo < r_hi <= len(scen.rows):
        raise ValueError(f"rows {r_lo}..{r_hi - 1}: the scenario has rows 0..{len(scen.rows) - 1}")
    my_rows = scen.rows[r_lo:r_hi]
    n_rows = len(my_rows)

    # the shared truth at every IMU instant, and the IMU's interval-mean specific force (gravity included)
    t_imu = np.arange(n_steps + 1) * dt_s
    alt_true, vz_true, _ = scen.profile.truth(t_imu)
    grav = GravityModel.at(scen.profile.lat_deg)
    f_up_true = np.empty(n_steps + 1)
    f_up_true[0] = np.nan
    f_up_true[1:] = np.diff(vz_true) / dt_s + grav.g(alt_true[1:])
    gps_ok = scen.gps_valid(t_imu)

    if design is COMPUTE:
        design = study_design(scen)
    draws = RunDraws(scen.errors, scen.seed, runs, design, first=lo, total=scen.runs)
    problem = ex.not_linear_gaussian(scen.errors)
    model = None if problem else ex.TruthModel.of(scen.errors, rates.imu_hz, rates.baro_hz, scen.profile.lat_deg)
    opt = None
    if model is not None and scen.optimum_row and r_hi == len(scen.rows):
        opt = ex.OptimalFilter(model, draws.init_alt_err_m, draws.init_vz_err_mps)
    n_out = n_rows + (opt is not None)
    # the rows with data-independent gains (indices of scen.rows): run 0's filter of each records its
    # gains for the exact covariance recursion (hilnav.study.exact.closed_loop_covariance); those
    # outside this group's rows are extra batch elements after the rows × runs, run 0's samples
    wanted = set(range(r_lo, r_hi) if exact_rows is None else exact_rows)
    linear = [r for r in linear_rows(scen) if r in wanted] if lo == 0 else []
    extra = [r for r in linear if not r_lo <= r < r_hi]
    n_main = n_rows * runs
    n_extra = len(extra)
    linear_el = np.array([(r - r_lo) * runs if r_lo <= r < r_hi else n_main + extra.index(r) for r in linear],
                         dtype=np.int64)
    gains: list[np.ndarray] = []
    configs = [row.nav for row in my_rows for _ in range(runs)] + [scen.rows[r].nav for r in extra]
    vc = VerticalChannel.batch(
        configs,
        _elements(alt_true[0] + draws.init_alt_err_m, n_rows, n_extra),
        _elements(vz_true[0] + draws.init_vz_err_mps, n_rows, n_extra),
        lat_deg=scen.profile.lat_deg,
    )
    trace: list[tuple[Any, Any, Any, Any]] = []
    if linear:
        vc.gain_trace = trace
    n_el = n_main + n_extra

    rec_steps = np.arange(stats_div, n_steps + 1, stats_div)
    n_rec = rec_steps.size
    shape = (n_out, runs, n_rec)
    err_alt = np.empty(shape)
    err_vz = np.empty(shape)
    std_alt = np.empty(shape)
    std_vz = np.empty(shape)
    baro_steps = np.arange(baro_div, n_steps + 1, baro_div)
    baro_err_run0 = np.empty(baro_steps.size)
    loop_run0 = np.empty((n_rows, baro_steps.size, 4))
    run0 = np.arange(n_rows) * runs  # the batch elements of run 0
    use_gps_vel = rates.gps_velocity

    rec = 0
    n_baro = 0
    # per block, the channel's outputs at its statistics instants (rows), turned into the records
    # (errors, 1σ) by one operation per block instead of a handful per instant: the same IEEE
    # operations per element, so the same bits
    n_stat_block = BLOCK_STEPS // stats_div + 1
    raw = np.empty((4, n_stat_block, n_el))  # alt_m, vz_up_mps, their variances
    raw_opt = np.empty((2, n_stat_block, runs))  # the optimum's eh, ev
    std_opt = np.empty((2, n_stat_block))  # and its 1σ (the same for every run)
    for k0 in range(0, n_steps, BLOCK_STEPS):
        ks = np.arange(k0 + 1, min(k0 + BLOCK_STEPS, n_steps) + 1)
        # (steps, rows·runs): row-major per step so that each step's slice is contiguous
        accel_runs = draws.accel(f_up_true[ks], dt_s).T
        accel = _elements(accel_runs, n_rows, n_extra)
        accel_err = accel_runs - f_up_true[ks][:, None]  # the optimum's input (error-state form)
        j_opt = 0  # first step of this block not yet given to the optimum
        kb = ks[ks % baro_div == 0]
        baro_alt = draws.baro(alt_true[kb], baro_dt_s)
        baro_err_run0[n_baro:n_baro + kb.size] = baro_alt[0] - alt_true[kb]
        baro = {int(k): j for j, k in enumerate(kb)}
        # every row's copy of each sample, (samples, rows·runs), tiled once per block (a row per update)
        baro_el = _elements(baro_alt.T, n_rows, n_extra)
        kg = ks[ks % gps_div == 0]
        gps_alt, gps_vz = draws.gps(alt_true[kg], vz_true[kg], gps_dt_s)
        gps_alt_el = _elements(gps_alt.T, n_rows, n_extra)
        gps_vz_el = _elements(gps_vz.T, n_rows, n_extra) if use_gps_vel else None
        gps = {int(k): j for j, k in enumerate(kg) if gps_ok[k]}
        # the steps with something to do after their propagation; the INS steps between them at once
        events = ks[(ks % baro_div == 0) | (ks % stats_div == 0) | ((ks % gps_div == 0) & gps_ok[ks])] - (k0 + 1)
        loop_refs = []  # per baro update: run 0's damping loop (arrays of the update, never written after)
        n_stat = 0
        j_done = 0
        for j in events.tolist():
            vc.propagate_steps(accel[j_done:j + 1], dt_s)
            j_done = j + 1
            k = k0 + 1 + j
            jb = baro.get(k)
            jg = gps.get(k)
            stat = k % stats_div == 0
            if opt is not None:
                opt.advance(accel_err[j_opt:j + 1])
                j_opt = j + 1
            if jb is not None:
                vc.baro_update(baro_el[jb], baro_dt_s, bool(gps_ok[k]))
                loop_refs.append((vc.baro_innov_m, vc.c1_eff, vc.c2_eff, vc.c3_eff))
                if opt is not None:
                    opt.baro_update(baro_alt[:, jb] - alt_true[k])
            if jg is not None:
                vc.gps_update(gps_alt_el[jg], None if gps_vz_el is None else gps_vz_el[jg])
                if opt is not None:
                    opt.gps_update(gps_alt[:, jg] - alt_true[k], gps_vz[:, jg] - vz_true[k] if use_gps_vel else None)
            if trace:
                # a batch's gains are (N,) arrays: run 0's of the linear rows, (4, rows) per update
                gains.extend(np.array(g)[:, linear_el] for g in trace)
                trace.clear()
            if stat:
                raw[0, n_stat] = vc.alt_m
                raw[1, n_stat] = vc.vz_up_mps
                raw[2, n_stat], raw[3, n_stat] = vc.output_var()  # alt and vz variances, one propagation
                if opt is not None:
                    raw_opt[0, n_stat] = opt.eh
                    raw_opt[1, n_stat] = opt.ev
                    std_opt[0, n_stat] = opt.alt_std_m
                    std_opt[1, n_stat] = opt.vz_std_mps
                n_stat += 1
        vc.propagate_steps(accel[j_done:], dt_s)
        if opt is not None:
            opt.advance(accel_err[j_opt:])
        if loop_refs:
            for q in range(4):
                # (updates, rows·runs) stacked contiguously, then run 0's columns
                loop_run0[:, n_baro:n_baro + len(loop_refs), q] = np.stack(
                    [np.asarray(r[q]) for r in loop_refs]).take(run0, 1).T
        n_baro += kb.size
        if n_stat:
            ksr = rec_steps[rec:rec + n_stat]
            at = (slice(None, n_rows), slice(None), slice(rec, rec + n_stat))
            err_alt[at] = (raw[0, :n_stat, :n_main] - alt_true[ksr][:, None]).T.reshape(n_rows, runs, n_stat)
            err_vz[at] = (raw[1, :n_stat, :n_main] - vz_true[ksr][:, None]).T.reshape(n_rows, runs, n_stat)
            std_alt[at] = np.sqrt(raw[2, :n_stat, :n_main]).T.reshape(n_rows, runs, n_stat)
            std_vz[at] = np.sqrt(raw[3, :n_stat, :n_main]).T.reshape(n_rows, runs, n_stat)
            if opt is not None:
                err_alt[n_rows, :, rec:rec + n_stat] = raw_opt[0, :n_stat].T
                err_vz[n_rows, :, rec:rec + n_stat] = raw_opt[1, :n_stat].T
                std_alt[n_rows, :, rec:rec + n_stat] = std_opt[0, :n_stat]
                std_vz[n_rows, :, rec:rec + n_stat] = std_opt[1, :n_stat]
            rec += n_stat
        if progress is not None:
            progress(ks[-1] / n_steps)

    counters = {
        row.name: {key: int(np.sum(np.asarray(v)[r * runs:(r + 1) * runs])) for key, v in vc.counts.items()}
        for r, row in enumerate(my_rows)
    }
    names = tuple(row.name for row in my_rows)
    exact_var: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if opt is not None:
        names = (*names, OPTIMUM_ROW)
        # the optimum's own P is the exact covariance of its errors (the filter of the true model)
        exact_var[OPTIMUM_ROW] = (std_alt[n_rows, 0] ** 2, std_vz[n_rows, 0] ** 2)
    if gains and model is not None:
        schedule = ex.Schedule(n_steps, baro_div, gps_div, stats_div, gps_ok, use_gps_vel)
        var_h, var_v = ex.closed_loop_covariance(list(np.asarray(gains).transpose(0, 2, 1)), model, schedule)
        for i, r in enumerate(linear):
            exact_var[scen.rows[r].name] = (var_h[i], var_v[i])
    return StudyResult(
        scenario=scen,
        names=names,
        t_s=t_imu[rec_steps],
        alt_true_m=alt_true[rec_steps],
        vz_true_mps=vz_true[rec_steps],
        err_alt_m=err_alt,
        err_vz_mps=err_vz,
        alt_std_m=std_alt,
        vz_std_mps=std_vz,
        baro_t_s=t_imu[baro_steps],
        baro_err_run0_m=baro_err_run0,
        loop_run0=loop_run0,
        counters=counters,
        exact_var=exact_var,
        exact_note=problem,
        wall_s=time.perf_counter() - started,
    )
