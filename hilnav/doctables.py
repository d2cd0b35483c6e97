"""What ``hilnav docs`` generates: the golden commands and the tables made from their JSON.

A table function takes the golden outputs by name and returns Markdown; a doc asks for it with a
``<!-- generated: NAME -->`` block (see :mod:`hilnav.docgen`). Nothing in a generated block is typed
by hand, so a number in the docs is always the number the command gives.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hilnav.docgen import Golden, TableFn

#: The golden outputs. ``ci=False``: refreshed by ``hilnav docs --refresh`` only (too slow for the suite).
GOLDENS: tuple[Golden, ...] = (
    Golden("montecarlo_short", ("montecarlo", "--runs", "8", "--seed", "1", "--duration-s", "600",
                                "--no-progress", "--json", "{json}")),
    Golden("montecarlo_full", ("montecarlo", "--runs", "100", "--seed", "1", "--no-progress",
                               "--json", "{json}"), ci=False),
)


def _f(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return f"{x:+.1f} %"


def table2(goldens: Mapping[str, Any]) -> str:
    """Paper Table 2 as measured: outage and whole-run errors of every study row (100 runs, seed 1)."""
    mc = goldens["montecarlo_full"]
    lines = [
        f"{mc['runs']} runs, seed {mc['seed']}; errors are estimate minus truth, velocity up-positive.",
        "",
        "| row | outage alt rms (m) | outage alt max / min (m) | outage vel rms (m/s) | whole alt rms (m) "
        f"| outage alt vs {mc['reference_row']} (95 % CI) |",
        "|---|---|---|---|---|---|",
    ]
    for row, m in mc["modes"].items():
        o, w = m["outage"], m["whole"]
        imp = m["improvement"]["outage"]["altitude_m"]
        ci = f"{_pct(imp['pct'])} [{imp['pct_ci_low']:+.1f}, {imp['pct_ci_high']:+.1f}]"
        lines.append(
            f"| {row} | {_f(o['altitude_m']['rms'])} | {_f(o['altitude_m']['max'], 2)} / "
            f"{_f(o['altitude_m']['min'], 2)} | {_f(o['velocity_mps']['rms'])} | {_f(w['altitude_m']['rms'])} "
            f"| {ci if row != mc['reference_row'] else '—'} |"
        )
    return "\n".join(lines)


def nees(goldens: Mapping[str, Any]) -> str:
    """Pooled NEES of every study row (1.0 is a consistent filter)."""
    mc = goldens["montecarlo_full"]
    lines = ["| row | NEES altitude | NEES velocity |", "|---|---|---|"]
    for row, v in mc["nees"].items():
        lines.append(f"| {row} | {_f(v['altitude'], 2)} | {_f(v['velocity'], 2)} |")
    return "\n".join(lines)


TABLES: dict[str, TableFn] = {
    "table2": table2,
    "nees": nees,
}
