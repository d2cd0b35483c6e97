"""``hilnav calibrate``: identify the sensors' noise model from a static recording (issue 8).

Sources: the service's own recording (``--recording DIR``, written by the service's recorder while
the vehicle stands still); a capture on the spot (``--live``: the service runs for ``--minutes`` with
the real drivers, or with ``--sim-devices`` the register-level device simulators on the static truth,
recording into a directory that is then read back); or a capture from the simulator's error models
alone (``--sim``, fast, the ground truth of the tests).

Output: a human-readable summary (or ``--json``), the ``[nav]`` noise section for the service's config
(``--out FILE.toml``; ``--with-gains`` adds the gains designed from it), and the Allan deviation figure
(``--plot FILE.png``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hilnav.configload import ConfigError, dumps_toml, from_mapping, read_toml
from hilnav.samples import FIX_3D, BaroSample, GpsFix, ImuSample

HELP = "identify the sensors' noise model (Allan deviation) from a static recording or the simulator"

#: rates of the simulator capture (SPEC §7 [A]: IMU 100 Hz, baro 10 Hz, GPS 10 Hz)
SIM_IMU_HZ = 100.0
SIM_BARO_HZ = 10.0
SIM_GPS_HZ = 10.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hilnav.replay.fetch import SOURCE_HELP

    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--recording", metavar="DIR",
                     help=f"a recording of the service (directory or .hrec file) taken while standing still: "
                          f"{SOURCE_HELP}")
    src.add_argument("--sim", action="store_true",
                     help="capture a static recording from the simulator's sensor error models")
    src.add_argument("--live", action="store_true",
                     help="run the service for --minutes and record (real drivers: keep the vehicle still)")
    p.add_argument("--minutes", type=float, default=10.0, metavar="MIN",
                   help="length of the --sim or --live capture (default 10 min; the baro bias needs ~1 h or more)")
    p.add_argument("--config", metavar="TOML", help="with --live: the service config (devices, [nav] ...)")
    p.add_argument("--sim-devices", action="store_true",
                   help="with --live: the register-level device simulators on the static truth, not the hardware")
    p.add_argument("--speed", type=float, default=5.0,
                   help="with --live --sim-devices: simulated time per real second (default 5)")
    p.add_argument("--keep", metavar="DIR", help="with --live: record into DIR and keep it (default: a temporary one)")
    p.add_argument("--sim-errors", metavar="TOML",
                   help="the simulator's error settings: [imu] (sim.errmodels.ImuErrors), [baro] (BaroErrors), "
                   "[gps] (GpsErrors); Table 1 by default")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulator capture and of the bootstrap")
    p.add_argument("--base", metavar="TOML",
                   help="config whose [nav] noise keys are kept where the recording cannot measure them "
                   "(default: the built-in defaults)")
    p.add_argument("--out", metavar="TOML", help="write the [nav] noise section to this file")
    p.add_argument("--with-gains", choices=("constant", "tanh", "sinh"), metavar="LAW",
                   help="also write the gains designed from the noise model for this law (constant, tanh, sinh)")
    p.add_argument("--dmax", type=float, default=2.0, metavar="M",
                   help="Dmax of the outage set with --with-gains (default 2 m, SPEC §5)")
    p.add_argument("--baro-rate", type=float, default=None, metavar="HZ",
                   help="baro rate of the gain design (default: the recording's own)")
    p.add_argument("--bootstrap", type=int, default=30, metavar="N",
                   help="bootstrap runs of the confidence intervals (default 30)")
    p.add_argument("--confidence", type=float, default=0.95, help="confidence level of the intervals (0.95)")
    from hilnav.cli import add_json_argument

    add_json_argument(p, "the report")
    p.add_argument("--plot", metavar="PNG", help="draw the Allan deviation curves with the fitted slopes")


def read_recording_samples(path: str | Path) -> Any:
    """The sensor samples of a service recording (hilnav.replay.record), in recorded order."""
    from hilnav.replay.record import read_recording

    return read_recording(path, (ImuSample, BaroSample, GpsFix))


def sim_errors_from_file(path: str | None) -> tuple[Any, Any, Any]:
    """(ImuErrors, BaroErrors, GpsErrors) from a TOML file's [imu], [baro], [gps] tables, or Table 1."""
    from sim.errmodels import BaroErrors, GpsErrors, ImuErrors

    if path is None:
        return ImuErrors(), BaroErrors(), GpsErrors()
    data = read_toml(path)
    unknown = sorted(set(data) - {"imu", "baro", "gps"})
    if unknown:
        raise ConfigError(unknown[0], path, "unknown table; the simulator's error settings are [imu], [baro], [gps]")
    return (from_mapping(ImuErrors, data.get("imu", {}), path, "imu"),
            from_mapping(BaroErrors, data.get("baro", {}), path, "baro"),
            from_mapping(GpsErrors, data.get("gps", {}), path, "gps"))


def capture_sim_static(minutes: float, seed: int = 0, errors: tuple[Any, Any, Any] | None = None,
                       imu_hz: float = SIM_IMU_HZ, baro_hz: float = SIM_BARO_HZ,
                       gps_hz: float = SIM_GPS_HZ) -> list[ImuSample | BaroSample | GpsFix]:
    """A static recording from the simulator: the "static" truth (a motionless vehicle with a small
    random tilt) through the IMU, baro and GPS error models, as the service's sample types in time order."""
    from hilnav.atmosphere import isa_pressure_pa, isa_temperature_c
    from sim.errmodels import BaroErrorModel, GpsErrorModel, ImuErrorModel
    from sim.world import TruthWorld

    if not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"--minutes must be a positive number, got {minutes!r}")
    imu_err, baro_err, gps_err = errors if errors is not None else sim_errors_from_file(None)
    duration_s = 60.0 * minutes
    world = TruthWorld("static", seed=seed)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    t_imu = np.arange(0.0, duration_s, 1.0 / imu_hz)
    f_b, w_b = world.imu_truth(t_imu)
    acc, gyr = ImuErrorModel(imu_err, rng).apply(f_b, w_b, 1.0 / imu_hz)
    state = world.state(0.0)
    t_baro = np.arange(0.0, duration_s, 1.0 / baro_hz)
    alt_b = BaroErrorModel(baro_err, rng).apply(np.full(t_baro.size, state.alt_msl_m), 1.0 / baro_hz)
    t_gps = np.arange(0.0, duration_s, 1.0 / gps_hz)
    gps = GpsErrorModel(gps_err, rng)
    alt_g = gps.alt.apply(np.full(t_gps.size, state.alt_msl_m), 1.0 / gps_hz)
    vz_g = gps.vz.apply(np.full(t_gps.size, state.vz_down_mps), 1.0 / gps_hz)
    temp_c = float(isa_temperature_c(state.alt_msl_m))
    pressure = isa_pressure_pa(alt_b)
    items: list[tuple[float, int, ImuSample | BaroSample | GpsFix]] = []
    for i, t in enumerate(t_imu):
        ax, ay, az = (float(v) for v in acc[i])
        gx, gy, gz = (float(v) for v in gyr[i])
        items.append((float(t), 0, ImuSample(float(t), ax, ay, az, gx, gy, gz, temp_c)))
    for i, t in enumerate(t_baro):
        items.append((float(t), 1, BaroSample(float(t), float(pressure[i]), temp_c, float(alt_b[i]))))
    for i, t in enumerate(t_gps):
        items.append((float(t), 2, GpsFix(float(t), FIX_3D, state.lat_deg, state.lon_deg, float(alt_g[i]),
                                          0.0, 0.0, float(vz_g[i]), num_sv=12)))
    items.sort(key=lambda it: (it[0], it[1]))
    return [it[2] for it in items]


def capture_live(minutes: float, config_path: str | None, sim_devices: bool, speed: float,
                 record_dir: str | Path) -> Path:
    """Run the service for ``minutes`` of service time with its recorder on ``record_dir`` and return the
    directory. With ``sim_devices`` the service runs on its register-level simulators with the "static"
    truth profile at ``speed`` × real time (the drivers cannot tell); otherwise on the real devices of
    the config, and the vehicle must stand still."""
    import dataclasses

    from hilnav.config import load
    from hilnav.daemon import run_service

    if not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"--minutes must be a positive number, got {minutes!r}")
    cfg = load(config_path)
    cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, dir=str(record_dir)))
    if sim_devices:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, profile="static", speed=speed))
    rc = run_service(cfg, sim=sim_devices, duration_s=60.0 * minutes,
                     config_source=config_path or "<defaults> (hilnav calibrate --live)")
    if rc != 0:
        raise RuntimeError(f"the service stopped with status {rc} before the capture was complete (see its log)")
    return Path(record_dir)


def _base_noise(path: str | None) -> Any:
    from hilnav.calib.model import load_noise
    from hilnav.nav.noise import NoiseModel

    return NoiseModel() if path is None else load_noise(path)


def run(args: argparse.Namespace) -> int:
    try:
        from hilnav.calib.identify import identify_static
    except ImportError as exc:  # allantools is the 'calibrate' extra
        print(f"hilnav calibrate: {exc}; install the extra: pip install 'hilnav[calibrate]'", file=sys.stderr)
        return 2
    from hilnav.nav.design import design_gains, nav_gain_table

    if not 0 < args.confidence < 1:
        print("hilnav calibrate: --confidence must be within (0, 1), e.g. 0.95", file=sys.stderr)
        return 2
    if args.bootstrap < 3:
        print("hilnav calibrate: --bootstrap needs at least 3 runs", file=sys.stderr)
        return 2
    base = _base_noise(args.base)
    tmp: Any = None
    if args.live:
        import tempfile

        if args.keep:
            record_dir = Path(args.keep)
        else:
            tmp = tempfile.TemporaryDirectory(prefix="hilnav-calibrate-")
            record_dir = Path(tmp.name)
        try:
            capture_live(args.minutes, args.config, args.sim_devices, args.speed, record_dir)
        except (RuntimeError, ValueError) as exc:
            print(f"hilnav calibrate: {exc}", file=sys.stderr)
            return 1
        samples_live: Any = list(read_recording_samples(record_dir))
        if tmp is not None:
            tmp.cleanup()
        where = "simulated devices" if args.sim_devices else "the real devices"
        source = f"live capture, {args.minutes:g} min on {where}" + (f", kept in {record_dir}" if args.keep else "")
    if args.live:
        samples: Any = samples_live
    elif args.sim:
        samples = capture_sim_static(args.minutes, args.seed, sim_errors_from_file(args.sim_errors))
        source = f"simulator, {args.minutes:g} min static, seed {args.seed}"
    else:
        from hilnav.replay.fetch import is_url, local_path

        try:
            path = local_path(args.recording)  # a URL's copy in the cache, or the path
        except (OSError, ValueError) as exc:
            print(f"hilnav calibrate: {exc}", file=sys.stderr)
            return 2
        shown = args.recording if is_url(args.recording) else path  # the name, not the cache's copy
        if not path.exists():
            print(f"hilnav calibrate: recording {shown} not found; record one with the service standing still "
                  "(hilnav run --record DIR) or capture one with --live", file=sys.stderr)
            return 2
        samples = read_recording_samples(path)
        source = f"recording {shown}"
    rng = np.random.default_rng(args.seed)
    try:
        report = identify_static(samples, base, rng, args.confidence, args.bootstrap)
    except ValueError as exc:
        print(f"hilnav calibrate: {exc}", file=sys.stderr)
        return 1
    out: dict[str, Any] = {"source": source, **report.as_json()}
    design = None
    if args.with_gains is not None:
        baro_rate = args.baro_rate or (report.baro.timing.rate_hz if report.baro is not None else 10.0)
        design = design_gains(report.noise, args.dmax, baro_rate)
        out["gains"] = nav_gain_table(design, args.with_gains)
        out["gains_stable"] = design.stable
    if args.out:
        text = report.nav_toml()
        if design is not None:
            text += (f"# gains designed from this noise model for the {args.with_gains} law "
                     f"(hilnav gains --from-noise {args.out}); stable: {design.stable}\n")
            text += dumps_toml({"nav": nav_gain_table(design, args.with_gains)}).split("\n", 1)[1]
        Path(args.out).write_text(text, encoding="utf-8")
    if args.plot:
        try:
            from hilnav.calib.plot import plot_report
        except ImportError as exc:
            print(f"hilnav calibrate: --plot needs matplotlib ({exc}): pip install 'hilnav[plot]'", file=sys.stderr)
            return 2
        plot_report(report, args.plot)
    if args.json:
        from hilnav.cli import write_json_output

        write_json_output(out, args.json)
    if args.json != "-":
        print(f"source: {source}")
        print(report.summary())
        if design is not None:
            print(f"designed gains ({args.with_gains}): " + ", ".join(f"{k} = {v:.6g}" for k, v in
                                                                  out["gains"].items() if isinstance(v, float)))
        if args.out:
            print(f"wrote {args.out}")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0
