"""The study's machine-readable report and the outage-length sweep.

The report holds only what the seed and the scenario determine (no wall time, no date), so the same
seed gives the same JSON bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

from hilnav.errstats import clean_json
from hilnav.parallel import Engine
from hilnav.study.parts import iter_studies
from hilnav.study.scenario import OPTIMUM_ROW, Scenario, scenario_to_mapping, with_outage_length
from hilnav.study.stats import StudyStats
from hilnav.study.table import QUANTITIES, excess_over

#: the paper's Table 2 (SPEC §7) as (max, min, rms); its velocity is the *down* velocity
PAPER_TABLE2: dict[str, dict[str, tuple[float, float, float]]] = {
    "constant": {"altitude_m": (4.49, -3.7, 1.11), "velocity_down_mps": (3.09, -2.37, 0.66)},
    "tanh": {"altitude_m": (3.28, -3.1, 0.91), "velocity_down_mps": (3.11, -2.9, 0.43)},
    "sinh": {"altitude_m": (2.75, -2.5, 0.78), "velocity_down_mps": (2.8, -1.8, 0.31)},
}


def build_report(result: StudyStats) -> dict[str, Any]:
    """{"runs", "seed", "modes": {row: {"whole"|"outage": {quantity: {max, min, rms}}, "improvement"}}, ...}."""
    sc = result.scenario
    modes = result.summary()
    return clean_json({
        "runs": sc.runs,
        "seed": sc.seed,
        "sampling": sc.sampling,
        "reference_row": sc.reference_row,
        "confidence": sc.confidence,
        "error_convention": "estimate minus truth; velocity up-positive (the paper's down-velocity error "
                            "is its negative)",
        "modes": modes,
        "nees": result.nees(),
        "exact": result.exact_summary(),
        "exact_note": result.exact_note,
        "excess": excess_over(modes, ("kalman", OPTIMUM_ROW)),
        "model_mismatch": sc.model_mismatch(),
        "refused": [list(r) for r in sc.refused],
        "counters": result.counters,
        "paper_table2": {k: {q: dict(zip(("max", "min", "rms"), v)) for q, v in m.items()}
                         for k, m in PAPER_TABLE2.items()},
        "scenario": scenario_to_mapping(sc),
    })


def dumps_report(report: dict[str, Any]) -> str:
    """The report as JSON text (stable key order, newline at the end)."""
    return json.dumps(report, indent=2, allow_nan=False) + "\n"


def parse_range(text: str) -> list[float]:
    """'START:STOP:STEP' (inclusive of STOP) or 'A,B,C' -> a list of values.

    Whether a value suits its key is for the scenario to say (an outage of 0 s does not fit, a
    negative noise is refused), with the key named.
    """
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not (step > 0 and stop >= start and all(math.isfinite(x) for x in parts)):
                raise ValueError
            n = math.floor((stop - start) / step + 1e-9) + 1
            return [start + i * step for i in range(n)]
        values = [float(p) for p in text.split(",") if p.strip()]
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError
        return values
    except ValueError:
        raise ValueError(
            f"{text!r}: expected START:STOP:STEP (e.g. 10:120:10, STEP > 0, STOP >= START) "
            "or a comma list of numbers"
        ) from None


#: the key of the outage-length sweep (the other sweeps name a scenario key)
OUTAGE_KEY = "outage_length_s"


def outage_sweep(scen: Scenario, lengths_s: Sequence[float]) -> list[tuple[float, Scenario]]:
    """One scenario per outage length, each window keeping its start; a length that does not fit is
    refused (ValueError) before any work."""
    return [(length_s, with_outage_length(scen, length_s)) for length_s in lengths_s]


def run_sweep(
    points: Sequence[tuple[float, Scenario]],
    progress: Callable[[float], None] | None = None,
    engine: Engine | None = None,
) -> list[dict[str, Any]]:
    """The study once per (value, scenario) point; one entry per point with the per-row summary.

    Every point has the scenario's seed, so the runs see the same draws at every point (the error
    models do not depend on the swept key unless it is an error model's): the sweep is paired across
    points as well as across rows. The points (and their runs, in parts) run on ``engine``
    (hilnav.study.parts; default this process); a point that fails has ``error`` and no ``modes``.
    """
    # a sweep tabulates the Monte Carlo rms only: the exact covariances are not computed per point.
    # Each point is summarised as soon as its units are in and its reductions dropped: the caller
    # holds about one point's (192 bytes per run and row) at a time, not the whole sweep's
    scens = [dataclasses.replace(sc, exact=False) for _, sc in points]
    out: list[dict[str, Any]] = [{} for _ in points]
    for i, res in iter_studies(scens, engine or Engine(), progress, curves=False):
        value, sc = points[i]
        entry: dict[str, Any] = {"value": value, "outages": [list(w) for w in sc.outages],
                                 "modes": res.value.summary() if res.ok else {},
                                 "refused": {name: why for name, why in sc.refused}}
        if not res.ok:
            entry["error"] = res.error
        out[i] = entry
        del res
    return out


def build_sweep_report(scen: Scenario, key: str, points: list[dict[str, Any]]) -> dict[str, Any]:
    """{"runs", "seed", "sweep": {"key", "points": [{"value", "outages", "modes"}]}, "scenario"}."""
    return clean_json({
        "runs": scen.runs,
        "seed": scen.seed,
        "reference_row": scen.reference_row,
        "confidence": scen.confidence,
        "sweep": {"key": key, "points": points},
        "scenario": scenario_to_mapping(scen),
    })


def format_sweep(points: list[dict[str, Any]], key: str, reference: str) -> str:
    """Outage rms per row versus the swept value, with the paired improvement over the reference."""
    names = sweep_names(points)
    lines = []
    width = max(10, len(key))
    for q, label in QUANTITIES:
        lines.append(f"outage rms, {label}; in brackets the improvement over {reference}")
        lines.append(f"  {key:>{width}} " + "".join(f"{n:>22}" for n in names))
        for p in points:
            cells = []
            for n in names:
                if "error" in p:
                    cells.append(f"{'failed':>22}")
                    continue
                if n in p.get("refused", {}):
                    cells.append(f"{'refused':>22}")
                    continue
                o = p["modes"][n]["outage"]
                if o is None:
                    cells.append(f"{'-':>22}")
                    continue
                imp = p["modes"][n]["improvement"]["outage"][q]["pct"]
                cells.append(f"{o[q]['rms']:>12.3f} ({imp:+6.1f}%)")
            lines.append(f"  {p['value']:>{width}g} " + "".join(cells))
        lines.append("")
    for p in points:
        for n, why in p.get("refused", {}).items():
            lines.append(f"refused at {key} = {p['value']:g}: {n}: {why}")
        if "error" in p:
            lines.append(f"failed at {key} = {p['value']:g}: {p['error']}")
    return "\n".join(lines).rstrip() + "\n"


def sweep_names(points: list[dict[str, Any]]) -> list[str]:
    """Every row of the sweep, run or refused, in the order of first appearance."""
    names: list[str] = []
    for p in points:
        for n in [*p["modes"], *p.get("refused", {})]:
            if n not in names:
                names.append(n)
    return names
