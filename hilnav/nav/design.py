"""Gains of the third-order damping loop designed from the sensors' noise model (issue 8).

The paper takes C1, C2, C3 to be "the steady-state Kalman gains" of the vertical channel (its
reference Brown & Hwang). This module computes them for a :class:`~hilnav.nav.noise.NoiseModel`:

Design model (SPEC §4/§6, up-positive), states x = [h, v, b]::

    h' = v,   v' = a_meas - b + w_a,   b' = w_b          (b: accelerometer bias, subtracted as â is)
    baro:  z = h + v_B,   one sample every T = 1 / baro_rate_hz

* w_a: white accelerometer noise, two-sided PSD q_a = accel_noise_mps2² / accel_rate_hz (per-sample σ at
  the IMU rate, SPEC §7 [A]);
* w_b: random walk of the bias, PSD q_b = accel_bias_rw_mps2_sqrt_s². A random-constant bias alone
  (rw = 0, as in Table 1) has a steady-state gain of zero, i.e. C3 = 0, which fails Routh–Hurwitz
  (C3 > 0, SPEC §4): the bias is then let wander by accel_bias_sigma_mps2 over ``bias_horizon_s``
  (q_b = σ_b² / horizon) so that the loop keeps its integrator;
* c0 (= 2g/R0) is left out of the design model and added to C2 as eq. 5 does, so that the loop's
  characteristic equation s³ + C1 s² + (C2 - c0) s + C3 (eq. 4) has exactly the filter's poles.

The baro's Gauss–Markov bias B (SPEC §3) is the one part that a three-gain loop cannot carry as a
state: from the baro alone it is indistinguishable from altitude, and below the loop's bandwidth it
reaches the output with unit gain whatever the gains are (SPEC §4: a constant B gives dh → B). Only
B's power near the loop's bandwidth competes with the white noise, so it is folded into the
measurement noise there: R = σ_v² + S_B(ω_bw) / T with S_B(ω) = 2 σ_B² τ / (1 + ω²τ²), ω_bw the
-3 dB bandwidth of the designed loop, iterated to a fixed point. (The alternative, a 4-state design
with B and a reduction to three gains, has no exact reduction: the loop has no B state to feed.)
For Table 1 this adds about 0.1 % to R; for a baro whose bias wanders within the bandwidth it slows
the loop down, as it should.

Steady state: the discrete Riccati recursion at the baro rate,
P⁻ ← Φ (P⁻ - P⁻Hᵀ(HP⁻Hᵀ+R)⁻¹HP⁻) Φᵀ + Q, iterated to convergence in its doubling form (each step
composes the recursion with itself, so 2^k steps cost k iterations; the slow bias pole would otherwise
need ~10⁶ plain steps). K = P⁻Hᵀ(HP⁻Hᵀ+R)⁻¹ and, since the loop applies C·Dh·dt over the interval T
(SPEC §6 [A]), C = K / T: C1 = K_h/T, C2 = K_v/T + c0, C3 = -K_b/T (the bias is subtracted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilnav.nav.config import NavConfig
from hilnav.nav.gains import (
    PAPER_SIM,
    Gains,
    damping,
    kf_gains,
    poles,
    routh_hurwitz,
)
from hilnav.nav.gravity import C0_PER_S2
from hilnav.nav.noise import NoiseModel

#: default baro rate of the design (SPEC §7 [A]: 10 Hz; the MS5611 at OSR 4096 gives ~50 Hz max)
DEFAULT_BARO_RATE_HZ = 10.0
#: horizon over which a random-constant accelerometer bias is let wander by its 1σ (see module doc)
DEFAULT_BIAS_HORIZON_S = 600.0
LAWS = ("tanh", "sinh")


# ---------------------------------------------------------------------------------------- linear algebra
def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (enough for the small, nearly
    nilpotent matrices of the vertical channel; no scipy at runtime)."""
    a = np.asarray(m, dtype=float)
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.5 else 0
    a = a / 2.0**squarings
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 20):
        term = term @ a / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def discretize(f: np.ndarray, qc: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ = exp(F Δt) and Q = ∫₀^Δt Φ(s) Qc Φ(s)ᵀ ds (Van Loan's method) for x' = F x + w, E[w wᵀ] = Qc δ."""
    n = f.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -f
    big[:n, n:] = qc
    big[n:, n:] = f.T
    e = expm(big * dt_s)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    return phi, 0.5 * (q + q.T)


@dataclass(frozen=True)
class RiccatiSolution:
    """Steady state of the discrete filter: a priori P⁻, a posteriori P⁺ and gain K (shapes (n,n), (n,m))."""

    p_prior: np.ndarray
    p_post: np.ndarray
    gain: np.ndarray
    doublings: int


def steady_state_kalman(phi: np.ndarray, q: np.ndarray, h: np.ndarray, r: np.ndarray,
                        tol: float = 1e-13, max_doublings: int = 80) -> RiccatiSolution:
    """Steady-state Kalman filter of x[k+1] = Φ x[k] + w (cov Q), z = H x + v (cov R).

    The a priori Riccati recursion is iterated in doubling form (structure-preserving doubling):
    with A₀ = Φᵀ, G₀ = Hᵀ R⁻¹ H, W₀ = Q, one step gives A ← A (I+GW)⁻¹ A, G ← G + A (I+GW)⁻¹ G Aᵀ,
    W ← W + Aᵀ W (I+GW)⁻¹ A, and W_k is the recursion's iterate after 2^k steps from P⁻ = 0.
    Raises ValueError when it does not converge (an unobservable, unstable mode: e.g. no measurement
    noise model or a state that the measurement cannot see).
    """
    phi = np.asarray(phi, dtype=float)
    q = np.asarray(q, dtype=float)
    h = np.atleast_2d(np.asarray(h, dtype=float))
    r = np.atleast_2d(np.asarray(r, dtype=float))
    n = phi.shape[0]
    a = phi.T.copy()
    g = h.T @ np.linalg.solve(r, h)
    w = q.copy()
    eye = np.eye(n)
    for k in range(1, max_doublings + 1):
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging mode is reported below
            inv = np.linalg.inv(eye + g @ w)
            a_next = a @ inv @ a
            g_next = g + a @ inv @ g @ a.T
            w_next = w + a.T @ w @ inv @ a
        g_next = 0.5 * (g_next + g_next.T)
        w_next = 0.5 * (w_next + w_next.T)
        if not np.all(np.isfinite(w_next)):
            break
        change = float(np.max(np.abs(w_next - w)) / max(float(np.max(np.abs(w_next))), 1e-300))
        a, g, w = a_next, g_next, w_next
        if change < tol:
            s = h @ w @ h.T + r
            gain = w @ h.T @ np.linalg.inv(s)
            p_post = (eye - gain @ h) @ w
            return RiccatiSolution(w, 0.5 * (p_post + p_post.T), gain, k)
    raise ValueError(
        "the Riccati recursion did not converge: the model has a mode the measurement cannot damp "
        "(check that the noise model's baro_noise_m > 0 and the state is observable)"
    )


# ---------------------------------------------------------------------------------------- the design
@dataclass(frozen=True)
class DesignModel:
    """The numbers the design used (see the module docstring)."""

    baro_rate_hz: float
    accel_psd_m2ps3: float  # q_a, (m/s²)²/Hz
    bias_psd_m2ps5: float  # q_b, (m/s²)²/s
    bias_floor_used: bool  # True when q_b came from accel_bias_sigma / bias_horizon_s
    baro_var_white_m2: float  # σ_v²
    baro_var_eff_m2: float  # σ_v² + S_B(ω_bw)/T
    bandwidth_radps: float
    fixed_point_iterations: int


@dataclass(frozen=True)
class LoopPerformance:
    """Steady state of a fixed-gain loop under the full noise model (baro only, i.e. a GPS outage)."""

    alt_std_m: float
    vz_std_mps: float


@dataclass(frozen=True, eq=False)
class GainDesign:
    """The result of :func:`design_gains`."""

    noise: NoiseModel
    dmax_m: float
    model: DesignModel
    gains: Gains
    #: closed-loop poles of eq. 4 with these gains (1/s), slowest last
    poles: np.ndarray
    #: the discrete filter's own closed-loop poles, ln(z)/T (1/s): equal to ``poles`` to O(C1·T)
    filter_poles: np.ndarray
    stability: list[tuple[str, bool]]
    #: the outage sets of the adaptive laws by the Dmax rule (SPEC §5): {"tanh": Gains, "sinh": Gains}
    kf: dict[str, Gains]
    kf_stability: dict[str, list[tuple[str, bool]]]
    #: discrete steady-state Kalman gain at the baro rate, [K_h, K_v, K_b]
    kalman_gain: np.ndarray
    #: a posteriori steady-state 1σ of the design model: altitude (m), velocity (m/s), bias (m/s²)
    filter_std: tuple[float, float, float]
    riccati_doublings: int
    #: predicted steady-state outage performance of these gains and of the paper's simulation set
    performance: LoopPerformance
    paper_performance: LoopPerformance = field(repr=False)

    @property
    def stable(self) -> bool:
        return all(ok for _, ok in self.stability)

    def kf_for(self, law: str) -> Gains:
        """The outage set for ``law``; the constant law uses the GPS-valid set itself."""
        if law in ("constant", "kalman"):
            return self.gains
        return self.kf[law]


def _psds(noise: NoiseModel, bias_horizon_s: float) -> tuple[float, float, bool]:
    qa = noise.accel_noise_mps2**2 / noise.accel_rate_hz
    if noise.accel_bias_rw_mps2_sqrt_s > 0:
        return qa, noise.accel_bias_rw_mps2_sqrt_s**2, False
    if noise.accel_bias_sigma_mps2 > 0:
        return qa, noise.accel_bias_sigma_mps2**2 / bias_horizon_s, True
    raise ValueError(
        "noise model: accel_bias_rw_mps2_sqrt_s and accel_bias_sigma_mps2 are both 0, so the loop's "
        "integrator would get no gain (C3 = 0 is unstable); give the bias a random walk or a sigma"
    )


def _design_matrices(qa: float, qb: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    f = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    return discretize(f, np.diag([0.0, qa, qb]), dt_s)


def loop_bandwidth_radps(g: Gains, c0: float = C0_PER_S2) -> float:
    """-3 dB bandwidth of the loop's baro-to-altitude transfer
    L(s) = (C1 s² + (C2-c0) s + C3) / (s³ + C1 s² + (C2-c0) s + C3): the highest ω with |L(jω)| ≥ 1/√2."""
    num = np.array([g.c1, g.c2 - c0, g.c3])
    den = np.array([1.0, g.c1, g.c2 - c0, g.c3])

    def mag(w: np.ndarray) -> np.ndarray:
        s = 1j * w
        return np.asarray(np.abs(np.polyval(num, s) / np.polyval(den, s)))

    def mag1(w: float) -> float:
        # one frequency in plain complex arithmetic (Horner, as np.polyval): the bisection below asks
        # 60 of them per call, and design_gains calls this ~35 times on the service's event loop
        s = 1j * w
        n = (g.c1 * s + (g.c2 - c0)) * s + g.c3
        d = ((s + g.c1) * s + (g.c2 - c0)) * s + g.c3
        return abs(n / d)

    grid = np.logspace(-9, 4, 1301)
    above = np.nonzero(mag(grid) >= 1.0 / math.sqrt(2.0))[0]
    if above.size == 0:
        return float(grid[0])
    i = int(above[-1])
    if i + 1 >= grid.size:
        return float(grid[-1])
    lo, hi = math.log(grid[i]), math.log(grid[i + 1])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if mag1(math.exp(mid)) >= 1.0 / math.sqrt(2.0):
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def gains_from_kalman(k: np.ndarray, dt_s: float, c0: float = C0_PER_S2) -> Gains:
    """The loop's coefficients of a discrete gain [K_h, K_v, K_b] applied once per interval dt_s."""
    return Gains(float(k[0]) / dt_s, float(k[1]) / dt_s + c0, -float(k[2]) / dt_s)


def loop_steady_state(g: Gains, noise: NoiseModel, baro_rate_hz: float = DEFAULT_BARO_RATE_HZ,
                      c0: float = C0_PER_S2) -> LoopPerformance:
    """Steady-state 1σ of the loop with fixed gains ``g`` fed by the baro only (a long GPS outage),
    under the whole noise model: white accelerometer noise, the bias's random walk, the baro's
    Gauss–Markov bias and white noise. Error state e = [eh, ev, eb, B] with c0 in the dynamics; the
    loop's correction e ← e - K (eh - B - v_B), K = [C1, C2, -C3, 0]·T, after each baro sample; the
    covariance right after an update solves P = A P Aᵀ + W (a discrete Lyapunov equation).
    """
    dt = 1.0 / baro_rate_hz
    qa = noise.accel_noise_mps2**2 / noise.accel_rate_hz
    qb = noise.accel_bias_rw_mps2_sqrt_s**2
    tau = noise.baro_bias_tau_s
    f = np.array([[0.0, 1.0, 0.0, 0.0], [c0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, -1.0 / tau]])
    qc = np.diag([0.0, qa, qb, 2.0 * noise.baro_bias_sigma_m**2 / tau])
    phi, q = discretize(f, qc, dt)
    h = np.array([[1.0, 0.0, 0.0, -1.0]])
    k = np.array([[g.c1 * dt], [g.c2 * dt], [-g.c3 * dt], [0.0]])
    i_kh = np.eye(4) - k @ h
    a = i_kh @ phi
    w = i_kh @ q @ i_kh.T + (k @ k.T) * noise.baro_noise_m**2
    if np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
        nan = float("nan")
        return LoopPerformance(nan, nan)
    vec = np.linalg.solve(np.eye(16) - np.kron(a, a), w.reshape(-1))
    p = vec.reshape(4, 4)
    return LoopPerformance(float(math.sqrt(max(p[0, 0], 0.0))), float(math.sqrt(max(p[1, 1], 0.0))))


def design_gains(noise: NoiseModel, dmax_m: float = 2.0, baro_rate_hz: float = DEFAULT_BARO_RATE_HZ,
                 bias_horizon_s: float = DEFAULT_BIAS_HORIZON_S, fold_baro_bias: bool = True,
                 b_per_m: float = 1.0, sinh_clamp_x: float = 4.0) -> GainDesign:
    """C1, C2, C3 as the steady-state Kalman gains of the vertical channel for ``noise`` (module doc),
    with their poles, the Routh–Hurwitz verdict, and the outage (KF) sets of the tanh and sinh laws by
    the Dmax rule around them (SPEC §5)."""
    for name, value in (("dmax_m", dmax_m), ("baro_rate_hz", baro_rate_hz), ("bias_horizon_s", bias_horizon_s)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"gain design: {name} must be a finite number > 0, got {value!r}")
    dt = 1.0 / baro_rate_hz
    qa, qb, floor = _psds(noise, bias_horizon_s)
    phi, q = _design_matrices(qa, qb, dt)
    h = np.array([[1.0, 0.0, 0.0]])
    r_white = noise.baro_noise_m**2
    r = r_white
    sigma_b2, tau_b = noise.baro_bias_sigma_m**2, noise.baro_bias_tau_s
    iterations = 0
    bandwidth = float("nan")
    sol = steady_state_kalman(phi, q, h, np.array([[r]]))
    g = gains_from_kalman(sol.gain[:, 0], dt)
    if fold_baro_bias and sigma_b2 > 0:
        # the fixed point r = F(r): the effective baro variance at the bandwidth of the gains designed with
        # it. Secant steps on F(r) - r (a plain step F(r) when the secant leaves [r_white, ∞) or stalls):
        # ~6 designs instead of the ~35 plain iteration takes, each a Riccati solve (the service runs
        # this on its event loop when it learns its noise)
        def fixed_point_map(r_in: float) -> tuple[float, RiccatiSolution, Gains]:
            s_in = steady_state_kalman(phi, q, h, np.array([[r_in]]))
            g_in = gains_from_kalman(s_in.gain[:, 0], dt)
            bw = loop_bandwidth_radps(g_in)
            return r_white + 2.0 * sigma_b2 * tau_b / (1.0 + (bw * tau_b) ** 2) / dt, s_in, g_in

        r_prev, f_prev = r, math.nan
        for iterations in range(1, 101):  # noqa: B007 - the count is reported
            r_next, sol, g = fixed_point_map(r)
            f = r_next - r
            if abs(f) <= 1e-10 * r:
                break
            step = r_next
            if math.isfinite(f_prev) and f != f_prev:
                secant = r - f * (r - r_prev) / (f - f_prev)
                if math.isfinite(secant) and secant >= r_white:
                    step = secant
            r_prev, f_prev, r = r, f, step
    bandwidth = loop_bandwidth_radps(g)
    z = np.linalg.eigvals((np.eye(3) - sol.gain @ h) @ phi)
    fpoles = np.log(z.astype(complex)) / dt
    fpoles = np.array(sorted(fpoles, key=lambda p: (-p.real, p.imag)))[::-1]
    kf = {law: kf_gains(g, law, dmax_m, b_per_m, sinh_clamp_x) for law in LAWS}
    std = tuple(float(math.sqrt(max(sol.p_post[i, i], 0.0))) for i in range(3))
    return GainDesign(
        noise=noise,
        dmax_m=dmax_m,
        model=DesignModel(baro_rate_hz, qa, qb, floor, r_white, r, bandwidth, iterations),
        gains=g,
        poles=poles(g),
        filter_poles=fpoles,
        stability=routh_hurwitz(g),
        kf=kf,
        kf_stability={law: routh_hurwitz(kg) for law, kg in kf.items()},
        kalman_gain=sol.gain[:, 0].copy(),
        filter_std=(std[0], std[1], std[2]),
        riccati_doublings=sol.doublings,
        performance=loop_steady_state(g, noise, baro_rate_hz),
        paper_performance=loop_steady_state(PAPER_SIM, noise, baro_rate_hz),
    )


# ---------------------------------------------------------------------------------------- use and output
def nav_gain_table(design: GainDesign, law: str) -> dict[str, Any]:
    """The ``[nav]`` gain keys that make the service run the paper's structure with these gains."""
    kf = design.kf_for(law)
    table: dict[str, Any] = {"gain_source": "manual", "c1": design.gains.c1, "c2": design.gains.c2,
                             "c3": design.gains.c3}
    if law in LAWS:
        table.update({"c1_kf": kf.c1, "c2_kf": kf.c2, "dmax_m": design.dmax_m})
    return table


def designed_nav(cfg: NavConfig, baro_rate_hz: float = DEFAULT_BARO_RATE_HZ,
                 bias_horizon_s: float = DEFAULT_BIAS_HORIZON_S) -> NavConfig:
    """``cfg`` with its gains designed from its own noise keys: the "designed from noise" gain source.

    The mode (constant / tanh / sinh) is kept; the outage set follows the mode's law with cfg.dmax_m.
    """
    design = design_gains(NoiseModel.from_nav(cfg), cfg.dmax_m, baro_rate_hz, bias_horizon_s,
                          b_per_m=cfg.b_per_m, sinh_clamp_x=cfg.sinh_clamp_x)
    return cfg.with_(**nav_gain_table(design, cfg.law))


def resolve_gains(cfg: NavConfig, baro_rate_hz: float | None = None) -> NavConfig:
    """``cfg`` ready to run: with ``gain_source = "noise"`` its gains designed from its own noise keys
    (at ``baro_rate_hz``, default ``cfg.baro_rate_hz``) and validated; any other config unchanged."""
    if cfg.gain_source != "noise":
        return cfg
    return designed_nav(cfg, cfg.baro_rate_hz if baro_rate_hz is None else baro_rate_hz)


def _fmt_pole(p: complex) -> str:
    if abs(p.imag) < 1e-15:
        return f"{p.real:.5g}"
    return f"{p.real:.5g} {'+' if p.imag >= 0 else '-'} {abs(p.imag):.5g}j"


def _gains_line(g: Gains) -> str:
    return f"C1 = {g.c1:.6g} 1/s, C2 = {g.c2:.6g} 1/s², C3 = {g.c3:.6g} 1/s³"


def describe(design: GainDesign) -> str:
    """A human-readable account of the design (for ``hilnav gains --from-noise``)."""
    m = design.model
    n = design.noise
    lines = [
        "Gains designed from the noise model (steady-state Kalman gains of the vertical channel)",
        f"  noise: accel {n.accel_noise_mps2:.4g} m/s² per sample at {n.accel_rate_hz:.4g} Hz "
        f"(VRW {n.accel_vrw_mps_sqrt_s:.4g} m/s/√s), bias rw {n.accel_bias_rw_mps2_sqrt_s:.4g} m/s²/√s, "
        f"bias σ {n.accel_bias_sigma_mps2:.4g} m/s²",
        f"         baro {n.baro_noise_m:.4g} m per sample at {m.baro_rate_hz:.4g} Hz, bias σ "
        f"{n.baro_bias_sigma_m:.4g} m, τ {n.baro_bias_tau_s:.4g} s",
        f"  model: q_a = {m.accel_psd_m2ps3:.4g} (m/s²)²/Hz, q_b = {m.bias_psd_m2ps5:.4g} (m/s²)²/s"
        + (" (floor: bias σ over the design horizon)" if m.bias_floor_used else ""),
        f"         R = {m.baro_var_eff_m2:.6g} m² (white {m.baro_var_white_m2:.6g} m² + baro bias at the "
        f"bandwidth {m.bandwidth_radps:.4g} rad/s)",
        f"  discrete Kalman gain at {m.baro_rate_hz:.4g} Hz: K = [{design.kalman_gain[0]:.6g}, "
        f"{design.kalman_gain[1]:.6g}, {design.kalman_gain[2]:.6g}] ({design.riccati_doublings} doublings)",
        f"  gains (GPS valid): {_gains_line(design.gains)}",
        "  poles (1/s): " + ", ".join(_fmt_pole(p) for p in design.poles),
    ]
    d = damping(design.gains)
    if "natural_frequency_radps" in d:
        lines.append(f"         pair: ω_n = {d['natural_frequency_radps']:.4g} rad/s, ζ = {d['damping_ratio']:.3f}")
    lines.append("  Routh–Hurwitz: " + "; ".join(f"{name} {'ok' if ok else 'FAILS'}" for name, ok in design.stability))
    lines.append(f"  verdict: {'stable' if design.stable else 'UNSTABLE'}")
    for law in LAWS:
        kf = design.kf[law]
        ok = all(v for _, v in design.kf_stability[law])
        lines.append(
            f"  outage set, {law} (Dmax {design.dmax_m:g} m): C1KF = {kf.c1:.6g}, C2KF = {kf.c2:.6g}, "
            f"C3 = {kf.c3:.6g}; {'stable' if ok else 'UNSTABLE'}; poles "
            + ", ".join(_fmt_pole(p) for p in poles(kf))
        )
    perf, paper = design.performance, design.paper_performance
    lines.append(
        f"  predicted steady state, baro only: altitude 1σ {perf.alt_std_m:.4g} m, velocity 1σ "
        f"{perf.vz_std_mps:.4g} m/s (the paper's simulation gains: {paper.alt_std_m:.4g} m, "
        f"{paper.vz_std_mps:.4g} m/s)"
    )
    return "\n".join(lines)


def _poles_json(p: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in p]


def as_json(design: GainDesign) -> dict[str, Any]:
    """The design as JSON-able values (poles as [re, im] pairs in 1/s)."""
    m = design.model
    return {
        "noise": design.noise.nav_table(),
        "model": {
            "baro_rate_hz": m.baro_rate_hz,
            "accel_psd_m2ps3": m.accel_psd_m2ps3,
            "bias_psd_m2ps5": m.bias_psd_m2ps5,
            "bias_floor_used": m.bias_floor_used,
            "baro_var_white_m2": m.baro_var_white_m2,
            "baro_var_eff_m2": m.baro_var_eff_m2,
            "bandwidth_radps": m.bandwidth_radps,
        },
        "kalman_gain": [float(v) for v in design.kalman_gain],
        "gains": design.gains.as_dict(),
        "poles": _poles_json(design.poles),
        "filter_poles": _poles_json(design.filter_poles),
        "stability": [{"condition": name, "ok": ok} for name, ok in design.stability],
        "stable": design.stable,
        "dmax_m": design.dmax_m,
        "kf": {law: {**kg.as_dict(), "poles": _poles_json(poles(kg)),
                     "stable": all(v for _, v in design.kf_stability[law])}
               for law, kg in design.kf.items()},
        "filter_std": {"alt_m": design.filter_std[0], "vz_mps": design.filter_std[1],
                       "accel_bias_mps2": design.filter_std[2]},
        "predicted": {"alt_std_m": design.performance.alt_std_m, "vz_std_mps": design.performance.vz_std_mps},
        "predicted_paper_gains": {"alt_std_m": design.paper_performance.alt_std_m,
                                  "vz_std_mps": design.paper_performance.vz_std_mps},
    }


__all__ = [
    "GainDesign",
    "LoopPerformance",
    "as_json",
    "describe",
    "design_gains",
    "designed_nav",
    "discretize",
    "gains_from_kalman",
    "loop_steady_state",
    "nav_gain_table",
    "resolve_gains",
    "steady_state_kalman",
]
