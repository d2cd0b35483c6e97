"""The estimator's settings: the ``[nav]`` table of the service's config (and of replay and the study).

Every field has a default; the defaults are the paper's simulation set and Table 1's noise (SPEC
§4, §7), so that a reader can compare with the paper. For a real board, replace the noise section
with the output of ``hilnav calibrate`` and the gains with ``hilnav gains --from-noise``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from hilnav.nav.gains import Gains, check_stability, gains_from_tau, kf_gains
from hilnav.nav.gravity import C0_PER_S2

Mode = Literal["constant", "tanh", "sinh", "kalman"]
MODES: tuple[str, ...] = ("constant", "tanh", "sinh", "kalman")


@dataclass(frozen=True)
class NavConfig:
    # --- the estimator mode (SPEC §6 table; "kalman" is hilnav's baro-bias-estimating reference) ---
    mode: Mode = "sinh"
    # --- gains while GPS is valid (paper's simulation set, SPEC §4) ---
    # gain_source "manual": c1..c3 below; "tau": triple pole at tau_s (eq. 5); "noise": the steady-state
    # Kalman gains of the noise model below, designed where the config is assembled (hilnav.calib.design
    # .resolve_gains: the service's config loader, the study, replay) with the Dmax rule for the outage set
    gain_source: Literal["manual", "tau", "noise"] = "manual"
    tau_s: float = 100.0
    c1: float = 0.03
    c2: float = 3.124e-4
    c3: float = 1.2e-6
    # --- the outage (KF) set of the adaptive laws (SPEC §5); 0 = from the Dmax rule ---
    c1_kf: float = 0.0
    c2_kf: float = 0.0
    dmax_m: float = 2.0
    b_per_m: float = 1.0
    sinh_clamp_x: float = 4.0
    # lower bound on the adaptive gain multiplier f(x)/x: keeps tanh's loop stable for large |Dh|
    # (SPEC §9: past |Dh| ≈ 3.3 m C2KF·sech² < c0). 0 disables (the paper's literal law).
    adaptive_min_ratio: float = 0.25
    # --- sensor noise model (Table 1 / SPEC §7 defaults; `hilnav calibrate` measures yours) ---
    accel_noise_mps2: float = 0.05  # white noise, 1 sigma per sample at accel_rate_hz
    accel_rate_hz: float = 100.0
    accel_bias_sigma_mps2: float = 1e-3  # initial uncertainty of the vertical accel bias
    accel_bias_rw_mps2_sqrt_s: float = 1e-5  # random walk of the accel bias (PSD sqrt)
    baro_noise_m: float = 1.0  # white noise, 1 sigma per sample
    baro_bias_sigma_m: float = 0.05  # Gauss-Markov bias sigma (SPEC §3)
    baro_bias_tau_s: float = 300.0  # Gauss-Markov correlation time (SPEC §3 [A])
    baro_rate_hz: float = 10.0  # the rate baro_noise_m refers to (per sample): used by the noise design
    gps_alt_noise_m: float = 0.05  # used when the fix carries no accuracy (NMEA)
    gps_vel_noise_mps: float = 1e-3
    gps_vel_noise_floor_mps: float = 0.05  # SPEC §7 [A]: floor under the GPS velocity variance
    use_receiver_accuracy: bool = True  # take alt/vel sigma from the fix (UBX vAcc/sAcc) when present
    # --- gates and timeouts ---
    baro_gate_m: float = 10.0  # SPEC §9: reject baro samples with |Dh| beyond this
    gps_gate_sigma: float = 6.0  # reject a GPS altitude whose normalized innovation exceeds this
    gate_reset_s: float = 5.0  # a gate rejecting longer than this re-acquires (SPEC §9)
    gps_timeout_s: float = 0.5  # GPS is invalid when the last valid fix is older than this
    max_imu_gap_s: float = 0.2  # longer IMU gaps are counted and coasted, not integrated
    gap_accel_sigma_mps2: float = 2.0  # unknown vertical acceleration assumed over such a gap (1 sigma)
    max_baro_interval_s: float = 0.5  # cap on the loop's correction interval after a baro gap
    # --- initialisation regime (static alignment, baro datum) ---
    align_s: float = 10.0
    align_timeout_s: float = 60.0  # align anyway (counted) if the vehicle is never still this long
    still_accel_mps2: float = 0.5  # max deviation of |f| from g while "still"
    still_gyro_radps: float = 0.05
    init_alt_sigma_m: float = 1.0
    init_vz_sigma_mps: float = 0.1
    # --- attitude (tilt) reference ---
    tilt_tau_s: float = 10.0  # time constant of the accelerometer tilt correction
    tilt_gate_mps2: float = 0.5  # use the accelerometer for tilt only when | |f| - g | < this
    tilt_accel_gate_mps2: float = 0.2  # ... and while GPS shows less horizontal acceleration than this
    tilt_turn_gate_radps: float = 0.05  # ... and while turning slower than this
    lat_deg: float = 45.0  # latitude for gravity until the first GPS fix
    history_s: float = 0.5  # INS altitude history kept to form Dh at each sample's own time

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        positive = (
            "tau_s", "dmax_m", "b_per_m", "sinh_clamp_x", "accel_rate_hz", "baro_noise_m", "baro_rate_hz",
            "baro_bias_tau_s", "gps_alt_noise_m", "gps_vel_noise_floor_mps", "baro_gate_m",
            "gps_gate_sigma", "gps_timeout_s", "max_imu_gap_s", "max_baro_interval_s", "align_s",
            "tilt_tau_s", "tilt_accel_gate_mps2", "tilt_turn_gate_radps", "history_s", "init_alt_sigma_m",
            "init_vz_sigma_mps",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        nonneg = (
            "c1_kf", "c2_kf", "adaptive_min_ratio", "gap_accel_sigma_mps2", "accel_noise_mps2", "accel_bias_sigma_mps2",
            "accel_bias_rw_mps2_sqrt_s", "baro_bias_sigma_m", "gps_vel_noise_mps", "gate_reset_s",
        )
        for name in nonneg:
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"lat_deg must be within [-90, 90], got {self.lat_deg!r}")
        if self.gain_source == "noise":
            return  # validated once designed (resolve_gains returns a "manual" config)
        check_stability(self.gains, what="nav gains (GPS valid)")
        if self.mode in ("tanh", "sinh"):
            check_stability(self.kf_gains, what=f"nav outage gains ({self.mode} KF set)")

    @property
    def gains(self) -> Gains:
        """The GPS-valid set C1, C2, C3."""
        if self.gain_source == "tau":
            return gains_from_tau(self.tau_s)
        if self.gain_source == "noise":
            raise ValueError("gain_source = 'noise' is designed from the noise keys where the config is "
                             "assembled (hilnav.calib.design.resolve_gains); this config was not resolved")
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
