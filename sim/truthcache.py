"""A tabulated view of a truth world's IMU truth, for running the simulators in real time.

:meth:`sim.world.TruthWorld.imu_truth` is exact and vectorised, but each call costs milliseconds of
fixed overhead and several µs per instant, and the register-level MPU-6050 asks for a handful of
instants at every FIFO access. :class:`TabulatedImuTruth` evaluates the world once per ``chunk_s`` on a
``grid_s`` grid (each chunk in one go; :meth:`TabulatedImuTruth.prefetch` lets the service compute the
next one in its spare time) and interpolates linearly in between: on the smooth trajectories of
sim.world (accelerations smoothed over >= 1 s) the interpolation error at the 4 ms grid is below
1e-5 m/s² (tests/sim/test_truthcache.py), far under any sensor's noise and quantisation (a 16 g range
LSB is 4.8e-3 m/s²). Everything else is passed through.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: the table's step: 4 ms (the IMU's 200 Hz samples fall between its points; see the module doc)
GRID_S = 0.004


class TabulatedImuTruth:
    """Wraps a world; ``imu_truth(t)`` from a table, other attributes from the world itself."""

    def __init__(self, world: Any, grid_s: float = GRID_S, chunk_s: float = 1.0) -> None:
        if grid_s <= 0 or chunk_s < 10 * grid_s:
            raise ValueError("grid_s must be > 0 and chunk_s at least 10 grid steps")
        self._world = world
        self._grid_s = grid_s
        self._per_chunk = round(chunk_s / grid_s)
        self._chunks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.chunks_computed = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def _chunk(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        c = self._chunks.get(k)
        if c is None:
            n = self._per_chunk
            t = (k * n + np.arange(n + 1)) * self._grid_s  # one point of overlap with the next chunk
            f, w = self._world.imu_truth(t)
            c = (np.asarray(f, dtype=float), np.asarray(w, dtype=float))
            self._chunks[k] = c
            self.chunks_computed += 1
            for old in [j for j in self._chunks if j < k - 1]:  # keep memory flat: only recent chunks
                del self._chunks[old]
        return c

    def prefetch(self, t_s: float) -> None:
        """Have the chunk holding ``t_s`` computed now (the caller's spare time), not when it is asked."""
        if math.isfinite(t_s):
            self._chunk(math.floor(t_s / self._grid_s) // self._per_chunk)

    def imu_truth(self, t_s: Any) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        f_out = np.empty((t.size, 3))
        w_out = np.empty((t.size, 3))
        x = t / self._grid_s
        idx = np.floor(x).astype(np.int64)
        frac = (x - idx)[:, None]
        chunk = np.floor_divide(idx, self._per_chunk)
        k0 = int(chunk[0])
        if int(chunk[-1]) == k0 and (t.size < 3 or bool(np.all(chunk == k0))):  # the usual case: one chunk
            f, w = self._chunk(k0)
            i = idx - k0 * self._per_chunk
            return f[i] + frac * (f[i + 1] - f[i]), w[i] + frac * (w[i + 1] - w[i])
        for k in np.unique(chunk):
            sel = chunk == k
            f, w = self._chunk(int(k))
            i = idx[sel] - int(k) * self._per_chunk
            fr = frac[sel]
            f_out[sel] = f[i] + fr * (f[i + 1] - f[i])
            w_out[sel] = w[i] + fr * (w[i + 1] - w[i])
        return f_out, w_out


def max_interpolation_error(world: Any, t0_s: float, t1_s: float, grid_s: float = GRID_S) -> float:
    """Largest |tabulated - exact| specific force over random instants in [t0, t1] (for tests)."""
    tab = TabulatedImuTruth(world, grid_s)
    t = np.linspace(t0_s, t1_s, 997) + grid_s * 0.37
    f_tab, _ = tab.imu_truth(t)
    f_ex, _ = world.imu_truth(t)
    return float(np.max(np.abs(f_tab - np.asarray(f_ex)))) if math.isfinite(t0_s) else math.nan


class PositionVelocity:
    """The part of a TruthState a GPS receiver model needs (lat, lon, alt, NED velocity)."""

    __slots__ = ("alt_msl_m", "lat_deg", "lon_deg", "t_s", "vel_ned_mps")

    def __init__(self, t_s: float, lat_deg: float, lon_deg: float, alt_msl_m: float, vel_ned_mps: np.ndarray) -> None:
        self.t_s = t_s
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_msl_m = alt_msl_m
        self.vel_ned_mps = vel_ned_mps

    @property
    def vz_down_mps(self) -> float:
        return float(self.vel_ned_mps[2])


class BatchedEpochTruth:
    """``state(t)`` for a receiver that asks at regular epochs: on a miss, the world's vectorised
    kinematics is evaluated for the next ``batch`` epochs at once (exact values, no interpolation)."""

    def __init__(self, world: Any, epoch_s: float = 0.1, batch: int = 100) -> None:
        self._world = world
        self._epoch_s = epoch_s
        self._batch = batch
        self._cache: dict[int, PositionVelocity] = {}
        self.batches_computed = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def state(self, t_s: float) -> PositionVelocity:
        key = round(t_s * 1e6)
        s = self._cache.get(key)
        if s is not None:
            return s
        t = t_s + self._epoch_s * np.arange(self._batch)
        k = self._world.kinematics(t)
        self._cache = {}
        for i, ti in enumerate(t):
            self._cache[round(ti * 1e6)] = PositionVelocity(
                float(ti), math.degrees(float(k["lat_rad"][i])), math.degrees(float(k["lon_rad"][i])),
                float(k["alt_msl_m"][i]), np.array(k["vel_ned_mps"][i]))
        self.batches_computed += 1
        return self._cache[key]
