"""A synthetic flight log from the simulators' error models (sim.errmodels), with known noise.

Trajectory: still on the ground for ``ground_s``, a climb to ``cruise_m``, then a smooth vertical
oscillation (so the baro and GPS see motion), level body (tilt 0). IMU at ``imu_hz``, baro at
``baro_hz``, GPS at ``gps_hz``; GPS vertical velocity down-positive, as the logs give it.
"""

from __future__ import annotations

import math

import numpy as np

from hilnav.logdata import LogData, Reference, merge
from hilnav.samples import FIX_3D, BaroSample, GpsFix, ImuSample
from sim.errmodels import BaroErrorModel, BaroErrors, GpsErrorModel, GpsErrors, ImuErrorModel, ImuErrors

G = 9.80665


def truth(t: np.ndarray, ground_s: float, cruise_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Altitude above the ground (m), vertical velocity up (m/s), acceleration up (m/s²)."""
    tau = np.clip(t - ground_s, 0.0, None)
    climb = 10.0
    # smooth climb (1 - cos) over `climb` s, then a 0.05 Hz oscillation of 2 m
    c = np.where(tau < climb, 0.5 * (1 - np.cos(np.pi * tau / climb)), 1.0)
    dc = np.where(tau < climb, 0.5 * np.pi / climb * np.sin(np.pi * tau / climb), 0.0)
    ddc = np.where(tau < climb, 0.5 * (np.pi / climb) ** 2 * np.cos(np.pi * tau / climb), 0.0)
    ddc = np.where(t < ground_s, 0.0, ddc)
    w = 2 * np.pi * 0.05
    osc = np.where(tau >= climb, 2.0 * np.sin(w * (tau - climb)), 0.0)
    dosc = np.where(tau >= climb, 2.0 * w * np.cos(w * (tau - climb)), 0.0)
    ddosc = np.where(tau >= climb, -2.0 * w * w * np.sin(w * (tau - climb)), 0.0)
    return cruise_m * c + osc, cruise_m * dc + dosc, cruise_m * ddc + ddosc


def synth_log(seed: int = 1, duration_s: float = 240.0, ground_s: float = 30.0, cruise_m: float = 10.0,
              imu: ImuErrors | None = None, baro: BaroErrors | None = None, gps: GpsErrors | None = None,
              imu_hz: float = 50.0, baro_hz: float = 10.0, gps_hz: float = 5.0, gps_alt0_m: float = 100.0,
              flight_accel_noise_mps2: float | None = None) -> LogData:
    """The log; ``flight_accel_noise_mps2`` replaces the accelerometer noise once airborne (vibration)."""
    rng = np.random.default_rng(seed)
    imu = imu or ImuErrors(accel_noise_mps2=0.05)
    baro = baro or BaroErrors(noise_m=0.1, bias_m=0.0)
    gps = gps or GpsErrors(alt_noise_m=0.3, vel_noise_mps=0.1)
    ti = np.arange(0.0, duration_s, 1.0 / imu_hz)
    _, _, a_up = truth(ti, ground_s, cruise_m)
    # body FRD, level: the specific force is -(g + a_up) along z
    f = np.zeros((ti.size, 3))
    f[:, 2] = -(G + a_up)
    acc, gyr = ImuErrorModel(imu, rng).apply(f, np.zeros((ti.size, 3)), 1.0 / imu_hz)
    if flight_accel_noise_mps2 is not None:
        air = ti >= ground_s
        acc[air, 2] = -(G + a_up[air]) + rng.normal(0.0, flight_accel_noise_mps2, int(np.sum(air)))
    tb = np.arange(0.5 / baro_hz, duration_s, 1.0 / baro_hz)
    hb, _, _ = truth(tb, ground_s, cruise_m)
    bm = BaroErrorModel(baro, rng).apply(hb, 1.0 / baro_hz)
    tg = np.arange(0.3 / gps_hz, duration_s, 1.0 / gps_hz)
    hg, vg, _ = truth(tg, ground_s, cruise_m)
    gm = GpsErrorModel(gps, rng)
    ga = gm.alt.apply(hg, 1.0 / gps_hz) + gps_alt0_m
    gv = gm.vz.apply(-vg, 1.0 / gps_hz)
    imu_s = [ImuSample(float(t), *map(float, a), *map(float, w)) for t, a, w in zip(ti, acc, gyr)]
    baro_s = [BaroSample(float(t), math.nan, math.nan, float(h)) for t, h in zip(tb, bm)]
    gps_s = [GpsFix(float(t), FIX_3D, 45.0, 7.0, float(h), 0.0, 0.0, float(v)) for t, h, v in zip(tg, ga, gv)]
    tr = np.arange(0.0, duration_s, 0.1)
    hr, vr, _ = truth(tr, ground_s, cruise_m)
    ref = Reference("truth", tr, hr + gps_alt0_m, -vr)
    return LogData("synthetic", "synthetic", merge(imu_s, baro_s, gps_s), ref)
