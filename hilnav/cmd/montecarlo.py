"""``hilnav montecarlo``: the paper's simulation study (SPEC §7), reproducible from a seed.

The scenario comes from a TOML file (``--scenario``; the layout is in hilnav.study.scenario) or the
SPEC §7 defaults; the options below change single keys on top of it, and ``--set KEY=VALUE`` changes any
key (``--set errors.baro_noise_m=2``, ``--set nav.dmax_m=3``, ``--set rates.gps_velocity=false``).
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path
from typing import Any, TextIO

from hilnav.configload import ConfigError, read_toml
from hilnav.parallel import add_engine_arguments, engine_from_args

HELP = "run the Monte Carlo study of the paper (SPEC §7): Table 2, figures, sweeps"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="TOML", help="scenario file (default: SPEC §7)")
    parser.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                        help="override one scenario key (dotted, value in TOML syntax); repeatable")
    parser.add_argument("--runs", type=int, help="number of Monte Carlo runs (default 100)")
    parser.add_argument("--seed", type=int, help="seed of the random draws (default 1)")
    parser.add_argument("--sampling", choices=("stratified", "iid"),
                        help="how the runs are drawn: stratified (the default: a Latin hypercube of the "
                             "per-run constants and the outage noise's principal directions, each run's law "
                             "unchanged; docs/study.md) or iid")
    parser.add_argument("--duration-s", type=float, help="length of the profile (default 600 s)")
    parser.add_argument("--outages", metavar="A:B,C:D",
                        help="GPS outage windows in s, e.g. 150:210,420:480, or 'none'")
    parser.add_argument("--rows", metavar="NAMES", help="compare only these rows, e.g. constant,sinh")
    parser.add_argument("--dmax-m", type=float, help="Dmax of the adaptive laws' design rule (nav.dmax_m)")
    sweep = parser.add_mutually_exclusive_group()
    sweep.add_argument("--sweep-outage", metavar="START:STOP:STEP",
                       help="instead of the table: outage length sweep, e.g. 10:120:10 (s; each "
                            "window keeps its start)")
    sweep.add_argument("--sweep", metavar="KEY=START:STOP:STEP",
                       help="instead of the table: sweep any scenario key, e.g. nav.dmax_m=1:2:0.25")
    sweep.add_argument("--check-exact", metavar="SEEDS",
                       help="instead of the table: the scenario at each seed (FIRST:LAST or A,B,C), and how "
                            "the Monte Carlo rms of the rows with an exact value compares with it (mean, sd, "
                            "range of the ratio, fraction of seeds within 5 %%)")
    add_engine_arguments(parser)
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON ('-' = stdout)")
    parser.add_argument("--plot", metavar="DIR", help="write the figures as PNG into DIR (needs matplotlib)")
    parser.add_argument("--dump-scenario", action="store_true",
                        help="print the effective scenario as TOML and exit")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")


def _parse_value(text: str) -> Any:
    """A TOML value (number, bool, array, quoted string); anything else is taken as a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _set_key(data: dict[str, Any], dotted: str, value: Any, source: str) -> None:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        child = node.setdefault(k, {})
        if not isinstance(child, dict):
            raise ConfigError(dotted, source, f"'{k}' is a value, not a table")
        node = child
    node[keys[-1]] = value


def _parse_outages(text: str) -> list[list[float]]:
    if text.strip().lower() in ("none", ""):
        return []
    windows = []
    for part in text.split(","):
        try:
            a, b = (float(x) for x in part.split(":"))
        except ValueError:
            raise ConfigError("outages", "--outages",
                              f"window {part!r}: expected START:END in seconds, e.g. 150:210") from None
        windows.append([a, b])
    return windows


def _mapping(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The scenario as a mapping: file (or defaults), then the options, then --set; and its source."""
    data: dict[str, Any] = read_toml(args.scenario) if args.scenario else {}
    source = f"{args.scenario or 'SPEC §7 defaults'} with command-line options"
    if args.runs is not None:
        data["runs"] = args.runs
    if args.seed is not None:
        data["seed"] = args.seed
    if args.sampling is not None:
        data["sampling"] = args.sampling
    if args.duration_s is not None:
        _set_key(data, "profile.duration_s", args.duration_s, source)
    if args.outages is not None:
        data["outages"] = _parse_outages(args.outages)
    if args.dmax_m is not None:
        _set_key(data, "nav.dmax_m", args.dmax_m, source)
    for item in args.overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(item, "--set", "expected KEY=VALUE, e.g. --set errors.baro_noise_m=2")
        _set_key(data, key.strip(), _parse_value(value.strip()), source)
    return data, source


def _scenario(args: argparse.Namespace, data: dict[str, Any], source: str) -> Any:
    from hilnav.study.scenario import scenario_from_mapping

    wanted = [n.strip() for n in args.rows.split(",") if n.strip()] if args.rows else None
    return scenario_from_mapping(data, source, only_rows=wanted)


def build_scenario(args: argparse.Namespace) -> Any:
    """The effective scenario: file (or defaults), then the options, then --set."""
    return _scenario(args, *_mapping(args))


def _sweep_points(args: argparse.Namespace, scen: Any) -> tuple[str, list[tuple[float, Any]]]:
    """(key, [(value, scenario)]) of --sweep-outage or --sweep; every point is built (and so
    validated) before any work."""
    import copy

    from hilnav.study import report

    if args.sweep_outage:
        try:
            return report.OUTAGE_KEY, report.outage_sweep(scen, report.parse_range(args.sweep_outage))
        except ValueError as exc:
            raise ConfigError("--sweep-outage", "command line", str(exc)) from None
    key, sep, spec = args.sweep.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(args.sweep, "--sweep", "expected KEY=START:STOP:STEP, e.g. nav.dmax_m=1:2:0.25")
    try:
        values = report.parse_range(spec)
    except ValueError as exc:
        raise ConfigError(key, "--sweep", str(exc)) from None
    data, source = _mapping(args)
    points = []
    for v in values:
        point = copy.deepcopy(data)
        # an integral value stays an integer, so that integer keys (runs, seed) can be swept too
        _set_key(point, key, int(v) if float(v).is_integer() else v, source)
        points.append((v, _scenario(args, point, f"{source}, --sweep {key}={v:g}")))
    return key, points


class ProgressBar:
    """A one-line bar on a terminal's stderr; nothing at all when stderr is not a tty (CI logs)."""

    def __init__(self, stream: TextIO, enabled: bool, label: str) -> None:
        self.stream = stream
        self.enabled = enabled and stream.isatty()
        self.label = label
        self.started = time.monotonic()

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        width = 30
        filled = round(width * min(max(fraction, 0.0), 1.0))
        elapsed = time.monotonic() - self.started
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{fraction:4.0%} {elapsed:5.1f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _write_json(path: str, text: str) -> None:
    from hilnav.cli import write_text_output

    if path != "-":
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_text_output(text, path)


def run(args: argparse.Namespace) -> int:
    from hilnav.study.scenario import scenario_toml

    scen = build_scenario(args)
    if args.dump_scenario:
        sys.stdout.write(scenario_toml(scen))
        return 0
    if args.plot:
        from hilnav.study.plots import matplotlib_missing

        problem = matplotlib_missing()
        if problem:
            print(f"hilnav montecarlo: {problem}", file=sys.stderr)
            return 2
    out = sys.stderr if args.json == "-" else sys.stdout  # keep stdout pure JSON for --json -
    bar = ProgressBar(sys.stderr, not args.no_progress, "montecarlo")
    started = time.perf_counter()
    try:
        _run(args, scen, out, bar)
    except RuntimeError as exc:  # a study's part failed, or --dask without distributed
        bar.close()
        print(f"hilnav montecarlo: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # no Dask scheduler at the address
        bar.close()
        print(f"hilnav montecarlo: {exc}", file=sys.stderr)
        return 2
    print(f"montecarlo: {time.perf_counter() - started:.1f} s wall", file=sys.stderr)
    return 0


def _run(args: argparse.Namespace, scen: Any, out: TextIO, bar: ProgressBar) -> None:
    from hilnav.study import report

    engine = engine_from_args(args)
    if args.check_exact:
        from hilnav.study import accuracy

        try:
            seeds = accuracy.parse_seeds(args.check_exact)
        except ValueError as exc:
            raise ConfigError("--check-exact", "command line", str(exc)) from None
        check = accuracy.check_exact(scen, seeds, bar, engine)
        bar.close()
        out.write(accuracy.format_check(check))
        if args.json:
            _write_json(args.json, report.dumps_report(check))
    elif args.sweep_outage or args.sweep:
        key, todo = _sweep_points(args, scen)
        points = report.run_sweep(todo, bar, engine)
        bar.close()
        out.write(report.format_sweep(points, key, scen.reference_row))
        if args.json:
            _write_json(args.json, report.dumps_report(report.build_sweep_report(scen, key, points)))
        if args.plot:
            from hilnav.study.plots import save_sweep_figure

            out.write(f"wrote {save_sweep_figure(points, key, args.plot, scen.runs)}\n")
    else:
        from hilnav.study.parts import run_studies
        from hilnav.study.table import format_extras, format_table

        (study,) = run_studies([scen], engine, bar)
        bar.close()
        if not study.ok:
            raise RuntimeError(f"the study failed: {study.error}")
        res = study.value
        rep = report.build_report(res)
        out.write(f"{scen.runs} runs x {len(scen.rows)} rows, seed {scen.seed}, {scen.sampling} sampling, "
                  f"{scen.profile.duration_s:g} s, outages {list(scen.outages)}, "
                  f"statistics after {scen.settle_s:g} s\n")
        out.write(format_table(rep["modes"], scen.reference_row, scen.confidence))
        out.write(format_extras(rep))
        rejected = {n: c for n, c in res.counters.items() if c.get("baro_rejected") or c.get("gps_rejected")}
        if rejected:
            out.write(f"rejected samples: {rejected}\n")
        if args.json:
            _write_json(args.json, report.dumps_report(rep))
        if args.plot:
            from hilnav.study.plots import save_figures

            for p in save_figures(res, args.plot):
                out.write(f"wrote {p}\n")
