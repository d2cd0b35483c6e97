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

FIGURE_DIR = Path("docs") / "figures"


@dataclass(frozen=True)
class Figure:
    argv: tuple[str, ...]
    #: file in the scratch folder -> name under docs/figures
    files: tuple[tuple[str, str], ...]
    needs: tuple[str, ...] = ()


FIGURES: tuple[Figure, ...] = (
    Figure(("montecarlo", "--runs", "100", "--seed", "1", "--no-progress", "--plot", "{dir}"),
           (("profile.png", "study_profile.png"), ("rms_all.png", "study_rms_all.png"),
            ("rms_adaptive.png", "study_rms_adaptive.png"))),
    Figure(("montecarlo", "--runs", "30", "--seed", "1", "--no-progress", "--sweep-outage", "10:120:10",
            "--plot", "{dir}"), (("sweep_outage.png", "study_sweep_outage.png"),)),
    Figure(("montecarlo", "--runs", "30", "--seed", "1", "--no-progress", "--rows", "constant,tanh,sinh",
            "--sweep", "nav.dmax_m=0.5:2.5:0.25", "--plot", "{dir}"), (("sweep_dmax.png", "study_sweep_dmax.png"),)),
)


def draw_all(root: Path, data: Path) -> list[Path]:
    """Draw every figure whose data is there; the paths written."""
    from hilnav.cli import main

    out_dir = root / FIGURE_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for fig in FIGURES:
        if not all((data / n).exists() for n in fig.needs):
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
