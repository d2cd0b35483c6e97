"""``hilnav bench``: the project's speed figures (benchmarks are not tests).

* ``nav``: the estimator's cost per IMU sample — attitude + vertical channel + the baro and GPS updates
  amortised over the IMU samples — at the service's default rates (IMU 200 Hz, baro 50 Hz, GPS 10 Hz),
  median over blocks of 1000 IMU samples (at least 100k samples), for each mode; and, in the same run,
  the same three-state vertical filter written with FilterPy's ``KalmanFilter`` (the yardstick a Python
  user would reach for; needs the ``bench`` extra).
* ``study``: 100 runs of the default Monte Carlo scenario, all modes (hilnav.study.bench).
* ``replay``: replay speed of hilnav's own recording and of the shared flight logs (hilnav.replay.bench).
* ``service``: ``hilnav --sim`` in real time: CPU, wake-ups, latency, the SIGTERM stop.
* ``parallel``: Monte Carlo runs and evaluated logs per second over ``--jobs`` local processes or a Dask
  cluster (``--dask``), beside one process (hilnav.parallelbench).
* ``flood``: ``hilnav --sim`` on udpin with a signed, pinned ground station under five flood kinds
  (hilnav.telemetry.floodbench): ALTITUDE's share of its rate, its longest gap, requests answered.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from hilnav.bench import BLOCK, run_nav, run_service, runner_floor, verdicts

HELP = "measure the estimator's cost per IMU sample, the Monte Carlo study's and replay's speed"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--what", default="nav,study,replay,parallel",
                   help="comma-separated: nav, study, replay, parallel, service, flood (default "
                   "nav,study,replay,parallel; service "
                   "runs hilnav --sim for --service-seconds at real time, flood for about 2 minutes)")
    p.add_argument("--service-seconds", type=float, default=60.0, help="length of the service measurement")
    p.add_argument("--service-config", metavar="PATH", default=None,
                   help="a configuration file the service measurement runs with (default: the defaults)")
    p.add_argument("--seconds", type=float, default=600.0,
                   help="simulated seconds for the nav benchmark (600 s at 200 Hz = 120k IMU samples)")
    from hilnav.cli import add_json_argument
    from hilnav.parallel import add_engine_arguments

    add_engine_arguments(p)
    add_json_argument(p, "the figures")


def run(args: argparse.Namespace) -> int:
    what = {w.strip() for w in args.what.split(",") if w.strip()}
    unknown = what - {"nav", "study", "replay", "parallel", "service", "flood"}
    if unknown:
        print(f"hilnav bench: unknown --what {', '.join(sorted(unknown))}; choose from nav, study, replay, parallel, "
              "service, flood")
        return 2
    out: dict[str, Any] = {}
    if "nav" in what:
        out["nav"] = r = run_nav(args.seconds)
        print(f"estimator, {r['imu_samples']} IMU samples at 200 Hz (baro 50 Hz, GPS 10 Hz), "
              f"median µs per IMU sample over {r['blocks']} blocks of {BLOCK}, every contender's block j in turn "
              "(each block's order rotated):")
        for mode, v in r["modes"].items():
            print(f"  {mode:9s} update {v['update_us_per_imu_sample']:6.2f}   "
                  f"+ NavSolution at 50 Hz {v['update_plus_solution_at_50hz_us']:6.2f}   "
                  f"NavSolution every sample {v['step_with_solution_us_per_imu_sample']:6.2f}")
        fp = r["filterpy_us_per_imu_sample"]
        if fp is None:
            print("  FilterPy yardstick: not installed (pip install 'hilnav[bench]')")
        else:
            print(f"  FilterPy KalmanFilter yardstick {fp:6.2f}  → hilnav is "
                  + ", ".join(f"{m} {s}×" for m, s in r["speedup_vs_filterpy"].items()) + " faster")
        print(f"  the arithmetic floor (the same float operations on locals, nothing else) "
              f"{r['floor_us_per_imu_sample']:6.2f}"
              + (f"  → {r['floor_speedup_vs_filterpy']}× FilterPy" if fp is not None else "")
              + "; update ÷ floor " + ", ".join(f"{m} {v['update_over_floor']}" for m, v in r["modes"].items()))
        print(f"  the floor with a NavSolution at 50 Hz (the service's case at the least) "
              f"{r['floor_with_solution_at_50hz_us']:6.2f}")
    if "study" in what:
        from hilnav.parallelbench import core_speedup
        from hilnav.study.bench import run as study_bench

        out["study"] = study_bench(cores=core_speedup)
        print("Monte Carlo study:", json.dumps(out["study"]))
    if "replay" in what:
        from hilnav.replay.bench import run as replay_bench

        out["replay"] = replay_bench(floor=runner_floor)
        print("replay:", json.dumps(out["replay"]))
    if "parallel" in what:
        from hilnav.parallel import engine_from_args
        from hilnav.parallelbench import run as parallel_bench

        out["parallel"] = r = parallel_bench(engine_from_args(args))
        mc = r["montecarlo"]
        print(f"parallel ({r['jobs']} jobs{', dask ' + r['dask'] if r['dask'] else ''}; load "
              f"{r['load_average_before_after']}): montecarlo {mc['runs']} runs x {mc['rows']} rows "
              f"{mc['engine_s']:.1f} s ({mc['runs_per_s']:.1f} runs/s; one process {mc['one_process_s']:.1f} s, "
              f"{mc['speedup']:.2f}x, bit-identical {mc['bit_identical']})"
              + (f"; evaluate {r['evaluate']['logs']} logs {r['evaluate']['engine_s']:.1f} s "
                 f"({r['evaluate']['logs_per_s']:.2f} logs/s)" if "evaluate" in r else "")
              + (f"; the cores give {r['cores']['speedup']:.2f}× at once (a pure-Python loop alone and on "
                 f"{r['cores']['jobs']})" if "cores" in r and r["cores"]["jobs"] > 1 else ""))
    if "service" in what:
        out["service"] = r = run_service(args.service_seconds, config=args.service_config)
        print(f"service (hilnav --sim, real time, {r['seconds']:g} s): {r['cpu_percent_of_one_core']} % of one core "
              f"(target 5 %): " + ", ".join(f"{n} {t['cpu_percent']} % ({t['wakeups_per_s']:g} wake-ups/s)"
                                            for n, t in r["threads"].items()))
        print(f"  the same work on a virtual clock, back to back: {r['virtual_clock_cpu_percent']} % of one core")
        print(f"  latency sample→datagram median {r['latency_median_ms']} ms, p99 {r['latency_p99_ms']} ms "
              f"(target 5 ms), max {r['latency_max_ms']} ms, from 10 s after the first datagram (the whole run: "
              f"median {r['latency_whole_run_median_ms']} ms, p99 {r['latency_whole_run_p99_ms']} ms); a bare 15 ms "
              f"sleep here wakes late by p99 {r['host_sleep_15ms_late_p99_ms']} ms, "
              f"max {r['host_sleep_15ms_late_max_ms']} ms; that loop alone costs "
              f"{r['host_sleep_15ms_loop_cpu_percent']} % of a core")
        print(f"  SIGTERM to exit {r['sigterm_stop_s']} s (exit status {r['sigterm_exit_status']})")
    if "flood" in what:
        from hilnav.telemetry.floodbench import run as flood_bench

        out["flood"] = r = flood_bench()
        print(f"floods of {r['flood_datagrams_per_s']:g} datagrams/s for {r['flood_s']:g} s against hilnav --sim on "
              f"udpin (ALTITUDE {r['altitude_hz']:g} Hz; requests answered within {r['answer_window_s']:g} s):")
        for setup in ("signed_pinned", "unsigned_pinned"):
            for kind, f in r[setup].items():
                if kind == "service_mavlink_counters":
                    print(f"  {setup:15s} the service counted: {f}")
                    continue
                print(f"  {setup:15s} {kind:12s} ALTITUDE {f['altitude_percent_of_rate']:5.1f} % of its rate, "
                      f"longest gap {f['altitude_max_gap_ms']:6.1f} ms, {f['requests_answered']}/{f['requests']} "
                      "ground-station requests answered")
    out["verdicts"] = found = verdicts(out)
    if found:
        print("targets, each against the floor (a cost) or ceiling (a speed) measured in this run:")
        for v in found:
            floor = "no floor measured" if v["floor"] is None else f"{v['floor_is']}: {v['floor']:.4g}"
            print(f"  {v['status']:16s} {v['what']}: {v['measured']:.4g} (target {v['target']:g}; {floor})")
    if args.json:
        from hilnav.cli import write_json_output

        write_json_output(out, args.json)
    return 0
