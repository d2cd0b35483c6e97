"""The shared flight logs (../shared/data, or where HILNAV_DATA says) for the importer tests, each read once
per session; a test that needs one skips when it is absent."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

from hilnav.logdata import LogData
from hilnav.nav import NavConfig
from hilnav.replay.detect import load_log
from hilnav.samples import BaroSample, GpsFix, ImuSample

DATA = Path(os.environ.get("HILNAV_DATA", str(Path(__file__).resolve().parents[3] / "shared" / "data")))
DF = DATA / "log171.bin"
UL = DATA / "sample_px4_events.ulg"
DEFAULT_MODE = NavConfig().mode
DF_CUT_S = 215.0  # log171 crashes at ~220 s (data README)


def need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} not present")


@pytest.fixture(scope="session")
def df_log() -> LogData:
    need(DF)
    return load_log(DF)


@pytest.fixture(scope="session")
def ul_log() -> LogData:
    need(UL)
    return load_log(UL)


def streams(log: LogData) -> tuple[list[ImuSample], list[BaroSample], list[GpsFix]]:
    imu = [s for s in log.samples if type(s) is ImuSample]
    baro = [s for s in log.samples if type(s) is BaroSample]
    gps = [s for s in log.samples if type(s) is GpsFix]
    return imu, baro, gps  # type: ignore[return-value]


def as_text(log: LogData) -> str:
    """What a LogData holds but its path, as text: repr of a float is exact, and a NaN equals itself there."""
    ref = log.reference
    parts = [log.format, [dataclasses.astuple(s) for s in log.samples], log.counters, log.rates_hz, log.notes,
             None if ref is None else (ref.name, ref.t_s.tolist(), ref.alt_m.tolist(), ref.vz_down_mps.tolist(),
                                       ref.max_gap_s)]
    return repr(parts)
