"""The Monte Carlo scenario of SPEC §7: truth profile, sensor rates, outage windows and the rows to compare.

Everything is a frozen dataclass whose defaults reproduce SPEC §7, loaded from a TOML scenario file with
:func:`hilnav.configload.from_mapping` (so a bad key or value is refused with the key and the file named).
The TOML layout::

    runs = 100
    seed = 1
    sampling = "stratified"   # or "iid" (hilnav.study.strata)
    outages = [[150.0, 210.0], [420.0, 480.0]]
    [profile]          # Profile
    [rates]            # Rates
    [errors]           # hilnav.study.draws.SensorErrors: the truth's errors (Table 1), init_*_sigma
    [errors.imu]       # sim.errmodels.ImuErrors (only the accelerometer fields matter in 1-D)
    [errors.baro]      # sim.errmodels.BaroErrors (SPEC §3)
    [errors.gps]       # sim.errmodels.GpsErrors
    [nav]              # NavConfig fields shared by every row (the filter's own settings)
    [[rows]]           # one compared configuration: a name and any NavConfig fields over [nav]
    name = "sinh"
    mode = "sinh"

Without ``[[rows]]`` the rows are the default ones (:data:`DEFAULT_MODES`, the designed loop and the
paper's published outage set) over ``[nav]``. The filter's noise model (``[nav]``) and the truth's
(``[errors]``) are separate keys, but the filter is told the truth: every ``[nav]`` noise key that the
scenario does not set is taken from ``[errors]`` and ``[rates]`` (:func:`truth_nav_fields`, issue 14),
so ``--set errors.baro.noise_m=2`` changes both. A scenario that sets a ``[nav]`` noise key to
something else studies a mismatched filter on purpose, and :func:`model_mismatch` lists it (the table
prints the list).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilnav.configload import ConfigError, dumps_toml, from_mapping, read_toml, to_mapping
from hilnav.nav.config import NavConfig
from hilnav.nav.design import resolve_gains
from hilnav.presets import PAPER
from hilnav.study.errors import SensorErrors
from hilnav.study.strata import SAMPLINGS

#: SPEC §7 profile: vertical-acceleration pulses (start s, length s, m/s²), a Fig. 3 analogue
SPEC_PULSES: tuple[tuple[float, float, float], ...] = (
    (60.0, 4.0, 1.5),
    (100.0, 4.0, -1.5),
    (160.0, 4.0, -2.5),
    (190.0, 4.0, 2.5),
    (250.0, 3.0, 3.0),
    (262.0, 3.0, -3.0),
    (330.0, 4.0, -1.5),
    (370.0, 4.0, 1.5),
    (430.0, 2.0, 4.0),
    (436.0, 2.0, -4.0),
    (480.0, 4.0, 3.0),
    (500.0, 4.0, -3.0),
)

#: SPEC §7 GPS outage windows (start s, end s), each covering a manoeuvre
SPEC_OUTAGES: tuple[tuple[float, float], ...] = ((150.0, 210.0), (420.0, 480.0))

#: the rows compared by default (SPEC §6 table of modes)
DEFAULT_MODES: tuple[str, ...] = ("constant", "tanh", "sinh", "kalman")
#: beside them by default: the paper's constant loop with gains designed from the noise model (issue 8)
DESIGNED_ROW = ("constant-designed", {"mode": "constant", "gain_source": "noise"})
#: beside the Dmax-rule rows: sinh with the paper's published simulation outage set (SPEC §4 table,
#: C1KF = 0.017, C2KF = 2e-4), which the Dmax rule at 2 m only approximates (0.0165 / 1.72e-4)
PAPER_KF_ROW = ("sinh-paper-kf", {"mode": "sinh", "c1_kf": 0.017, "c2_kf": 2e-4})
DEFAULT_REFERENCE = "constant"
#: the name of the exact optimum's row (hilnav.study.exact.OptimalFilter), added after the rows
OPTIMUM_ROW = "optimum"


@dataclass(frozen=True, slots=True)
class Profile:
    """A one-dimensional truth: acceleration pulses smoothed by a centred moving average (SPEC §7)."""

    duration_s: float = 600.0
    alt0_m: float = 500.0
    vz_up0_mps: float = 0.0
    lat_deg: float = 45.0
    #: width of the centred moving average applied to the pulses (1 s in SPEC §7); it makes the
    #: acceleration continuous, so the truth below is exact at any instant
    smooth_s: float = 1.0
    pulses: tuple[tuple[float, float, float], ...] = SPEC_PULSES

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"profile.duration_s must be > 0 s, got {self.duration_s}")
        if not self.smooth_s > 0:
            raise ValueError(f"profile.smooth_s must be > 0 s (a moving-average width), got {self.smooth_s}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"profile.lat_deg must be within [-90, 90], got {self.lat_deg}")
        for i, (start_s, length_s, _accel) in enumerate(self.pulses):
            if length_s <= 0 or start_s < 0:
                raise ValueError(
                    f"profile.pulses[{i}] = {self.pulses[i]}: need start >= 0 s and length > 0 s "
                    "(each pulse is [start_s, length_s, accel_mps2])"
                )

    def _ramp_sum(self, t_s: np.ndarray, power: int) -> np.ndarray:
        """Σ over pulses of the smoothed pulse integrated ``power - 1`` times, from -infinity.

        A box pulse of height A on [s, e] averaged over a centred window W is
        A/W·[r(t-s+W/2) - r(t-s-W/2) - r(t-e+W/2) + r(t-e-W/2)] with r(x) = max(x, 0); integrating it
        n times replaces r by max(x, 0)^(n+1)/(n+1)!, which gives velocity and altitude in closed form.
        """
        w = self.smooth_s
        t = np.asarray(t_s, dtype=float)
        out = np.zeros_like(t)
        fact = math.factorial(power)
        for start_s, length_s, accel in self.pulses:
            end_s = start_s + length_s
            for corner, sign in ((start_s - w / 2, 1.0), (start_s + w / 2, -1.0),
                                 (end_s - w / 2, -1.0), (end_s + w / 2, 1.0)):
                # a corner's term only at the times after it: before, it is ±0.0, and out + ±0.0 is out
                # (out is never -0.0: it starts at +0.0, and a sum that cancels exactly rounds to +0.0), so
                # the same bits as max(t - corner, 0) on every time, for a fraction of the work
                after = t > corner
                out[after] += sign * accel / w * (t[after] - corner) ** power / fact
        return out

    def truth(self, t_s: np.ndarray | Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact (alt_m, vz_up_mps, accel_up_mps2) of the truth at times ``t_s`` (s from the start).

        The kinematic acceleration excludes gravity. Shapes follow ``t_s``.
        """
        t = np.asarray(t_s, dtype=float)
        zero = np.zeros(1)
        a = self._ramp_sum(t, 1)
        v_off = float(self._ramp_sum(zero, 2)[0])
        h_off = float(self._ramp_sum(zero, 3)[0])
        v = self.vz_up0_mps + self._ramp_sum(t, 2) - v_off
        h = self.alt0_m + self.vz_up0_mps * t + self._ramp_sum(t, 3) - h_off - v_off * t
        return h, v, a


@dataclass(frozen=True, slots=True)
class Rates:
    """Sensor and statistics rates (SPEC §7 [A]: IMU 100 Hz, baro 10 Hz, GPS 10 Hz, statistics 10 Hz)."""

    imu_hz: float = 100.0
    baro_hz: float = 10.0
    gps_hz: float = 10.0
    #: errors are sampled at this rate, after the updates of that instant (SPEC §7)
    stats_hz: float = 10.0
    #: feed the GPS vertical velocity to the filter (Table 1 gives its noise); false = altitude only
    gps_velocity: bool = True

    def __post_init__(self) -> None:
        if not self.imu_hz > 0:
            raise ValueError(f"rates.imu_hz must be > 0 Hz, got {self.imu_hz}")
        for name in ("baro_hz", "gps_hz", "stats_hz"):
            self.decimation(name)

    def decimation(self, name: str) -> int:
        """IMU steps between two events of rate ``name``; the rate must divide the IMU rate."""
        rate = float(getattr(self, name))
        if not rate > 0:
            raise ValueError(f"rates.{name} must be > 0 Hz, got {rate}")
        ratio = self.imu_hz / rate
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * ratio:
            raise ValueError(
                f"rates.{name} = {rate} Hz must divide rates.imu_hz = {self.imu_hz} Hz "
                "(every update happens at an IMU step)"
            )
        return n


#: NavConfig keys that must be > 0: a truth of 0 there (perfect sensors) leaves the filter's default
_NAV_POSITIVE = ("baro_noise_m", "baro_bias_tau_s", "gps_alt_noise_m", "gps_vel_noise_floor_mps",
                 "init_alt_sigma_m", "init_vz_sigma_mps", "accel_rate_hz", "baro_rate_hz")


def truth_nav_fields(errors: SensorErrors, rates: Rates) -> dict[str, float]:
    """The [nav] noise model that equals the truth's errors (Table 1 by default; issue 14).

    One NavConfig key per truth parameter: accelerometer white noise per sample at the IMU rate and its
    bias (a random constant: random walk 0), the baro's white noise and Gauss–Markov bias (σ, τ) at the
    baro rate, the GPS altitude and velocity noise (the floor under the velocity variance is the truth's
    noise itself, so it does not inflate it), and the initial INS error. The GPS biases (1e-4 m,
    1e-5 m/s) have no filter key; they are 500 times below the noise they add to. A key whose truth is 0
    but that the filter needs > 0 (perfect sensors) is left out, so the filter keeps its default there.
    """
    imu, baro, gps = errors.imu, errors.baro, errors.gps
    fields = {
        "accel_noise_mps2": imu.accel_noise_mps2,
        "accel_rate_hz": rates.imu_hz,
        "accel_bias_sigma_mps2": imu.accel_bias_mps2,
        "accel_bias_rw_mps2_sqrt_s": imu.accel_bias_walk_mps2_per_rts,
        "baro_noise_m": baro.noise_m,
        "baro_bias_sigma_m": baro.bias_m,
        "baro_bias_tau_s": baro.bias_tau_s,
        "baro_rate_hz": rates.baro_hz,
        "gps_alt_noise_m": gps.alt_noise_m,
        "gps_vel_noise_mps": gps.vel_noise_mps,
        "gps_vel_noise_floor_mps": gps.vel_noise_mps,
        "init_alt_sigma_m": errors.init_alt_sigma_m,
        "init_vz_sigma_mps": errors.init_vz_sigma_mps,
    }
    return {k: float(v) for k, v in fields.items() if not (k in _NAV_POSITIVE and not v > 0)}


def truth_nav(errors: SensorErrors, rates: Rates, **changes: Any) -> NavConfig:
    """The study's base config: the paper's simulation settings (the ``paper`` preset: its gain set and
    its literal loop), the truth's noise model (:func:`truth_nav_fields`), then ``changes``."""
    return NavConfig().with_(**{**PAPER.nav, "mode": "constant", **truth_nav_fields(errors, rates), **changes})


@dataclass(frozen=True, slots=True)
class Row:
    """One compared configuration (a row of the table): a name and the estimator's configuration."""

    name: str
    nav: NavConfig


def _default_rows() -> tuple[Row, ...]:
    errors, rates = SensorErrors(), Rates()
    rows = [Row(m, truth_nav(errors, rates, mode=m)) for m in DEFAULT_MODES]
    rows.append(Row(DESIGNED_ROW[0], _resolve(truth_nav(errors, rates, **DESIGNED_ROW[1]), rates.baro_hz)))
    rows.append(Row(PAPER_KF_ROW[0], truth_nav(errors, rates, **PAPER_KF_ROW[1])))
    return tuple(rows)


def _resolve(cfg: NavConfig, baro_hz: float) -> NavConfig:
    """A row's config ready to run: gains designed from its noise keys at the scenario's baro rate when it
    asks for gain_source = "noise" (hilnav.nav.design), unchanged otherwise."""
    return resolve_gains(cfg, baro_hz)


@dataclass(frozen=True, slots=True)
class Scenario:
    """The whole study: SPEC §7 by default."""

    runs: int = 100
    seed: int = 1
    #: statistics start after this settling time (SPEC §7 [A])
    settle_s: float = 20.0
    outages: tuple[tuple[float, float], ...] = SPEC_OUTAGES
    #: the paired improvements are taken against this row
    reference_row: str = DEFAULT_REFERENCE
    #: two-sided confidence level of the paired-improvement intervals
    confidence: float = 0.95
    #: add the ``optimum`` row: the exact discrete Kalman filter of the truth's model (issue 14)
    optimum_row: bool = True
    #: compute the exact error variance of every row with data-independent gains (constant, kalman)
    exact: bool = True
    #: how the runs' random draws are sampled (hilnav.study.strata): "stratified" (a Latin hypercube of
    #: the per-run constants and of the outage noise's principal directions, each run's law unchanged)
    #: or "iid" (independent runs)
    sampling: str = "stratified"
    profile: Profile = field(default_factory=Profile)
    rates: Rates = field(default_factory=Rates)
    errors: SensorErrors = field(default_factory=SensorErrors)
    #: the [nav] table: NavConfig fields shared by every row
    nav: NavConfig = field(default_factory=lambda: truth_nav(SensorErrors(), Rates()))
    rows: tuple[Row, ...] = field(default_factory=_default_rows)
    #: rows of the scenario file whose config was refused, (name, reason): not run, listed in the table
    refused: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if self.runs < 2:
            raise ValueError(f"runs must be >= 2 (a confidence interval needs two runs), got {self.runs}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not 0 <= self.settle_s < self.profile.duration_s:
            raise ValueError(
                f"settle_s = {self.settle_s} must be within "
                f"[0, profile.duration_s = {self.profile.duration_s})"
            )
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence must be within (0, 1), got {self.confidence}")
        if self.sampling not in SAMPLINGS:
            raise ValueError(f"sampling = {self.sampling!r}: choose from {', '.join(SAMPLINGS)}")
        prev_end = -math.inf
        for i, (start_s, end_s) in enumerate(self.outages):
            if not (0 <= start_s < end_s <= self.profile.duration_s):
                raise ValueError(
                    f"outages[{i}] = [{start_s}, {end_s}]: need 0 <= start < end <= profile.duration_s "
                    f"= {self.profile.duration_s}"
                )
            if start_s < prev_end:
                raise ValueError(f"outages[{i}] = [{start_s}, {end_s}] overlaps or precedes outages[{i - 1}]")
            prev_end = end_s
        if not self.rows:
            raise ValueError("rows is empty: give at least one [[rows]] table")
        names = [r.name for r in self.rows]
        if self.optimum_row and OPTIMUM_ROW in names:
            raise ValueError(f"rows: the name {OPTIMUM_ROW!r} is the exact optimum's row (optimum_row = true); "
                             "give the row another name")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"rows: duplicate names {dup}; every row needs its own name")
        if self.reference_row not in names:
            raise ValueError(f"reference_row = {self.reference_row!r} is not a row; rows are {names}")

    def gps_valid(self, t_s: np.ndarray) -> np.ndarray:
        """True where GPS fixes are fed (outside every outage window [start, end))."""
        t = np.asarray(t_s, dtype=float)
        valid = np.ones(t.shape, dtype=bool)
        for start_s, end_s in self.outages:
            valid &= ~((t >= start_s) & (t < end_s))
        return valid

    def model_mismatch(self) -> list[str]:
        """Where a row's noise model differs from the truth's (:func:`truth_nav_fields`): one line per
        row and key, empty when every filter is told the truth."""
        truth = truth_nav_fields(self.errors, self.rates)
        out = []
        for r in self.rows:
            for key, value in truth.items():
                told = getattr(r.nav, key)
                if not math.isclose(told, value, rel_tol=1e-12, abs_tol=0.0):
                    out.append(f"{r.name}: nav.{key} = {told:g} (truth {value:g})")
        return out

    def row(self, name: str) -> Row:
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(f"no row {name!r}; rows are {[r.name for r in self.rows]}")


_SCALAR_TOP = ("runs", "seed", "sampling", "settle_s", "outages", "reference_row", "confidence", "optimum_row",
               "exact")


def scenario_from_mapping(
    data: Mapping[str, Any], source: str = "<scenario>", only_rows: Sequence[str] | None = None
) -> Scenario:
    """Build a :class:`Scenario` from a TOML-shaped mapping (see the module docstring).

    ``only_rows`` keeps just the named rows, in that order, before their configs are built (so a
    setting that suits only the kept rows' laws is not refused because of a dropped row).
    """
    data = dict(data)
    nav_map = data.pop("nav", {})
    rows_raw = data.pop("rows", None)
    if not isinstance(nav_map, Mapping):
        raise ConfigError("nav", source, f"expected a table of NavConfig fields, got {nav_map!r}")
    rates = from_mapping(Rates, data.get("rates", {}), source, prefix="rates")
    errors = from_mapping(SensorErrors, data.get("errors", {}), source, prefix="errors")
    # the study's [nav] starts from the paper's simulation settings (the paper preset: its gains and its
    # literal loop; not the shipped real-board defaults), and the filter is told the truth unless the
    # scenario's [nav] says otherwise (issue 14)
    paper = {k: v for k, v in PAPER.nav.items() if k != "mode"}
    nav_map = {**paper, **truth_nav_fields(errors, rates), **nav_map}
    # [nav] alone is validated as a constant-gain config: a Dmax that suits only some rows' laws is
    # refused in those rows, not in the shared table
    base_nav = from_mapping(NavConfig, {"mode": "constant", **nav_map}, source, prefix="nav")
    # (key for messages, name, NavConfig fields over [nav])
    specs: list[tuple[str, str, dict[str, Any]]] = []
    if rows_raw is None:
        specs = [(f"nav (row {m})", m, {"mode": m}) for m in DEFAULT_MODES]
        for extra_name, extra in (DESIGNED_ROW, PAPER_KF_ROW):
            specs.append((f"nav (row {extra_name})", extra_name, dict(extra)))
    else:
        if not isinstance(rows_raw, list | tuple):
            raise ConfigError("rows", source, "expected an array of tables ([[rows]] with name = ...)")
        for i, raw in enumerate(rows_raw):
            key = f"rows[{i}]"
            if not isinstance(raw, Mapping):
                raise ConfigError(key, source, f"expected a table (a name and NavConfig fields), got {raw!r}")
            fields = dict(raw)
            name = fields.pop("name", None)
            if not isinstance(name, str) or not name:
                raise ConfigError(f"{key}.name", source, 'every row needs name = "..." (a non-empty string)')
            specs.append((key, name, fields))
    if only_rows is not None:
        known = [name for _, name, _ in specs]
        missing = [n for n in only_rows if n not in known]
        if missing:
            raise ConfigError("rows", source, f"no row named {missing}; rows are {known}")
        specs = [next(s for s in specs if s[1] == n) for n in only_rows]
    rows = []
    refused = []
    for key, name, fields in specs:
        try:
            cfg = from_mapping(NavConfig, {**nav_map, **fields}, source, prefix=key)
        except ConfigError as exc:
            if exc.key != key:  # an unknown key or a value of the wrong type: the file is wrong
                raise
            # the row's own config is refused (an unstable gain set its law can reach, issue 14):
            # reported in the table, the other rows still run (a sweep crossing into instability)
            refused.append((name, exc.problem))
            continue
        try:
            rows.append(Row(name, _resolve(cfg, rates.baro_hz)))
        except ValueError as exc:
            refused.append((name, f"the gains designed from the noise model: {exc}"))
    if not rows:
        raise ConfigError("rows", source, "every row is refused: "
                          + "; ".join(f"{n}: {why}" for n, why in refused))
    # reference_row is checked against the rows built here, not against the default rows
    ref = data.pop("reference_row", DEFAULT_REFERENCE)
    if not isinstance(ref, str):
        raise ConfigError("reference_row", source, f"expected the name of a row, got {ref!r}")
    scen = from_mapping(Scenario, data, source)
    try:
        return dataclasses.replace(scen, nav=base_nav, rows=tuple(rows), reference_row=ref,
                                   refused=tuple(refused))
    except ValueError as exc:
        why = dict(refused).get(ref)
        if why is not None:
            raise ConfigError("reference_row", source, f"the reference row {ref!r} is refused: {why}") from None
        raise ConfigError("rows", source, str(exc)) from None


def load_scenario(path: str) -> Scenario:
    """Read a TOML scenario file; any problem is a ConfigError naming the key and the file."""
    return scenario_from_mapping(read_toml(path), str(path))


def scenario_to_mapping(scen: Scenario) -> dict[str, Any]:
    """The scenario as TOML-able values; :func:`scenario_from_mapping` of it gives it back.

    Rows are written as their mode and the NavConfig fields in which they differ from [nav].
    """
    base = to_mapping(scen.nav)
    out: dict[str, Any] = {k: to_mapping(getattr(scen, k)) for k in _SCALAR_TOP}
    out["profile"] = to_mapping(scen.profile)
    out["rates"] = to_mapping(scen.rates)
    out["errors"] = to_mapping(scen.errors)
    out["nav"] = base
    rows = []
    for r in scen.rows:
        nav = to_mapping(r.nav)
        diff = {k: v for k, v in nav.items() if base.get(k) != v and k != "mode"}
        rows.append({"name": r.name, "mode": nav["mode"], **diff})
    out["rows"] = rows
    return out


def scenario_toml(scen: Scenario) -> str:
    """The scenario as a TOML file (rows as an array of tables; refused rows as comments, not run)."""
    m = scenario_to_mapping(scen)
    rows = m.pop("rows")
    text = "".join(f"# refused row {name}: {why}\n" for name, why in scen.refused) + dumps_toml(m)
    for r in rows:
        text += "\n[[rows]]\n" + dumps_toml(r)
    return text


def with_outage_length(scen: Scenario, length_s: float) -> Scenario:
    """The scenario with each outage window starting where it did and lasting ``length_s``.

    Used by the outage sweep; a window that would pass the end of the run or overlap the next is refused.
    """
    if not scen.outages:
        raise ValueError("the outage sweep needs at least one outage window (their starts are kept)")
    windows = tuple((start_s, start_s + length_s) for start_s, _ in scen.outages)
    try:
        return dataclasses.replace(scen, outages=windows)
    except ValueError as exc:
        raise ValueError(f"outage length {length_s} s does not fit this scenario: {exc}") from None
