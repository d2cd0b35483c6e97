"""The vertical channel's parameters (:class:`ChannelParams`): the numbers its equations need, derived
once from a NavConfig, frozen. One filter's are floats; a batch's are per element where the configs of a
batch may differ (:data:`PER_ELEMENT`: modes and gain sets) and shared otherwise (the noise model, gates).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilnav.nav.config import NavConfig
from hilnav.nav.laws import Law

# parameters that may differ between the filters of one batch (modes and gain sets)
PER_ELEMENT = ("c1", "c2", "c3", "c1kf", "c2kf", "law", "kalman", "b", "xc", "min_ratio")


@dataclass(frozen=True, slots=True)
class ChannelParams:
    """The numbers the equations need, derived once from a NavConfig (:meth:`of`). For one filter every
    field is a float (``law`` a :class:`Law`, ``kalman`` a bool); for a batch (:meth:`batched`) the
    fields of :data:`PER_ELEMENT` are arrays of shape (N,) and the others one value shared by the batch.
    The bias walk's online estimate (``accel_bias_adapt_n``) is channel state (``VerticalChannel.qab``),
    not a parameter: ``qab`` here is the configured walk it starts from and is bounded around."""

    c1: Any
    c2: Any
    c3: Any
    c1kf: Any
    c2kf: Any
    law: Any  # the adaptive law of the outage gains (Law; a batch: an integer array of Law values)
    kalman: Any  # the ``kalman`` mode: a Kalman update of h, v, ab and bb on each baro sample
    b: Any
    xc: Any
    min_ratio: Any
    qa: float  # accelerometer white noise PSD from the per-sample sigma at its rate: q = sigma² / rate
    qab: float
    beta_a: float
    beta_b: float
    sig_b2: float
    r_baro: float
    r_gps_h: float
    r_gps_h_floor: float
    r_gps_v: float
    gate_baro: float
    gate_gps: float
    gate_reset: float
    reacq_n: int
    reacq_tol: float
    t_baro_max: float
    tau_o: float  # [H] house extension: the loop modes' baro offset follows GPS (0 = off, the paper's loop)
    adapt_n: int  # [H] online measurement-noise adaptation by covariance matching (0 = off)
    adapt_bound: float
    bias_adapt_n: int  # [H] online adaptation of qab (VerticalChannel._adapt_bias_walk; 0 = off)
    bias_adapt_bound: float
    # [H] the 1σ's consider terms (vertical.consider_var): 2σ_w² of the altitude wander, its τ, the
    # velocity's white acceleration PSD beyond the filter's own qa
    cons_h2: float
    cons_tau: float
    cons_v2: float
    p0: tuple[Any, Any, Any, Any]
    # one linear filter (law constant, not a batch): γ = 1 exactly and no spread, no quadrature. A batch
    # takes the quadrature's γ for every element (1 within 1e-15 for the constant law), one code path
    exact_linear: bool

    @classmethod
    def of(cls, cfg: NavConfig) -> ChannelParams:
        g = cfg.gains
        kf = cfg.kf_gains
        law = Law.parse(cfg.law)
        return cls(
            c1=g.c1, c2=g.c2, c3=g.c3, c1kf=kf.c1, c2kf=kf.c2,
            law=law, kalman=cfg.mode == "kalman",
            b=cfg.b_per_m, xc=cfg.sinh_clamp_x, min_ratio=cfg.adaptive_min_ratio,
            qa=cfg.accel_noise_mps2**2 / cfg.accel_rate_hz,
            qab=cfg.accel_bias_rw_mps2_sqrt_s**2,
            beta_a=0.0,  # accel error as random walk + random constant (Table 1: a constant bias)
            beta_b=1.0 / cfg.baro_bias_tau_s,
            sig_b2=cfg.baro_bias_sigma_m**2,
            r_baro=cfg.baro_noise_m**2,
            r_gps_h=cfg.gps_alt_noise_m**2,
            r_gps_h_floor=cfg.gps_alt_noise_floor_m**2,
            r_gps_v=max(cfg.gps_vel_noise_mps, cfg.gps_vel_noise_floor_mps) ** 2,
            gate_baro=cfg.baro_gate_m,
            gate_gps=cfg.gps_gate_sigma,
            gate_reset=cfg.gate_reset_s,
            reacq_n=cfg.reacquire_samples,
            reacq_tol=cfg.reacquire_tol_m,
            t_baro_max=cfg.max_baro_interval_s,
            tau_o=cfg.baro_offset_tau_s,
            adapt_n=cfg.noise_adapt_n,
            adapt_bound=cfg.noise_adapt_bound,
            bias_adapt_n=cfg.accel_bias_adapt_n,
            bias_adapt_bound=cfg.accel_bias_adapt_bound,
            cons_h2=2.0 * cfg.outage_alt_wander_m**2,
            cons_tau=cfg.outage_alt_wander_tau_s,
            cons_v2=max(cfg.outage_vrw_mps_sqrt_s**2 - cfg.accel_noise_mps2**2 / cfg.accel_rate_hz, 0.0),
            p0=(cfg.init_alt_sigma_m**2, cfg.init_vz_sigma_mps**2, cfg.accel_bias_sigma_mps2**2,
                cfg.baro_bias_sigma_m**2),
            exact_linear=law is Law.CONSTANT,
        )

    @classmethod
    def batched(cls, configs: Sequence[NavConfig]) -> ChannelParams:
        """One batch's parameters: per element those of :data:`PER_ELEMENT`, the rest shared (ValueError
        when they differ, or when a config asks for what the batch does not run: the online adaptations)."""
        for i, c in enumerate(configs):
            if c.noise_adapt_n > 0 or c.accel_bias_adapt_n > 0:
                raise ValueError(
                    f"VerticalChannel.batch does not run the online adaptations: config {i} has noise_adapt_n = "
                    f"{c.noise_adapt_n} and accel_bias_adapt_n = {c.accel_bias_adapt_n}; set both to 0 for a "
                    "batch, or run that config with VerticalChannel.single")
        per = [cls.of(c) for c in configs]
        out: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            key = f.name
            if key == "p0":
                out[key] = tuple(np.array([q.p0[i] for q in per]) for i in range(4))
            elif key == "exact_linear":
                out[key] = False
            elif key in PER_ELEMENT:
                out[key] = np.array([getattr(q, key) for q in per])
            else:  # the same for the whole batch (noise model, gates): a float, cheaper and simpler
                values = {getattr(q, key) for q in per}
                if len(values) != 1:
                    raise ValueError(f"all configs of a batch must share {key}; got {sorted(values)}")
                out[key] = values.pop()
        return cls(**out)


__all__ = ["PER_ELEMENT", "ChannelParams"]
