"""What every importer delivers: hilnav samples in time order, the autopilot's estimate, the counts.

Real logs have irregular rates, gaps, duplicate and out-of-order timestamps and corrupt records.
:func:`tidy` is the one place that deals with them for imported logs: per stream it sorts by sample
time, drops exact-time duplicates and implausible or non-finite records, counts all of it (and the
gaps), then :func:`merge` interleaves the streams. hilnav's own recordings are *not* tidied: they
are replayed in the order the service fused them, which is what makes a replay bit-exact; their
irregularities are only counted (:func:`count_irregularities`).
"""

from __future__ import annotations

import itertools
import math
import operator
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hilnav.atmosphere import G0_MPS2
from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution

Sample = ImuSample | BaroSample | GpsFix

# at equal sample times the IMU step comes first, so a measurement meets an INS already at its time
SAMPLE_RANK = {ImuSample: 0, BaroSample: 1, GpsFix: 2}
_T = operator.attrgetter("t_s")

# plausibility limits (beyond any sensor's range: a record past them is corrupt, not a manoeuvre)
ACCEL_LIMIT_MPS2 = 16 * G0_MPS2 * 1.1  # MPU-6050 / ICM full scale ±16 g (RM 4.17) plus margin
GYRO_LIMIT_RADPS = math.radians(2000.0) * 1.1  # ±2000 °/s full scale (RM 4.19) plus margin
PRESSURE_RANGE_PA = (1000.0, 120000.0)  # MS5611 range 10–1200 mbar (DS)
ALT_RANGE_M = (-1000.0, 20000.0)
GAP_FACTOR = 5.0  # an interval longer than this many median intervals is a gap


@dataclass
class Reference:
    """The autopilot's own estimate (or the service's recorded output): a time series to compare."""

    name: str
    t_s: np.ndarray
    alt_m: np.ndarray  # AMSL
    vz_down_mps: np.ndarray
    max_gap_s: float = 1.0

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation at ``t_s``; NaN outside the series and across gaps > max_gap_s."""
        t = np.asarray(t_s, dtype=float)
        if self.t_s.size < 2:
            nan = np.full(t.shape, np.nan)
            return nan, nan.copy()
        alt = np.interp(t, self.t_s, self.alt_m, left=np.nan, right=np.nan)
        vz = np.interp(t, self.t_s, self.vz_down_mps, left=np.nan, right=np.nan)
        i = np.clip(np.searchsorted(self.t_s, t), 1, self.t_s.size - 1)
        bad = (self.t_s[i] - self.t_s[i - 1]) > self.max_gap_s
        alt[bad] = np.nan
        vz[bad] = np.nan
        return alt, vz


@dataclass
class LogData:
    """One imported log: samples in the order to feed the estimator, and what was found on the way."""

    path: str
    format: str  # "hilnav" | "dataflash" | "ulog"
    samples: list[Sample]
    reference: Reference | None
    counters: dict[str, int] = field(default_factory=dict)
    rates_hz: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    # hilnav recordings: the service's solutions as recorded (each is the state right after the IMU
    # sample of its t_s), so that a replay can check that it reproduces them exactly
    recorded: list[NavSolution] = field(default_factory=list)

    @property
    def t0_s(self) -> float:
        """The log start: the first sample time (the origin of --from/--to and of --outage)."""
        return self.samples[0].t_s if self.samples else 0.0

    @property
    def t_end_s(self) -> float:
        return self.samples[-1].t_s if self.samples else 0.0

    @property
    def first_fix_t_s(self) -> float | None:
        """Time of the first valid GPS fix, or None."""
        return next((s.t_s for s in self.samples if isinstance(s, GpsFix) and s.valid), None)


def _plausible_imu(s: ImuSample) -> bool:
    # written out (no generator: a third of the time tidy takes per IMU sample); a NaN or an infinity
    # fails the comparison, so it needs no isfinite of its own
    a, g = ACCEL_LIMIT_MPS2, GYRO_LIMIT_RADPS
    return (abs(s.ax_mps2) < a and abs(s.ay_mps2) < a and abs(s.az_mps2) < a
            and abs(s.gx_radps) < g and abs(s.gy_radps) < g and abs(s.gz_radps) < g)


def _plausible_baro(s: BaroSample) -> bool:
    if not (math.isfinite(s.alt_m) and ALT_RANGE_M[0] < s.alt_m < ALT_RANGE_M[1]):
        return False
    return not math.isfinite(s.pressure_pa) or PRESSURE_RANGE_PA[0] < s.pressure_pa < PRESSURE_RANGE_PA[1]


def _plausible_gps(s: GpsFix) -> bool:
    # an invalid fix is kept (it tells the estimator there is no fix); a "valid" one must be sane
    return not s.valid or ALT_RANGE_M[0] < s.alt_msl_m < ALT_RANGE_M[1]


_PLAUSIBLE: dict[type, Callable[[object], bool]] = {
    ImuSample: _plausible_imu,  # type: ignore[dict-item]
    BaroSample: _plausible_baro,  # type: ignore[dict-item]
    GpsFix: _plausible_gps,  # type: ignore[dict-item]
}


def _bump(counters: dict[str, int], key: str, n: int = 1) -> None:
    if n:
        counters[key] = counters.get(key, 0) + n


def sample_times(samples: Sequence[Sample]) -> np.ndarray:
    """The samples' times as an array (one C-level pass: no Python step per sample)."""
    return np.fromiter(map(_T, samples), dtype=float, count=len(samples))


def median_rate_hz(times: Sequence[float] | np.ndarray) -> float:
    """The median sample rate of a time series (NaN with fewer than two samples)."""
    if len(times) < 2:
        return math.nan
    dt = np.diff(np.asarray(times, dtype=float))
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else math.nan


def count_irregularities(name: str, times: Sequence[float] | np.ndarray, counters: dict[str, int]) -> None:
    """Count out-of-order and duplicate times and gaps of one stream as it stands (no change)."""
    if len(times) < 2:
        return
    dt = np.diff(np.asarray(times, dtype=float))
    _bump(counters, f"{name}_out_of_order", int(np.sum(dt < 0)))
    _bump(counters, f"{name}_duplicates", int(np.sum(dt == 0)))
    pos = dt[dt > 0]
    if pos.size:
        _bump(counters, f"{name}_gaps", int(np.sum(pos > GAP_FACTOR * np.median(pos))))


def tidy(name: str, samples: Iterable[Sample], counters: dict[str, int]) -> list[Sample]:
    """One stream in time order: non-finite times, implausible records and duplicates dropped.

    Counts ``<name>_nonfinite``, ``<name>_implausible``, ``<name>_out_of_order`` (times that went
    backwards in the log), ``<name>_duplicates`` (a time equal to the previous one: dropped, the
    estimator cannot use dt = 0) and ``<name>_gaps``.
    """
    return _tidy(name, samples, counters)[0]


def _tidy(name: str, samples: Iterable[Sample], counters: dict[str, int]) -> tuple[list[Sample], np.ndarray]:
    """:func:`tidy`, and the kept samples' times (for their rate)."""
    given = list(samples)
    isfinite = math.isfinite
    kinds = set(map(type, given))
    if len(kinds) == 1:  # one kind, as an importer's stream is: its test without a lookup per sample
        plausible = _PLAUSIBLE[kinds.pop()]
        kept = [s for s in given if isfinite(s.t_s) and plausible(s)]
    else:
        kept = [s for s in given if isfinite(s.t_s) and _PLAUSIBLE[type(s)](s)]
    if len(kept) < len(given):  # the rare case: what was dropped, by reason
        nonfinite = sum(1 for s in given if not isfinite(s.t_s))
        _bump(counters, f"{name}_nonfinite", nonfinite)
        _bump(counters, f"{name}_implausible", len(given) - len(kept) - nonfinite)
    t = sample_times(kept)
    out_of_order = int(np.count_nonzero(np.diff(t) < 0))
    if out_of_order:
        _bump(counters, f"{name}_out_of_order", out_of_order)
        kept.sort(key=_T)  # stable: equal times keep their log order
        t = sample_times(kept)
    dup = np.flatnonzero(np.diff(t) == 0) + 1  # each a repeat of the time before it
    if dup.size:
        _bump(counters, f"{name}_duplicates", dup.size)
        keep = np.ones(t.size, dtype=bool)
        keep[dup] = False
        kept = list(itertools.compress(kept, keep.tolist()))
        t = t[keep]
    if t.size > 2:
        dt = np.diff(t)
        _bump(counters, f"{name}_gaps", int(np.sum(dt > GAP_FACTOR * np.median(dt))))
    counters[f"{name}_samples"] = len(kept)
    return kept, t


def merge(*streams: Sequence[Sample]) -> list[Sample]:
    """Interleave time-ordered streams, each of one kind of sample, by sample time (IMU before baro
    before GPS at equal times)."""
    # laid end to end in rank order, a stable sort by time alone puts equal times in rank order, and
    # timsort merges the ordered runs in linear time (a (time, rank) key costs a tuple per sample)
    ordered = sorted((st for st in streams if st), key=lambda st: SAMPLE_RANK[type(st[0])])
    allsamples = [s for st in ordered for s in st]
    allsamples.sort(key=_T)
    return allsamples


__all__ = [
    "SAMPLE_RANK",
    "LogData",
    "Reference",
    "Sample",
    "count_irregularities",
    "median_rate_hz",
    "merge",
    "sample_times",
    "tidy",
]


def tidy_streams(imu: Iterable[Sample], baro: Iterable[Sample], gps: Iterable[Sample],
                 counters: dict[str, int]) -> tuple[list[Sample], list[Sample], list[Sample], dict[str, float]]:
    """:func:`tidy` of the three streams of an importer, and their median rates (Hz)."""
    out = {name: _tidy(name, stream, counters) for name, stream in (("imu", imu), ("baro", baro), ("gps", gps))}
    rates = {name: median_rate_hz(t) for name, (_, t) in out.items()}
    return out["imu"][0], out["baro"][0], out["gps"][0], rates

