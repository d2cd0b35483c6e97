"""The estimator's settings: the ``[nav]`` table of the service's config (and of replay and the study).

Every field has a default. The defaults are a real board of this project's hardware class (an
InvenSense IMU logged at 50 Hz on a vibrating multirotor, an MS5611 at 10 Hz, a consumer GPS at 5 Hz):
the noise measured on the flight corpus (``hilnav evaluate``'s ``--noise auto`` identification, median
over the logs; docs/replay.md) and the gains designed from it (hilnav.nav.design.design_gains; a test
checks the numbers below against the design). The paper's *simulation* (Table 1 noise, its gain set,
the literal loop) is the ``paper`` preset (hilnav.presets.PAPER), which the Monte Carlo study uses.
For your own board, ``hilnav calibrate`` measures the noise and ``hilnav gains --from-noise`` designs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Literal

from hilnav.nav.gains import Gains, check_loop, gains_from_tau, kf_gains
from hilnav.nav.gravity import C0_PER_S2

Mode = Literal["constant", "tanh", "sinh", "kalman"]
MODES: tuple[str, ...] = ("constant", "tanh", "sinh", "kalman")


@dataclass(frozen=True)
class NavConfig:
    # --- the estimator mode (SPEC §6 table; "kalman" is hilnav's baro-bias-estimating reference) ---
    # the default is the mode with the best leave-one-flight-out score on the corpus (hilnav evaluate --cv,
    # docs/replay.md); the paper's modes stay selectable, their scores beside it there
    mode: Mode = "kalman"
    # --- gains while GPS is valid: designed from the noise below (the paper's set: the paper preset) ---
    # gain_source "manual": c1..c3 below; "tau": triple pole at tau_s (eq. 5); "noise": the steady-state
    # Kalman gains of the noise model below, designed where the config is assembled (hilnav.nav.design
    # .resolve_gains, beside this module: the service's config loader, the study, replay) with the Dmax rule
    # for the outage set
    gain_source: Literal["manual", "tau", "noise"] = "manual"
    tau_s: float = 100.0
    c1: float = 0.9344
    c2: float = 0.4582
    c3: float = 0.02844
    # --- the outage (KF) set of the adaptive laws (SPEC §5); 0 = from the Dmax rule ---
    c1_kf: float = 0.0
    c2_kf: float = 0.0
    dmax_m: float = 2.0
    b_per_m: float = 1.0
    # the sinh law's argument clamp: its gain multiplier reaches cosh(2) = 3.8; with the real board's
    # fast loop, cosh(4) = 27 would make the outage set unstable at 10 Hz (the discrete-loop check)
    sinh_clamp_x: float = 2.0
    # lower bound on the adaptive gain multiplier f(x)/x: keeps tanh's loop stable for large |Dh|
    # (SPEC §9: past |Dh| ≈ 3.3 m C2KF·sech² < c0). 0 disables (the paper's literal law).
    adaptive_min_ratio: float = 0.25
    # [H] house extension: the loop modes' baro offset follows GPS with this time constant while GPS is
    # valid (frozen in outages; VerticalChannel._follow_gps_offset). 0 = off, the paper's literal loop.
    baro_offset_tau_s: float = 3.0
    # [H] online adaptation of the baro and GPS altitude noise from their innovations: covariance
    # matching over the last noise_adapt_n accepted innovations, R bounded to [R0 / b, R0 · b]
    # (b = noise_adapt_bound) around the configured noise; 0 = off
    noise_adapt_n: int = 0
    noise_adapt_bound: float = 4.0
    # --- sensor noise model (the corpus's medians; Table 1 in the paper preset; `hilnav calibrate`) ---
    # the noise model below is `hilnav fit` on the corpus (the medians of what each flight shows; docs/replay.md)
    accel_noise_mps2: float = 0.2953  # white noise, 1 sigma per sample at accel_rate_hz (in-flight vibration)
    accel_rate_hz: float = 50.0
    # initial uncertainty of the vertical accel bias: the in-flight bias of these boards sits 0.05-0.3 m/s²
    # off what the alignment leaves (ATT-rotated IMU against the GPS VZ derivative, docs/calibration.md)
    accel_bias_sigma_mps2: float = 0.05
    # random walk of the accel bias (PSD sqrt): chosen by `hilnav fit` among 1e-4..1e-2 by the outage score
    # (the Allan analysis of the flights shows 3e-3..5e-2; hilnav.replay.vehicle says why it does not set it)
    accel_bias_rw_mps2_sqrt_s: float = 3e-3
    # [H] online adaptation of that random walk from the GPS-aided corrections of the bias (innovation-based
    # adaptive estimation, Mohamed & Schwarz 1999: Q ≈ mean of Δx·Δxᵀ) over the last accel_bias_adapt_n GPS
    # epochs, the walk bounded to [rw / b, rw · b] (b = accel_bias_adapt_bound) around the configured one;
    # 0 = off. One filter only (the study's batches keep Q fixed)
    accel_bias_adapt_n: int = 0
    accel_bias_adapt_bound: float = 10.0
    baro_noise_m: float = 0.1093  # white noise, 1 sigma per sample
    # the baro's Gauss-Markov bias against GPS (SPEC §3): GPS - baro wanders by metres over minutes on the
    # corpus; of two candidates (1 m / 60 s, 0.5 m / 30 s) this one did better there (docs/replay.md)
    baro_bias_sigma_m: float = 0.5
    baro_bias_tau_s: float = 30.0
    baro_rate_hz: float = 10.0  # the rate baro_noise_m refers to (per sample): used by the noise design
    # used when the fix carries no accuracy (NMEA): the fix-to-fix sigma (~0.1 m) inflated by the
    # correlation of a consumer receiver's altitude error (x ~8: it wanders by metres over minutes)
    gps_alt_noise_m: float = 0.6607
    gps_vel_noise_mps: float = 0.145
    # [H] consider terms of the reported 1σ (a Schmidt consider covariance: in the 1σ, never in the gains):
    # errors the flights show that the filter does not model, grown from the last accepted GPS altitude.
    # The altitude's: GPS − baro wanders, its structure function 2·σ²·Δt/(Δt + τ) (hilnav.calib.barobias);
    # the velocity's: the in-flight accelerometer error's white term at 1-100 s (Allan N, m/s/√s), beyond
    # the per-sample figure the filter runs with. `hilnav fit` measures both (these: the corpus); 0 = off
    outage_alt_wander_m: float = 2.335
    outage_alt_wander_tau_s: float = 25.84
    outage_vrw_mps_sqrt_s: float = 0.09075
    gps_vel_noise_floor_mps: float = 0.05  # SPEC §7 [A]: floor under the GPS velocity variance
    gps_alt_noise_floor_m: float = 0.05  # floor under the receiver's own altitude accuracy (a UBX vAcc of 0)
    use_receiver_accuracy: bool = True  # take alt/vel sigma from the fix (UBX vAcc/sAcc) when present
    # --- gates and timeouts ---
    baro_gate_m: float = 10.0  # SPEC §9: reject baro samples with |Dh| beyond this
    gps_gate_sigma: float = 6.0  # reject a GPS altitude whose normalized innovation exceeds this
    gate_reset_s: float = 5.0  # a run of rejections lasting this long from its first sample re-acquires (SPEC §9)
    reacquire_samples: int = 5  # ... if it also holds at least this many samples
    reacquire_tol_m: float = 10.0  # ... each within this of the previous one's innovation (GPS: or 6σ·√2)
    # GPS is invalid when the last valid fix is older than the timeout: 2.5 periods of the receiver's
    # measured rate (capped at 5 s), never below this floor (the Estimator measures the rate)
    gps_timeout_s: float = 0.5
    max_imu_gap_s: float = 0.2  # longer IMU gaps are counted and coasted, not integrated
    max_coast_s: float = 10.0  # a longer gap (or an IMU clock jump) re-initialises navigation from the aiding
    gap_accel_sigma_mps2: float = 2.0  # unknown vertical acceleration assumed over such a gap (1 sigma)
    max_baro_interval_s: float = 0.5  # floor of the cap on the loop's correction interval (2.5 measured periods)
    degraded_hold_s: float = 10.0  # NavSolution.degraded stays set this long after a repair or re-initialisation
    # --- initialisation regime (static alignment, baro datum) ---
    align_s: float = 10.0
    align_timeout_s: float = 60.0  # align anyway (counted) if the vehicle is never still this long
    still_accel_mps2: float = 0.5  # max deviation of |f| from g while "still"
    still_gyro_radps: float = 0.05
    init_alt_sigma_m: float = 1.0
    init_vz_sigma_mps: float = 0.1
    # in-flight alignment (a restart in the air): navigate this long after GPS and baro are both present
    # while the vehicle is not still, tilt from the accelerometer average, with these large 1σ; 0 = off
    inflight_align_s: float = 2.0
    still_gps_speed_mps: float = 1.0  # the vehicle is not still when the GPS shows more speed than this
    inflight_alt_sigma_m: float = 5.0
    inflight_vz_sigma_mps: float = 2.0
    inflight_accel_sigma_mps2: float = 0.5
    # --- attitude (tilt) reference ---
    tilt_tau_s: float = 10.0  # time constant of the accelerometer tilt correction
    # use the accelerometer for tilt only when | |f| - g | < this. A multirotor's vibration (0.3-1 m/s²
    # per sample on the corpus) and a few % of accelerometer scale error keep | |f| - g | above 0.5
    # most of the time, which left the tilt on the gyros alone for minutes (vertical-velocity errors)
    tilt_gate_mps2: float = 2.0
    tilt_accel_gate_mps2: float = 0.2  # ... and while GPS shows less horizontal acceleration than this
    # ... and while turning slower than this (gyro vibration is 0.1-0.5 rad/s per sample in flight)
    tilt_turn_gate_radps: float = 1.0
    lat_deg: float = 45.0  # latitude for gravity until the first GPS fix
    history_s: float = 0.5  # INS altitude history kept to form Dh at each sample's own time

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.gain_source not in ("manual", "tau", "noise"):
            raise ValueError(f"gain_source must be manual, tau or noise, got {self.gain_source!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("float", "int") and not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{f.name} must be a finite number, got {value!r}")
        positive = (
            "tau_s", "dmax_m", "b_per_m", "sinh_clamp_x", "accel_rate_hz", "baro_noise_m", "baro_rate_hz",
            "baro_bias_tau_s", "gps_alt_noise_m", "gps_vel_noise_floor_mps", "gps_alt_noise_floor_m", "baro_gate_m",
            "gps_gate_sigma", "gps_timeout_s", "max_imu_gap_s", "max_baro_interval_s", "align_s",
            "tilt_tau_s", "tilt_accel_gate_mps2", "tilt_turn_gate_radps", "history_s", "init_alt_sigma_m",
            "init_vz_sigma_mps", "reacquire_samples", "reacquire_tol_m", "still_gps_speed_mps",
            "inflight_alt_sigma_m", "inflight_vz_sigma_mps", "inflight_accel_sigma_mps2", "outage_alt_wander_tau_s",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.history_s <= 60.0:  # the INS history ring holds history_s at 1024 Hz (nav/history.py)
            raise ValueError(f"history_s must be within (0, 60] s, got {self.history_s!r}")
        nonneg = (
            "c1_kf", "c2_kf", "adaptive_min_ratio", "baro_offset_tau_s", "gap_accel_sigma_mps2", "accel_noise_mps2",
            "accel_bias_sigma_mps2", "accel_bias_rw_mps2_sqrt_s", "baro_bias_sigma_m", "gps_vel_noise_mps",
            "gate_reset_s", "degraded_hold_s", "inflight_align_s", "outage_alt_wander_m", "outage_vrw_mps_sqrt_s",
        )
        for name in nonneg:
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not (isinstance(self.noise_adapt_n, int) and 0 <= self.noise_adapt_n <= 10000):
            raise ValueError(f"noise_adapt_n must be an integer within [0, 10000] (0 = off), got {self.noise_adapt_n!r}"
                             )
        if not 1.0 <= self.noise_adapt_bound <= 100.0:
            raise ValueError(f"noise_adapt_bound must be within [1, 100], got {self.noise_adapt_bound!r}")
        if not (isinstance(self.accel_bias_adapt_n, int) and 0 <= self.accel_bias_adapt_n <= 10000):
            raise ValueError("accel_bias_adapt_n must be an integer within [0, 10000] (0 = off), "
                             f"got {self.accel_bias_adapt_n!r}")
        if not 1.0 <= self.accel_bias_adapt_bound <= 100.0:
            raise ValueError(f"accel_bias_adapt_bound must be within [1, 100], got {self.accel_bias_adapt_bound!r}")
        if self.accel_bias_adapt_n and self.accel_bias_rw_mps2_sqrt_s <= 0:
            raise ValueError("accel_bias_adapt_n needs accel_bias_rw_mps2_sqrt_s > 0 (the walk it adapts around)")
        if not self.baro_offset_tau_s <= 3600.0:
            raise ValueError(f"baro_offset_tau_s must be within [0, 3600] s (0 = off), got {self.baro_offset_tau_s!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"lat_deg must be within [-90, 90], got {self.lat_deg!r}")
        if self.adaptive_min_ratio > 1.0:
            raise ValueError(f"adaptive_min_ratio must be within [0, 1], got {self.adaptive_min_ratio!r}")
        if not self.max_imu_gap_s < self.max_coast_s <= 600.0:
            raise ValueError(f"max_coast_s must be within (max_imu_gap_s = {self.max_imu_gap_s}, 600] s, "
                             f"got {self.max_coast_s!r}")
        upper = {"reacquire_samples": 1000, "reacquire_tol_m": 1000.0, "degraded_hold_s": 3600.0,
                 "still_gps_speed_mps": 100.0, "gps_alt_noise_floor_m": 100.0, "inflight_alt_sigma_m": 1000.0,
                 "inflight_vz_sigma_mps": 100.0, "inflight_accel_sigma_mps2": 50.0, "outage_alt_wander_m": 100.0,
                 "outage_alt_wander_tau_s": 3600.0, "outage_vrw_mps_sqrt_s": 10.0}
        for name, hi in upper.items():
            if getattr(self, name) > hi:
                raise ValueError(f"{name} must be <= {hi}, got {getattr(self, name)!r}")
        if self.inflight_align_s > 5.0:
            raise ValueError(f"inflight_align_s must be within [0, 5] s (0 = off), got {self.inflight_align_s!r}")
        if self.gain_source == "noise":
            return  # validated once designed (resolve_gains returns a "manual" config)
        for what, g in self.gain_sets_in_force():
            check_loop(g, self.baro_rate_hz, self.accel_rate_hz, what=what)

    def gain_sets_in_force(self) -> list[tuple[str, Gains]]:
        """Every (C1, C2, C3) the loop can run with (SPEC §6 table), named: the GPS-valid set, and for the
        adaptive laws the outage (KF) set scaled by each multiplier f(x)/x it can take — tanh's from 1 down
        to its floor ``adaptive_min_ratio``, sinh's from 1 up to cosh(sinh_clamp_x) (its linear
        continuation's slope) — at both ends and at points between (the multiplier scales C1 and C2
        together; C3 stays linear [A])."""
        g = self.gains
        sets = [("nav gains (GPS valid)", g)]
        if self.law == "constant":
            return sets
        kf = self.kf_gains
        lo, hi = (self.adaptive_min_ratio, 1.0) if self.law == "tanh" else (1.0, math.cosh(self.sinh_clamp_x))
        for i in range(5):
            m = lo + (hi - lo) * i / 4.0
            if m == 1.0:
                label = f"nav outage gains ({self.mode} KF set)"
            elif i == 0 and self.law == "tanh":
                label = f"nav outage gains ({self.mode} KF set floored at adaptive_min_ratio = {m:g})"
            else:
                label = f"nav outage gains ({self.mode} KF set x {m:.4g}, the law's multiplier)"
            sets.append((label, Gains(kf.c1 * m, kf.c2 * m, kf.c3)))
        return sets

    @property
    def gains(self) -> Gains:
        """The GPS-valid set C1, C2, C3."""
        if self.gain_source == "tau":
            return gains_from_tau(self.tau_s)
        if self.gain_source == "noise":
            raise ValueError("gain_source = 'noise' is designed from the noise keys where the config is "
                             "assembled (hilnav.nav.design.resolve_gains); this config was not resolved")
        return Gains(self.c1, self.c2, self.c3)

    @property
    def law(self) -> str:
        """The adaptive law used during GPS outages."""
        return self.mode if self.mode in ("tanh", "sinh") else "constant"

    @property
    def kf_gains(self) -> Gains:
        """C1KF, C2KF, C3KF = C3 (SPEC §5): explicit values, or the Dmax rule for this mode's law."""
        g = self.gains
        if self.law == "constant":
            return g
        rule = kf_gains(g, self.law, self.dmax_m, self.b_per_m, self.sinh_clamp_x)
        return Gains(self.c1_kf or rule.c1, self.c2_kf or rule.c2, g.c3)

    def with_(self, **changes: object) -> NavConfig:
        """A copy with some fields changed, validated like a new config."""
        return replace(self, **changes)  # type: ignore[arg-type]


__all__ = ["C0_PER_S2", "MODES", "Mode", "NavConfig"]
