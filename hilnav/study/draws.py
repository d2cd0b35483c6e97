"""The random sensor errors of N Monte Carlo runs, from the simulators' error models (sim.errmodels).

The error models themselves (Table 1, SPEC §3) are the ones the device simulators use; this module
only gives each run its own models and generators, so that:

* every run has independent streams (one per sensor), spawned from the scenario seed: with iid
  sampling run ``i``'s draws depend only on (seed, i), never on the number of runs, so a 4-run test sees
  exactly the first four runs of a 100-run study;
* the study hands the same draws of a run to every compared row (common random numbers, SPEC §7);
* with a stratified design (:mod:`hilnav.study.strata`, the study's default) the per-run constants and
  the outage windows' principal noise directions form a Latin hypercube across the runs, each run's
  distribution unchanged; the accelerometer and baro white noise then come from streams of their own.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from hilnav.study.errors import SensorErrors
from hilnav.study.strata import N_CONSTANTS, Design, latin_hypercube, stratified_noise
from sim.errmodels import AxisErrorModel, BaroErrorModel, GpsErrorModel

# the independent streams of one run, in spawn order (appending keeps old draws; reordering changes them)
_STREAMS = ("initial", "accel", "baro", "gps")
# a stratified design's streams after them: the white noise outside the windows, then one per window
_DESIGN_STREAMS = ("accel_noise", "baro_noise")


class _Axes:
    """The runs' :class:`~sim.errmodels.AxisErrorModel` of one scalar axis as arrays (N,): each run
    draws from its own generator exactly what its model's ``apply`` would (the walk's steps, then the
    white noise), and the arithmetic is the model's, elementwise over the runs (the same IEEE operations
    in the same order per run, so the same bits: tests/study/test_study_draws.py). One numpy call per
    operation for all runs instead of one ``apply`` per run and block: the study draws 60 blocks of
    hundreds of runs."""

    def __init__(self, models: Sequence[AxisErrorModel]) -> None:
        self._rngs = [m.rng for m in models]
        self.noise_std = models[0].noise_std
        self.walk = models[0].bias_walk_per_rts
        self.bias = np.array([float(m.bias) for m in models])
        self.scale1 = np.array([1.0 + float(m.scale) for m in models])[:, None]  # the model's 1 + scale
        self._started = False

    def apply(self, truth: np.ndarray, dt_s: float) -> np.ndarray:
        """(N, n): every run's ``AxisErrorModel.apply(truth, dt_s)`` for the truth's samples (n,)."""
        n = truth.shape[0]
        if self.walk > 0.0:
            sd = self.walk * math.sqrt(max(dt_s, 0.0))
            steps = np.stack([rng.normal(0.0, sd, n) for rng in self._rngs])
            if not self._started and n > 0:
                steps[:, 0] = 0.0  # the first sample sees the initial bias
            bias = self.bias[:, None] + np.cumsum(steps, axis=1)
            self.bias = bias[:, -1].copy()
        else:
            bias = self.bias[:, None]
        self._started = self._started or n > 0
        out = truth * self.scale1 + bias
        if self.noise_std > 0.0:
            out += np.stack([rng.normal(0.0, self.noise_std, n) for rng in self._rngs])
        return out


class _Baros:
    """The runs' :class:`~sim.errmodels.BaroErrorModel` as arrays (N,), as :class:`_Axes` for the axis:
    the Gauss–Markov recursion steps all runs at once, sample by sample."""

    def __init__(self, models: Sequence[BaroErrorModel]) -> None:
        self._rngs = [m.rng for m in models]
        self.errors = models[0].errors
        self.bias_m = np.array([float(m.bias_m) for m in models])
        self.scale = np.array([float(m.scale) for m in models])[:, None]
        self._started = False

    def apply(self, alt_true_m: np.ndarray, dt_s: float) -> np.ndarray:
        """(N, n): every run's ``BaroErrorModel.apply(alt_true_m, dt_s)`` for the true altitudes (n,)."""
        e = self.errors
        p = math.exp(-max(dt_s, 0.0) / e.bias_tau_s)
        drive = e.bias_m * math.sqrt(1.0 - p * p)
        n = alt_true_m.shape[0]
        runs = len(self._rngs)
        kicks = (np.stack([rng.normal(0.0, 1.0, n) for rng in self._rngs], axis=1) if drive > 0.0
                 else np.zeros((n, runs)))
        bias = np.empty((n, runs))
        b = self.bias_m
        for k in range(n):
            if self._started or k > 0:
                b = p * b + drive * kicks[k]
            bias[k] = b
        self.bias_m = b
        self._started = self._started or n > 0
        out = alt_true_m + bias.T + self.scale * alt_true_m
        if e.noise_m > 0.0:
            out += np.stack([rng.normal(0.0, e.noise_m, n) for rng in self._rngs])
        return out


class RunDraws:
    """Sensor measurements of N runs, block by block along time; arrays are (N, n) for n samples.

    ``init_alt_err_m`` and ``init_vz_err_mps`` (N,) are the initial INS errors. ``design``: the
    stratified design (hilnav.study.strata.design); None draws every run iid. ``first`` and ``total``:
    these N runs are runs first .. first+N-1 of a study of ``total`` (default N) runs, drawn as there.
    """

    def __init__(self, errors: SensorErrors, seed: int, runs: int, design: Design | None = None,
                 first: int = 0, total: int | None = None) -> None:
        total = runs if total is None else total
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        if not 0 <= first <= total - runs:
            raise ValueError(f"runs {first}..{first + runs - 1} are not all within a study of {total} runs")
        self.errors = errors
        self.runs = runs
        self.design = design
        imu = errors.imu
        # the runs' own models draw their constants in the order of their streams; the draws along
        # time then run on all of them at once (_Axes, _Baros), from the same generators
        accel: list[AxisErrorModel] = []
        baro: list[BaroErrorModel] = []
        gps: list[GpsErrorModel] = []
        # under a design the white noise is drawn here (the models keep the biases and the baro's
        # Gauss–Markov drive), so that a window's noise can be drawn whole and stratified
        white = design is not None
        baro_errors = dataclasses.replace(errors.baro, noise_m=0.0) if white else errors.baro
        names = _STREAMS + (_DESIGN_STREAMS + tuple(f"window{w}" for w in range(len(design.windows)))
                            if design is not None else ())
        self._noise: list[tuple[np.random.Generator, np.random.Generator]] = []
        window_rngs: list[list[np.random.Generator]] = []
        init = np.empty((runs, 2))
        # run j's streams are the j-th child of the seed (what SeedSequence(seed).spawn gives), so that
        # runs first..first+runs-1 of a study split into parts draw what they draw in the whole batch
        children = [np.random.SeedSequence(seed, spawn_key=(j,)) for j in range(first, first + runs)]
        for i, child in enumerate(children):
            rng = dict(zip(names, (np.random.Generator(np.random.PCG64(s)) for s in child.spawn(len(names)))))
            init[i] = rng["initial"].standard_normal(2)
            # the vertical accelerometer axis of the IMU model
            accel.append(AxisErrorModel(
                rng["accel"], noise_std=0.0 if white else imu.accel_noise_mps2, bias_std=imu.accel_bias_mps2,
                bias_walk_per_rts=imu.accel_bias_walk_mps2_per_rts, scale_std=imu.accel_scale_std))
            baro.append(BaroErrorModel(baro_errors, rng["baro"]))
            gps.append(GpsErrorModel(errors.gps, rng["gps"]))
            if white:
                self._noise.append((rng["accel_noise"], rng["baro_noise"]))
                window_rngs.append([rng[n] for n in names[len(_STREAMS) + len(_DESIGN_STREAMS):]])
        #: per window: the stratified standardised noise of every run, accel (N, M·div) and baro (N, M)
        self._windows: list[tuple[int, np.ndarray, int, np.ndarray]] = []
        if design is not None:
            self._stratify(design, seed, init, window_rngs, first, total, accel, baro)
        self._accel = _Axes(accel)
        self._baro = _Baros(baro)
        self._gps_alt = _Axes([m.alt for m in gps])
        self._gps_vz = _Axes([m.vz for m in gps])
        self._n_accel = 0  # samples handed out so far (the windows are placed by sample index)
        self._n_baro = 0
        self.init_alt_err_m = errors.init_alt_sigma_m * init[:, 0]
        self.init_vz_err_mps = errors.init_vz_sigma_mps * init[:, 1]

    def _stratify(self, design: Design, seed: int, init: np.ndarray,
                  window_rngs: list[list[np.random.Generator]], first: int, total: int,
                  accel: list[AxisErrorModel], baro: list[BaroErrorModel]) -> None:
        """The Latin hypercube of the design over the runs (hilnav.study.strata): the four per-run
        constants replace the models' own draws of them, the window coordinates set each window's noise.
        The hypercube is the whole study's (``total`` runs); these runs take their rows of it."""
        xi = latin_hypercube(seed, total, design.dims)[first:first + self.runs]
        init[:] = xi[:, :2]
        e = self.errors
        for i in range(self.runs):
            # the same 1σ as the models' own draws (AxisErrorModel, BaroErrorModel), stratified
            accel[i].bias = np.array(e.imu.accel_bias_mps2 * xi[i, 2])
            baro[i].bias_m = np.array(e.baro.bias_m * xi[i, 3])
        col = N_CONSTANTS
        for w, basis in enumerate(design.windows):
            m = basis.components
            shape = (basis.periods, basis.baro_div + 1)
            noise = np.stack([stratified_noise(basis, window_rngs[i][w].standard_normal(shape), xi[i, col:col + m])
                              for i in range(self.runs)])
            col += m
            self._windows.append((basis.accel0, noise[:, :, :-1].reshape(self.runs, -1),
                                  basis.baro0, np.ascontiguousarray(noise[:, :, -1])))

    def _white(self, which: int, n: int) -> np.ndarray:
        """(N, n) standardised white noise of the next n samples of the accelerometer (0) or baro (1):
        each run's own stream, the stratified windows' noise where the samples fall in a window."""
        start = self._n_accel if which == 0 else self._n_baro
        out = np.stack([pair[which].standard_normal(n) for pair in self._noise])
        for accel0, accel_w, baro0, baro_w in self._windows:
            first, win = (accel0, accel_w) if which == 0 else (baro0, baro_w)
            lo, hi = max(start, first), min(start + n, first + win.shape[1])
            if lo < hi:
                out[:, lo - start:hi - start] = win[:, lo - first:hi - first]
        if which == 0:
            self._n_accel += n
        else:
            self._n_baro += n
        return out

    @property
    def accel_bias_mps2(self) -> np.ndarray:
        """The accelerometer bias of each run now (N,)."""
        return self._accel.bias.copy()

    def accel(self, f_up_true_mps2: np.ndarray, dt_s: float) -> np.ndarray:
        """Measured upward specific force of the next samples, from the truth's (n,), (N, n) m/s²."""
        out = self._accel.apply(f_up_true_mps2, dt_s)
        if self.design is not None:
            out += self.errors.imu.accel_noise_mps2 * self._white(0, out.shape[1])
        return out

    def baro(self, alt_true_m: np.ndarray, dt_s: float) -> np.ndarray:
        """Baro altitude h_T + B + S·h_T + v (SPEC eq. 1) of the next samples, (N, n) m."""
        out = self._baro.apply(alt_true_m, dt_s)
        if self.design is not None:
            out += self.errors.baro.noise_m * self._white(1, out.shape[1])
        return out

    def gps(self, alt_true_m: np.ndarray, vz_up_true_mps: np.ndarray,
            dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """GPS altitude (m) and vertical velocity up (m/s) of the next fixes, each (N, n).

        Both are drawn for every epoch, outages included, so that the draws of a run do not depend on
        the outage windows (the outage sweep stays paired across lengths).
        """
        # the altitude's draws of every run, then the velocity's: each run's generator gives them in
        # the models' order (one generator per run for both)
        return self._gps_alt.apply(alt_true_m, dt_s), self._gps_vz.apply(vz_up_true_mps, dt_s)
