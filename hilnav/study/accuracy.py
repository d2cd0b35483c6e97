"""How close a study's Monte Carlo rms comes to the exact rms, over many seeds (issue 14):
``hilnav montecarlo --check-exact 1:20``.

One seed says little about a sampling design: its ratio MC rms / exact rms is one draw of a random
variable. This runs the same scenario once per seed and gives, for every row with an exact value (the
linear rows' covariance recursion, the optimum's own P: :meth:`hilnav.study.stats.StudyStats.exact_summary`) and every
window and quantity, the distribution of that ratio over the seeds: mean, standard deviation, range and
the fraction of seeds within ±:data:`TOLERANCE` of 1 (the issue's 5 %). Compare the designs by running it
with ``--sampling iid`` and ``--sampling stratified`` on the same seeds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

from hilnav.parallel import Engine
from hilnav.study.parts import run_studies
from hilnav.study.scenario import Scenario

#: the issue's target: the Monte Carlo rms within 5 % of the exact one
TOLERANCE = 0.05
WINDOWS = ("whole", "outage")
QUANTITIES = ("altitude_m", "velocity_mps")


def parse_seeds(text: str) -> list[int]:
    """'A:B' (inclusive) or 'A,B,C' -> seeds; ValueError for anything else."""
    try:
        if ":" in text:
            a, b = (int(x) for x in text.split(":"))
            seeds = list(range(a, b + 1))
        else:
            seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"seeds {text!r}: expected FIRST:LAST or A,B,C (integers)") from None
    if len(seeds) < 2 or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {text!r}: need at least two distinct seeds >= 0")
    return seeds


def check_exact(scen: Scenario, seeds: Sequence[int],
                progress: Callable[[float], None] | None = None, engine: Engine | None = None) -> dict[str, Any]:
    """The scenario at each seed; per row with an exact value, window and quantity: the exact rms and the
    ratios over the seeds with their summary (module docstring). The seeds (and their runs, in parts)
    run on ``engine`` (hilnav.study.parts); a seed that fails is a RuntimeError naming it (the check is
    over the seeds asked for, or it is not the check)."""
    studies = run_studies([dataclasses.replace(scen, seed=seed) for seed in seeds], engine or Engine(), progress,
                          curves=False)
    bad = [f"seed {seed}: {res.error}" for seed, res in zip(seeds, studies, strict=True) if not res.ok]
    if bad:
        raise RuntimeError("; ".join(bad))
    per_seed = [res.value.exact_summary() for res in studies]
    rows: dict[str, Any] = {}
    for name in per_seed[0]:
        rows[name] = {}
        for w in WINDOWS:
            if per_seed[0][name][w] is None:
                rows[name][w] = None
                continue
            rows[name][w] = {}
            for q in QUANTITIES:
                ratios = [ps[name][w][q]["ratio"] for ps in per_seed]
                mean = sum(ratios) / len(ratios)
                sd = math.sqrt(sum((r - mean) ** 2 for r in ratios) / (len(ratios) - 1))
                rows[name][w][q] = {
                    "exact_rms": per_seed[0][name][w][q]["exact_rms"],
                    "ratios": ratios,
                    "mean": mean, "sd": sd, "min": min(ratios), "max": max(ratios),
                    "within": sum(abs(r - 1.0) <= TOLERANCE for r in ratios) / len(ratios),
                }
    return {"sampling": scen.sampling, "runs": scen.runs, "seeds": list(seeds), "tolerance": TOLERANCE,
            "rows": rows}


def format_check(rep: dict[str, Any]) -> str:
    """The summary as a table: one line per row, window and quantity."""
    tol = rep["tolerance"]
    lines = [f"Monte Carlo rms / exact rms over {len(rep['seeds'])} seeds ({rep['seeds'][0]}..{rep['seeds'][-1]}), "
             f"{rep['runs']} runs each, {rep['sampling']} sampling",
             f"  {'row':<18} {'window':<7} {'quantity':<9} {'exact':>8} {'mean':>7} {'sd':>7} {'min':>7} "
             f"{'max':>7}  within ±{tol:.0%}"]
    for name, entry in rep["rows"].items():
        for w in WINDOWS:
            if entry[w] is None:
                continue
            for q in QUANTITIES:
                s = entry[w][q]
                lines.append(f"  {name:<18} {w:<7} {q.split('_')[0][:9]:<9} {s['exact_rms']:8.4f} {s['mean']:7.3f} "
                             f"{s['sd']:7.3f} {s['min']:7.3f} {s['max']:7.3f}  {s['within']:6.0%}")
    return "\n".join(lines) + "\n"
