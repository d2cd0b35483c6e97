"""The figures the docs show, each drawn by a real ``hilnav`` command (``hilnav docs --figures``).

A :class:`Figure` runs ``hilnav ARGV`` with ``{dir}`` a scratch folder and ``{data}`` the shared flight
data, then copies the PNGs it names from the scratch folder to ``docs/figures/``. A figure whose data is
absent is skipped and said so. Pictures are not compared in the tests (a PNG changes with the
matplotlib version); the numbers they show are, through the golden outputs.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from hilnav.cli import main
from hilnav.doctables import FLIGHTS

FIGURE_DIR = Path("docs") / "figures"


@dataclass(frozen=True)
class Figure:
    argv: tuple[str, ...]
    #: file in the scratch folder -> name under docs/figures
    files: tuple[tuple[str, str], ...]
    needs: tuple[str, ...] = ()


FIGURES: tuple[Figure, ...] = (
    # the README's picture and replay.md's chart: the corpus evaluation (one flight's outage, the ratios)
    Figure(("evaluate", *(f"{{data}}/{f}" for f in FLIGHTS), "--mode", "all", "--no-progress", "--plot", "{dir}"),
           (("pxf_copter_14-11-2014_118_52.png", "flight_outage.png"), ("ratios.png", "evaluate_ratios.png")),
           needs=FLIGHTS),
    Figure(("replay", "{data}/log171.bin", "--to", "215", "--outage", "120:150", "--mode", "all",
            "--plot", "{dir}/log171.png"), (("log171.png", "replay_log171.png"),), needs=("log171.bin",)),
    Figure(("replay", "{data}/log171.bin", "--preset", "paper", "--to", "215", "--outage", "120:150",
            "--mode", "all", "--plot", "{dir}/log171.png"), (("log171.png", "replay_log171_paper.png"),),
           needs=("log171.bin",)),
    Figure(("replay", "{data}/sample_px4_events.ulg", "--outage", "12:20", "--mode", "all",
            "--plot", "{dir}/px4.png"), (("px4.png", "replay_px4_sitl.png"),), needs=("sample_px4_events.ulg",)),
    Figure(("replay", "{data}/log171.bin", "--preset", "paper-experiment", "--to", "215", "--plot", "{dir}/pe.png"),
           (("pe_fig8.png", "paper_experiment_fig8.png"), ("pe_fig4.png", "paper_experiment_fig4.png")),
           needs=("log171.bin",)),
    Figure(("montecarlo", "--runs", "100", "--seed", "1", "--no-progress", "--plot", "{dir}"),
           (("profile.png", "study_profile.png"), ("rms_all.png", "study_rms_all.png"),
            ("rms_adaptive.png", "study_rms_adaptive.png"), ("loop.png", "study_fig4_loop.png"))),
    # the sweeps: 20 runs a point (each point is a whole study), enough to show the trends
    Figure(("montecarlo", "--runs", "20", "--seed", "1", "--no-progress", "--sweep-outage", "10:120:10",
            "--plot", "{dir}"), (("sweep.png", "study_sweep_outage.png"),)),
    Figure(("montecarlo", "--runs", "20", "--seed", "1", "--no-progress", "--rows", "constant,tanh,sinh",
            "--sweep", "nav.dmax_m=0.5:3.5:0.25", "--plot", "{dir}"), (("sweep.png", "study_sweep_dmax.png"),)),
)


def draw_all(root: Path, data: Path, only: tuple[str, ...] = ()) -> list[Path]:
    """Draw every figure whose data is there (only those writing one of ``only``, if given); the paths."""
    out_dir = root / FIGURE_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for fig in FIGURES:
        if not all((data / n).exists() for n in fig.needs):
            continue
        if only and not any(dst in only for _, dst in fig.files):
            continue
        with tempfile.TemporaryDirectory(prefix="hilnav-fig-") as tmp:
            argv = [a.format(dir=tmp, data=str(data)) for a in fig.argv]
            with contextlib.redirect_stdout(io.StringIO()):
                rc = main(argv)
            if rc != 0:
                raise RuntimeError(f"figure: `hilnav {' '.join(argv)}` exited {rc}")
            for src, dst in fig.files:
                target = out_dir / dst
                shutil.copyfile(Path(tmp) / src, target)
                written.append(target)
    return written
