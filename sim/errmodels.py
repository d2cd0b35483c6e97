"""Sensor error models shared by the device simulators and the 1-D Monte Carlo study.

Constructors::

    AxisErrorModel(rng, *, noise_std=0.0, bias_std=0.0, bias_walk_per_rts=0.0, scale_std=0.0, shape=())
    ImuErrorModel(errors: ImuErrors, rng)                 # .accel, .gyro: AxisErrorModel, shape (3,)
    BaroErrorModel(errors: BaroErrors, rng, shape=())     # SPEC section 3, in metres of altitude
    GpsErrorModel(errors: GpsErrors, rng, shape=())       # .alt, .vz (shape), .horiz, .vel_ne (shape+(2,))

Settings (frozen, TOML-loadable with ``hilnav.configload.from_mapping``), Table 1 defaults where
Table 1 gives a value (SPEC section 7)::

    ImuErrors(accel_noise_mps2=0.05, accel_bias_mps2=1e-4, accel_bias_walk_mps2_per_rts=0.0,
              accel_scale_std=0.0, gyro_noise_radps=8.7e-4, gyro_bias_radps=5e-4,
              gyro_bias_walk_radps_per_rts=0.0, gyro_scale_std=0.0)
    BaroErrors(noise_m=1.0, bias_m=0.05, bias_tau_s=300.0, scale_std=0.0)
    GpsErrors(alt_noise_m=0.05, alt_bias_m=1e-4, vel_noise_mps=1e-3, vel_bias_mps=1e-5,
              horiz_noise_m=0.05, horiz_bias_m=1e-4)

Array convention: a model is built for a ``shape`` (one sensor axis: ``()``; a triad: ``(3,)``; a
batch of Monte Carlo runs: ``(n_runs,)``). ``apply(truth, dt_s)`` accepts either one sample
(``truth.shape == shape``) or a series with time first (``truth.shape == (n,) + shape``), samples
``dt_s`` apart, and returns the measurement of the same shape. The model keeps its state (bias,
Gauss-Markov state) between calls, so a series fed in pieces has the same statistics as one fed
at once (the draws are taken in a different order, so not the same numbers).
Biases and scale factors are drawn once, at construction, from the ``rng`` given; every later draw
comes from the same generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def _nonnegative(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"{type(obj).__name__}.{f.name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class ImuErrors:
    """Accelerometer and gyro errors per axis. Noise is the 1-sigma of one output sample.

    Table 1 gives the accelerometer values; it gives nothing for the gyro, whose defaults are the
    MPU-6050 product specification's rate noise density (0.005 deg/s/sqrt(Hz)) over ~100 Hz and a
    residual bias after a start-up calibration of about 0.03 deg/s.
    """

    accel_noise_mps2: float = 0.05
    accel_bias_mps2: float = 1e-4
    accel_bias_walk_mps2_per_rts: float = 0.0
    accel_scale_std: float = 0.0
    gyro_noise_radps: float = 8.7e-4
    gyro_bias_radps: float = 5e-4
    gyro_bias_walk_radps_per_rts: float = 0.0
    gyro_scale_std: float = 0.0
    #: the airframe's vibration while the motors run (white, 1σ per sample per axis, on top of the noise);
    #: a vehicle on the ground with its motors stopped shows only the chip's own noise
    vibration_mps2: float = 0.0

    def __post_init__(self) -> None:
        _nonnegative(self)


@dataclass(frozen=True)
class BaroErrors:
    """Baro-altimeter error, SPEC eq. 1: ``h_B = h_T + B + S*h_T + v``.

    noise_m: sigma of v per sample (Table 1: 1 m); bias_m: sigma of the first-order Gauss-Markov
    bias B (Table 1: 0.05 m); bias_tau_s: its correlation time (SPEC [A]: 300 s); scale_std: sigma
    of the random-constant scale factor S (SPEC [A]: 0).
    """

    noise_m: float = 1.0
    bias_m: float = 0.05
    bias_tau_s: float = 300.0
    scale_std: float = 0.0

    def __post_init__(self) -> None:
        _nonnegative(self)
        if self.bias_tau_s == 0.0:
            raise ValueError("BaroErrors.bias_tau_s must be > 0 (seconds of bias correlation)")


@dataclass(frozen=True)
class GpsErrors:
    """GPS errors (Table 1): position noise 0.05 m, bias 1e-4 m; velocity noise 1e-3 m/s, bias 1e-5 m/s.

    Table 1 does not split the position error by axis; the horizontal defaults repeat the vertical.
    """

    alt_noise_m: float = 0.05
    alt_bias_m: float = 1e-4
    vel_noise_mps: float = 1e-3
    vel_bias_mps: float = 1e-5
    horiz_noise_m: float = 0.05
    horiz_bias_m: float = 1e-4

    def __post_init__(self) -> None:
        _nonnegative(self)


@dataclass(frozen=True)
class BoardImuErrors(ImuErrors):
    """A real board of hilnav's hardware class, as the service's simulator runs it by default (its
    ``[sim.errors.imu]``): the in-flight accelerometer noise identified on the flight corpus, 0.3 m/s² per
    sample at 50 Hz (hilnav's ``[nav]`` default), is the same PSD as 0.6 m/s² per sample at the
    simulated MPU's 200 Hz: that is the airframe's vibration with the motors running
    (``vibration_mps2``). On the ground with the motors stopped only the chip's own noise is left: the
    MPU-6050's 400 µg/√Hz (product specification 6.2) over the ~100 Hz the driver's DLPF passes, 0.04
    m/s² per sample, well inside the alignment's stillness test (|f| within ±0.5 m/s²).
    The base class keeps Table 1's values, which the Monte Carlo study uses."""

    accel_noise_mps2: float = 0.04
    vibration_mps2: float = 0.6


@dataclass(frozen=True)
class BoardBaroErrors(BaroErrors):
    """The board's MS5611 (the corpus: 0.11 m per sample, a bias against GPS of 0.5 m over 30 s)."""

    noise_m: float = 0.11
    bias_m: float = 0.5
    bias_tau_s: float = 30.0


@dataclass(frozen=True)
class BoardGpsErrors(GpsErrors):
    """A consumer receiver: 0.3 m of white altitude noise (the corpus's fix-to-fix is 0.02-0.5 m, median
    0.1; its wander over minutes, which hilnav's [nav] default of 0.8 m accounts for, is not modelled
    here: this model is white) and 0.15 m/s."""

    alt_noise_m: float = 0.3
    vel_noise_mps: float = 0.15


def _series(truth: ArrayLike, shape: tuple[int, ...], who: str) -> tuple[FloatArray, bool]:
    """``truth`` as float array with a leading time axis, and whether it came as one sample."""
    x = np.asarray(truth, dtype=float)
    if x.shape == shape:
        return x[np.newaxis, ...], True
    if x.ndim == len(shape) + 1 and x.shape[1:] == shape:
        return x, False
    raise ValueError(f"{who}: expected an array of shape {shape} or (n,)+{shape}, got {x.shape}")


class AxisErrorModel:
    """White noise + bias (random constant, optional random walk) + scale factor, per element.

    ``measured = truth * (1 + scale) + bias_k + noise_k``; the random walk moves the bias by
    ``bias_walk_per_rts * sqrt(dt)`` per sample, before the sample is formed.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        noise_std: float = 0.0,
        bias_std: float = 0.0,
        bias_walk_per_rts: float = 0.0,
        scale_std: float = 0.0,
        shape: tuple[int, ...] = (),
    ) -> None:
        for name, v in (("noise_std", noise_std), ("bias_std", bias_std),
                        ("bias_walk_per_rts", bias_walk_per_rts), ("scale_std", scale_std)):
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"AxisErrorModel: {name} must be a finite number >= 0, got {v!r}")
        self.rng = rng
        self.shape = tuple(shape)
        self.noise_std = float(noise_std)
        self.bias_walk_per_rts = float(bias_walk_per_rts)
        self.bias: FloatArray = rng.normal(0.0, bias_std, self.shape) if bias_std else np.zeros(self.shape)
        self.scale: FloatArray = rng.normal(0.0, scale_std, self.shape) if scale_std else np.zeros(self.shape)
        self._started = False

    def apply(self, truth: ArrayLike, dt_s: float) -> FloatArray:
        if self.bias_walk_per_rts == 0.0 and (
                (type(truth) is float and not self.shape)
                or (type(truth) is np.ndarray and truth.shape == self.shape and truth.dtype == np.float64)):
            # one sample, no time axis (a GPS epoch's altitude, position, velocity): the same draws as
            # below without building and unpacking a series of one
            self._started = True
            if not self.shape:  # plain floats: the same IEEE operations as NumPy's on 0-d arrays, far cheaper
                one_f = truth * (1.0 + float(self.scale)) + float(self.bias)
                return one_f + self.rng.normal(0.0, self.noise_std) if self.noise_std > 0.0 else one_f
            one = truth * (1.0 + self.scale) + self.bias
            return one + self.rng.normal(0.0, self.noise_std, self.shape) if self.noise_std > 0.0 else one
        x, single = _series(truth, self.shape, "AxisErrorModel.apply")
        n = x.shape[0]
        if self.bias_walk_per_rts > 0.0:
            steps = self.rng.normal(0.0, self.bias_walk_per_rts * math.sqrt(max(dt_s, 0.0)), x.shape)
            if not self._started and n > 0:
                steps[0] = 0.0  # the first sample sees the initial bias
            bias = self.bias + np.cumsum(steps, axis=0)
            self.bias = bias[-1].copy()
        else:
            bias = np.broadcast_to(self.bias, x.shape)
        self._started = self._started or n > 0
        out = x * (1.0 + self.scale) + bias
        if self.noise_std > 0.0:
            out = out + self.rng.normal(0.0, self.noise_std, x.shape)
        return out[0] if single else out


class ImuErrorModel:
    """Accelerometer and gyro triads (body axes), errors drawn from one generator: accel first."""

    def __init__(self, errors: ImuErrors, rng: np.random.Generator) -> None:
        self.errors = errors
        self.accel = AxisErrorModel(
            rng, noise_std=errors.accel_noise_mps2, bias_std=errors.accel_bias_mps2,
            bias_walk_per_rts=errors.accel_bias_walk_mps2_per_rts, scale_std=errors.accel_scale_std,
            shape=(3,),
        )
        self.gyro = AxisErrorModel(
            rng, noise_std=errors.gyro_noise_radps, bias_std=errors.gyro_bias_radps,
            bias_walk_per_rts=errors.gyro_bias_walk_radps_per_rts, scale_std=errors.gyro_scale_std,
            shape=(3,),
        )

    def apply(self, accel: ArrayLike, gyro: ArrayLike, dt_s: float) -> tuple[FloatArray, FloatArray]:
        return self.accel.apply(accel, dt_s), self.gyro.apply(gyro, dt_s)


class BaroErrorModel:
    """SPEC section 3: ``h_B = h_T + B + S*h_T + v`` with B first-order Gauss-Markov.

    Discrete form over a step T: ``B[k+1] = p*B[k] + sigma_B*sqrt(1-p^2)*n[k]``, ``p = exp(-T/tau)``,
    ``B[0] ~ N(0, sigma_B^2)``, so B is stationary with variance sigma_B^2 whatever T is. The
    first sample sees B[0]; each later one first advances B by its ``dt_s``.
    """

    def __init__(self, errors: BaroErrors, rng: np.random.Generator, shape: tuple[int, ...] = ()) -> None:
        self.errors = errors
        self.rng = rng
        self.shape = tuple(shape)
        self.bias_m: FloatArray = (
            rng.normal(0.0, errors.bias_m, self.shape) if errors.bias_m else np.zeros(self.shape)
        )
        self.scale: FloatArray = (
            rng.normal(0.0, errors.scale_std, self.shape) if errors.scale_std else np.zeros(self.shape)
        )
        self._started = False

    def apply(self, alt_true_m: ArrayLike, dt_s: float) -> FloatArray:
        e = self.errors
        p = math.exp(-max(dt_s, 0.0) / e.bias_tau_s)
        drive = e.bias_m * math.sqrt(1.0 - p * p)
        if type(alt_true_m) is float and not self.shape:
            return self._apply_one(alt_true_m, p, drive)
        h, single = _series(alt_true_m, self.shape, "BaroErrorModel.apply")
        n = h.shape[0]
        kicks = self.rng.normal(0.0, 1.0, h.shape) if drive > 0.0 else np.zeros(h.shape)
        bias = np.empty(h.shape)
        b = self.bias_m
        if not self.shape:  # one axis (the Monte Carlo runs): the same recursion on plain floats, faster
            bf = float(b)
            out_b = bias.reshape(-1)
            for k, kick in enumerate(kicks.tolist()):
                if self._started or k > 0:
                    bf = p * bf + drive * kick
                out_b[k] = bf
            self.bias_m = np.array(bf, dtype=float)
        else:
            for k in range(n):
                if self._started or k > 0:
                    b = p * b + drive * kicks[k]
                bias[k] = b
            self.bias_m = np.array(b, dtype=float)
        self._started = self._started or n > 0
        out = h + bias + self.scale * h
        if e.noise_m > 0.0:
            out = out + self.rng.normal(0.0, e.noise_m, h.shape)
        return out[0] if single else out

    def _apply_one(self, h: float, p: float, drive: float) -> FloatArray:
        """:meth:`apply` for one altitude in plain floats (the simulated chip converts one at a time):
        the same draws from the generator in the same order, so the same values."""
        kick = self.rng.normal(0.0, 1.0) if drive > 0.0 else 0.0
        b = float(self.bias_m)
        if self._started:
            b = p * b + drive * kick
        self._started = True
        self.bias_m = np.array(b, dtype=float)
        out = h + b + float(self.scale) * h
        if self.errors.noise_m > 0.0:
            out += self.rng.normal(0.0, self.errors.noise_m)
        return np.float64(out)  # type: ignore[return-value]


class GpsErrorModel:
    """GPS altitude, vertical velocity, horizontal position (N, E metres) and velocity errors."""

    def __init__(self, errors: GpsErrors, rng: np.random.Generator, shape: tuple[int, ...] = ()) -> None:
        self.errors = errors
        shape = tuple(shape)
        self.alt = AxisErrorModel(rng, noise_std=errors.alt_noise_m, bias_std=errors.alt_bias_m, shape=shape)
        self.vz = AxisErrorModel(
            rng, noise_std=errors.vel_noise_mps, bias_std=errors.vel_bias_mps, shape=shape
        )
        self.horiz = AxisErrorModel(
            rng, noise_std=errors.horiz_noise_m, bias_std=errors.horiz_bias_m, shape=(*shape, 2)
        )
        self.vel_ne = AxisErrorModel(
            rng, noise_std=errors.vel_noise_mps, bias_std=errors.vel_bias_mps, shape=(*shape, 2)
        )
