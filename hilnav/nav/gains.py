"""The third-order damping loop's coefficients (SPEC §4, paper eqs. 3-5) and the adaptive laws' design
rule (SPEC §5).

Characteristic equation (eq. 4): s³ + C1 s² + (C2 - c0) s + C3 = 0. Units: C1 1/s, C2 1/s², C3 1/s³.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilnav.nav.gravity import C0_PER_S2
from hilnav.nav.laws import Law, law_value


class UnstableGains(ValueError):
    """A gain set that fails a Routh–Hurwitz condition; the message names the condition."""


@dataclass(frozen=True, slots=True)
class Gains:
    c1: float
    c2: float
    c3: float

    def as_dict(self) -> dict[str, float]:
        return {"c1": self.c1, "c2": self.c2, "c3": self.c3}


def gains_from_poles(p1: complex, p2: complex, p3: complex, c0: float = C0_PER_S2) -> Gains:
    """Coefficients that place the closed-loop poles at p1, p2, p3 (left half plane; a complex pair
    must be conjugate). Expanding (s-p1)(s-p2)(s-p3) against eq. 4 gives eq. 5:
    C1 = -(p1+p2+p3), C2 = p1p2 + p1p3 + p2p3 + c0, C3 = -p1p2p3."""
    s1 = p1 + p2 + p3
    s2 = p1 * p2 + p1 * p3 + p2 * p3
    s3 = p1 * p2 * p3
    for v in (s1, s2, s3):
        if abs(complex(v).imag) > 1e-12 * max(1.0, abs(v)):
            raise ValueError("complex poles must come as a conjugate pair")
    return Gains(float(-complex(s1).real), float(complex(s2).real) + c0, float(-complex(s3).real))


def gains_from_time_constants(t1_s: float, t2_s: float, t3_s: float, c0: float = C0_PER_S2) -> Gains:
    """Real poles at -1/t1, -1/t2, -1/t3 (eq. 5)."""
    if min(t1_s, t2_s, t3_s) <= 0:
        raise ValueError("time constants must be positive seconds")
    return gains_from_poles(-1.0 / t1_s, -1.0 / t2_s, -1.0 / t3_s, c0)


def gains_from_tau(tau_s: float, c0: float = C0_PER_S2) -> Gains:
    """Triple pole at -1/tau: C1 = 3/tau, C2 = 3/tau² + c0, C3 = 1/tau³ (SPEC §4)."""
    return gains_from_time_constants(tau_s, tau_s, tau_s, c0)


def poles(g: Gains, c0: float = C0_PER_S2) -> np.ndarray:
    """Closed-loop poles (1/s), sorted by real part (slowest last)."""
    r = np.roots([1.0, g.c1, g.c2 - c0, g.c3])
    # a repeated real root comes back with round-off imaginary parts of order sqrt(eps)·|z|
    r = np.where(np.abs(r.imag) < 1e-5 * np.abs(r), r.real + 0j, r)
    return np.array(sorted(r, key=lambda z: (z.real, z.imag)))


def routh_hurwitz(g: Gains, c0: float = C0_PER_S2) -> list[tuple[str, bool]]:
    """The four Routh–Hurwitz conditions of s³ + C1 s² + (C2-c0) s + C3 (SPEC §4; the paper states
    only the first two)."""
    return [
        ("C1 > 0", g.c1 > 0),
        ("C3 > 0", g.c3 > 0),
        (f"C2 > c0 (= {c0:.4g} 1/s²)", g.c2 > c0),
        ("C1 (C2 - c0) > C3", g.c1 * (g.c2 - c0) > g.c3),
    ]


def check_stability(g: Gains, c0: float = C0_PER_S2, what: str = "gain set") -> None:
    """Raise :class:`UnstableGains` naming every failed condition."""
    for name, value in (("C1", g.c1), ("C2", g.c2), ("C3", g.c3)):
        if not math.isfinite(value):
            raise UnstableGains(f"{what}: {name} = {value!r} is not a finite number")
    failed = [name for name, ok in routh_hurwitz(g, c0) if not ok]
    if failed:
        raise UnstableGains(
            f"{what} C1={g.c1:.6g}, C2={g.c2:.6g}, C3={g.c3:.6g} is unstable: "
            + "; ".join(f"Routh–Hurwitz condition {f} fails" for f in failed)
        )


def discrete_loop_matrix(g: Gains, baro_interval_s: float, imu_interval_s: float, c0: float = C0_PER_S2) -> np.ndarray:
    """The error transition of the loop over one baro interval *as it executes* (docs/estimator.md, "Gains
    checked as they run"): n = round(T/dt) IMU steps of the INS (the trapezoidal step of
    ``VerticalChannel.propagate``: eh += ev·dt + (c0·eh + ea)·dt²/2, ev += (c0·eh + ea)·dt), then the
    loop's correction at the baro sample with K = [C1, C2, C3]·T on Dh = eh (SPEC §6 steps 2-4).
    State [eh, ev, ea]; ea is the accelerometer error left after the compensator state â."""
    dt = imu_interval_s
    n = max(1, round(baro_interval_s / dt))
    a = np.array([[1.0 + 0.5 * c0 * dt * dt, dt, 0.5 * dt * dt], [c0 * dt, 1.0, dt], [0.0, 0.0, 1.0]])
    t = baro_interval_s
    corr = np.eye(3) - np.outer([g.c1 * t, g.c2 * t, g.c3 * t], [1.0, 0.0, 0.0])
    return corr @ np.linalg.matrix_power(a, n)


def discrete_spectral_radius(g: Gains, baro_interval_s: float, imu_interval_s: float, c0: float = C0_PER_S2) -> float:
    """Largest pole modulus of :func:`discrete_loop_matrix`: the loop converges iff it is below 1."""
    return float(np.max(np.abs(np.linalg.eigvals(discrete_loop_matrix(g, baro_interval_s, imu_interval_s, c0)))))


def check_loop(g: Gains, baro_rate_hz: float, imu_rate_hz: float, c0: float = C0_PER_S2,
               what: str = "gain set") -> None:
    """Raise :class:`UnstableGains` unless ``g`` is stable both as the continuous loop (the four
    Routh–Hurwitz conditions, :func:`check_stability`) and as the discrete loop that actually runs: the
    correction applied once per baro sample at ``baro_rate_hz`` over INS steps at ``imu_rate_hz``
    (:func:`discrete_spectral_radius` < 1). A gain set can pass the first and fail the second
    (C1 = 1000 1/s at a 10 Hz baro: C1·T = 100 overshoots every sample). The message names the failed
    condition. This is the check :class:`hilnav.nav.NavConfig` applies to every gain set that can be in
    force, so that a config (from a file, a ``PARAM_SET``, a study row) with one refuses with ValueError."""
    check_stability(g, c0, what)
    if not (math.isfinite(baro_rate_hz) and baro_rate_hz > 0 and math.isfinite(imu_rate_hz) and imu_rate_hz > 0):
        raise ValueError(f"{what}: the baro and IMU rates must be positive numbers, "
                         f"got {baro_rate_hz!r}, {imu_rate_hz!r}")
    t = 1.0 / baro_rate_hz
    dt = min(1.0 / imu_rate_hz, t)
    rho = discrete_spectral_radius(g, t, dt, c0)
    if not rho < 1.0:
        raise UnstableGains(
            f"{what} C1={g.c1:.6g}, C2={g.c2:.6g}, C3={g.c3:.6g} is unstable as the discrete loop runs: "
            f"with a baro correction every {t:.4g} s and IMU steps of {dt:.4g} s its largest pole has modulus "
            f"{rho:.6g} (the discrete stability condition |z| < 1 fails)"
        )


def damping(g: Gains, c0: float = C0_PER_S2) -> dict[str, float]:
    """Natural frequency and damping ratio of the complex pair (or of the slowest real pole), and the
    time constant of the real pole. For three real poles the pair quantities describe the two slowest."""
    p = poles(g, c0)
    cplx = [z for z in p if z.imag > 0]
    real = [z.real for z in p if z.imag == 0]
    out: dict[str, float] = {}
    if cplx:
        z = cplx[0]
        wn = abs(z)
        out["natural_frequency_radps"] = float(wn)
        out["damping_ratio"] = float(-z.real / wn) if wn > 0 else float("nan")
        out["period_s"] = float(2 * math.pi / abs(z.imag))
    if real:
        out["real_pole_time_constants_s"] = [float(-1.0 / r) if r != 0 else float("inf") for r in real]  # type: ignore[assignment]
    return out


def kf_gains(g: Gains, law: str, dmax_m: float, b_per_m: float = 1.0, sinh_clamp_x: float = 4.0) -> Gains:
    """SPEC §5 [H] design rule: CiKF = Ci · b·Dmax / f(b·Dmax) for i = 1, 2 and C3KF = C3, so that the
    adaptive law equals the constant loop at |Dh| = Dmax."""
    if dmax_m <= 0 or b_per_m <= 0:
        raise ValueError("Dmax and b must be positive")
    x = b_per_m * dmax_m
    ratio = x / law_value(Law.parse(law), x, sinh_clamp_x)
    return Gains(g.c1 * ratio, g.c2 * ratio, g.c3)


# The paper's gain sets (SPEC §4 table); the experiment's C2 is read as 0.8e-3 (errata).
PAPER_SIM = Gains(0.03, 3.124e-4, 1.2e-6)
PAPER_SIM_TANH_KF = Gains(0.06, 6.2e-4, 1.2e-6)
PAPER_SIM_SINH_KF = Gains(0.017, 2e-4, 1.2e-6)
PAPER_EXP = Gains(0.04, 0.8e-3, 1.25e-6)
PAPER_EXP_KF = Gains(0.035, 3.2e-4, 1.25e-6)
