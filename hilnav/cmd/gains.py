"""``hilnav gains``: pick the damping loop's coefficients (SPEC §4, §5).

From a time constant or three poles to C1, C2, C3; from C1, C2, C3 to poles, damping and the
Routh–Hurwitz verdict; the outage (KF) sets of tanh and sinh from Dmax; ``--from-noise`` designs the
gains as the steady-state Kalman gains of a noise model (``hilnav calibrate`` writes one).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from hilnav.nav.gains import (
    Gains,
    damping,
    gains_from_poles,
    gains_from_tau,
    gains_from_time_constants,
    kf_gains,
    poles,
    routh_hurwitz,
)
from hilnav.nav.gravity import C0_PER_S2

HELP = "design and check the damping loop's gains C1, C2, C3 (poles, stability, tanh/sinh outage sets)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--tau", type=float, metavar="S", help="triple real pole at -1/tau (eq. 5)")
    src.add_argument("--time-constants", type=float, nargs=3, metavar=("T1", "T2", "T3"),
                     help="three real poles at -1/T1, -1/T2, -1/T3 (eq. 5)")
    src.add_argument("--poles", type=complex, nargs=3, metavar="P",
                     help="three poles in 1/s, e.g. -0.0141 -0.00795+0.00468j -0.00795-0.00468j")
    src.add_argument("--from-noise", metavar="TOML",
                     help="steady-state Kalman gains of the noise model in this file ([nav] noise keys, "
                     "as written by `hilnav calibrate`)")
    p.add_argument("--c1", type=float, help="C1 (1/s)")
    p.add_argument("--c2", type=float, help="C2 (1/s², includes c0 = 2g/R0)")
    p.add_argument("--c3", type=float, help="C3 (1/s³)")
    p.add_argument("--dmax", type=float, default=2.0, metavar="M",
                   help="maximum expected altitude difference for the KF sets (default 2 m, SPEC §5)")
    p.add_argument("--b", type=float, default=1.0, help="law argument scale b (1/m), default 1")
    p.add_argument("--baro-rate", type=float, default=None, metavar="HZ",
                   help="with --from-noise: the baro rate the per-sample baro noise refers to (default: the "
                   "file's [nav] baro_rate_hz, else 10 Hz)")
    from hilnav.cli import add_json_argument

    add_json_argument(p, "the gains, poles and verdict")


def _pole_text(z: complex) -> str:
    if abs(z.imag) < 1e-15:
        return f"{z.real:.4g}"
    return f"{z.real:.4g} {'+' if z.imag > 0 else '-'} {abs(z.imag):.4g}j"


def report(g: Gains, dmax_m: float, b_per_m: float) -> dict[str, Any]:
    """Everything the command prints, as data."""
    p = poles(g)
    checks = routh_hurwitz(g)
    out: dict[str, Any] = {
        "gains": g.as_dict(),
        "c0_per_s2": C0_PER_S2,
        "poles_per_s": [[float(z.real), float(z.imag)] for z in p],
        "stable": all(ok for _, ok in checks),
        "routh_hurwitz": {name: ok for name, ok in checks},
        "damping": damping(g),
        "kf_sets": {},
        "dmax_m": dmax_m,
    }
    if out["stable"]:
        for law in ("tanh", "sinh"):
            kf = kf_gains(g, law, dmax_m, b_per_m)
            kchecks = routh_hurwitz(kf)
            out["kf_sets"][law] = {
                "gains": kf.as_dict(),
                "poles_per_s": [[float(z.real), float(z.imag)] for z in poles(kf)],
                "stable": all(ok for _, ok in kchecks),
            }
    return out


def describe(rep: dict[str, Any]) -> str:
    g = rep["gains"]
    lines = [
        f"C1 = {g['c1']:.6g} 1/s   C2 = {g['c2']:.6g} 1/s²   C3 = {g['c3']:.6g} 1/s³   (c0 = 2g/R0 = {C0_PER_S2:.4g})",
        "poles (1/s): " + ";  ".join(_pole_text(complex(re, im)) for re, im in rep["poles_per_s"]),
    ]
    d = rep["damping"]
    if "damping_ratio" in d:
        lines.append(
            f"complex pair: natural frequency {d['natural_frequency_radps']:.4g} rad/s, "
            f"damping ratio {d['damping_ratio']:.3f}, period {d['period_s']:.0f} s"
        )
    if d.get("real_pole_time_constants_s"):
        lines.append("real pole time constants: " + ", ".join(f"{t:.1f} s" for t in d["real_pole_time_constants_s"]))
    checks = rep["routh_hurwitz"].items()
    lines.append("Routh–Hurwitz: " + ", ".join(f"{k} {'ok' if v else 'FAILS'}" for k, v in checks))
    lines.append("verdict: " + ("stable" if rep["stable"] else "UNSTABLE — the service refuses these gains"))
    for law, kf in rep["kf_sets"].items():
        k = kf["gains"]
        lines.append(
            f"{law} KF set (Dmax {rep['dmax_m']:g} m): C1KF = {k['c1']:.4g}, C2KF = {k['c2']:.4g}, "
            f"C3KF = {k['c3']:.4g}; poles " + ";  ".join(_pole_text(complex(re, im)) for re, im in kf["poles_per_s"])
            + ("" if kf["stable"] else "  (UNSTABLE)")
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from hilnav.cli import write_json_output

    extra: dict[str, Any] = {}
    if args.from_noise:
        from hilnav.calib.model import design_from_file
        from hilnav.configload import from_mapping, read_toml
        from hilnav.nav.config import NavConfig
        from hilnav.nav.design import as_json
        from hilnav.nav.design import describe as describe_design

        if args.baro_rate is not None:
            rate = args.baro_rate
        else:  # the rate the file's per-sample baro noise refers to (hilnav calibrate writes it)
            nav = read_toml(args.from_noise).get("nav", {})
            rate = from_mapping(NavConfig, nav, args.from_noise, prefix="nav").baro_rate_hz if nav else 10.0
        if not rate > 0:
            print("hilnav gains: --baro-rate must be a positive rate in Hz", file=sys.stderr)
            return 2
        design = design_from_file(args.from_noise, dmax_m=args.dmax, baro_rate_hz=rate)
        if args.json:
            write_json_output(as_json(design), args.json)
        if args.json != "-":
            print(describe_design(design))
        return 0 if all(ok for _, ok in design.stability) else 1
    if args.tau is not None:
        if not args.tau > 0:
            print("hilnav gains: --tau must be a positive number of seconds", file=sys.stderr)
            return 2
        g = gains_from_tau(args.tau)
        extra["source"] = f"triple pole at -1/{args.tau:g} s"
    elif args.time_constants is not None:
        g = gains_from_time_constants(*args.time_constants)
        extra["source"] = "time constants"
    elif args.poles is not None:
        try:
            g = gains_from_poles(*args.poles)
        except ValueError as exc:
            print(f"hilnav gains: {exc}", file=sys.stderr)
            return 2
        extra["source"] = "poles"
    elif None not in (args.c1, args.c2, args.c3):
        g = Gains(args.c1, args.c2, args.c3)
        extra["source"] = "C1, C2, C3"
    else:
        print("hilnav gains: give --tau, --time-constants, --poles, --from-noise, or all of --c1 --c2 --c3 "
              "(e.g. `hilnav gains --tau 100`)", file=sys.stderr)
        return 2
    if not all(math.isfinite(v) for v in (g.c1, g.c2, g.c3)):
        print("hilnav gains: gains must be finite numbers", file=sys.stderr)
        return 2
    rep = report(g, args.dmax, args.b)
    rep.update(extra)
    if args.json:
        write_json_output(rep, args.json)
    if args.json != "-":
        print(describe(rep))
    return 0 if rep["stable"] else 1
