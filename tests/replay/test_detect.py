"""hilnav.replay.detect: a log recognised by its first bytes (not its extension), refusals that name the file,
and a hilnav recording imported as LogData in its recorded order with its solutions as the reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hilnav.replay.detect import DATAFLASH_MAGIC, ULOG_MAGIC, LogFormatError, detect_format, load_log, read_hilnav
from hilnav.replay.record import MAGIC, Recorder
from hilnav.samples import PHASE_NAV, BaroSample, GpsFix, ImuSample, NavSolution


@pytest.mark.parametrize(("head", "kind"), [
    (ULOG_MAGIC + b"\x00" * 9, "ulog"), (DATAFLASH_MAGIC + b"\x80", "dataflash"),
    (b"\n  FMT, 128, 89, FMT", "dataflash"), (MAGIC, "hilnav"),
])
def test_the_content_decides_the_format(tmp_path: Path, head: bytes, kind: str) -> None:
    path = tmp_path / "flight.txt"  # an extension that says nothing
    path.write_bytes(head)
    assert detect_format(path) == kind


def test_what_is_not_a_log_is_refused_by_name(tmp_path: Path) -> None:
    junk = tmp_path / "notes.bin"
    junk.write_bytes(b"hello world, not a log")
    with pytest.raises(LogFormatError, match=r"notes\.bin: not a log hilnav can replay \(first bytes 68 65 6c"):
        detect_format(junk)
    with pytest.raises(LogFormatError, match=r"missing\.ulg: no such file; pass a \.bin, \.ulg"):
        detect_format(tmp_path / "missing.ulg")
    empty_dir = tmp_path / "rec"
    empty_dir.mkdir()
    with pytest.raises(LogFormatError, match=r"a directory without \.hrec files is not a hilnav recording"):
        detect_format(empty_dir)


def record(directory: Path, n: int = 400) -> list[object]:
    items: list[object] = []
    for i in range(n):
        t = 0.005 * i
        items.append(ImuSample(t, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 30.0, "imu0"))
        if i % 4 == 0:
            items.append(BaroSample(t + 1e-4, 95000.0, 25.0, 540.0, "baro0"))
        if i % 20 == 0:
            items.append(GpsFix(t + 2e-4, 3, 45.1, 14.2, 541.0, 0.0, 0.0, 0.1, 11, 0.9, 1.3, 0.4, 0.05, "gps0"))
        if i % 10 == 0:
            phase = PHASE_NAV if i >= 200 else "align"
            items.append(NavSolution(t, 540.0 + 0.001 * i, -0.1, 0.3, 0.02, "sinh", phase, True))
    with Recorder(directory, meta={"run": "test"}) as rec:
        for it in items:
            rec.write(it)  # type: ignore[arg-type]
    return items


def test_a_recording_reads_in_recorded_order_with_its_solutions_as_reference(tmp_path: Path) -> None:
    items = record(tmp_path / "rec")
    log = read_hilnav(tmp_path / "rec")
    assert log.format == "hilnav" and [repr(s) for s in log.samples] == [
        repr(s) for s in items if type(s) is not NavSolution]
    assert log.counters["imu_samples"] == 400 and log.rates_hz["imu"] == pytest.approx(200.0)
    assert log.reference is not None and log.reference.t_s[0] == pytest.approx(1.0)  # only the nav phase
    assert np.allclose(log.reference.alt_m, [540.0 + 0.001 * i for i in range(200, 400, 10)])
    assert len(log.recorded) == 40 and any("recording meta" in n for n in log.notes)


def test_a_recording_without_solutions_keeps_its_order_and_counts_each_streams_irregularities(
        tmp_path: Path) -> None:
    imu = [ImuSample(t, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0) for t in (0.0, 0.005, 0.005, 0.01, 0.015)]
    baro = [BaroSample(t, 95000.0, 25.0, 540.0) for t in (0.001, 0.021, 0.011, 0.031)]
    gps = [GpsFix(0.002, 3, alt_msl_m=541.0), GpsFix(0.102, 3, alt_msl_m=541.0)]
    items = [imu[0], baro[0], gps[0], imu[1], imu[2], baro[1], imu[3], baro[2], imu[4], baro[3], gps[1]]
    with Recorder(tmp_path / "rec") as rec:
        for it in items:
            rec.write(it)
    log = read_hilnav(tmp_path / "rec")
    assert [repr(s) for s in log.samples] == [repr(s) for s in items]  # as recorded: not sorted, nothing dropped
    assert log.recorded == [] and log.reference is None
    c = log.counters
    assert (c["imu_samples"], c["baro_samples"], c["gps_samples"]) == (5, 4, 2)
    assert c["imu_duplicates"] == 1 and "imu_out_of_order" not in c
    assert c["baro_out_of_order"] == 1 and "baro_duplicates" not in c
    assert log.rates_hz["imu"] == pytest.approx(200.0) and log.rates_hz["gps"] == pytest.approx(10.0)


def test_load_log_notes_an_extension_that_disagrees(tmp_path: Path) -> None:
    record(tmp_path / "rec")
    assert not any("whatever the extension" in n for n in load_log(tmp_path / "rec").notes)
    one = sorted((tmp_path / "rec").iterdir())[0]
    renamed = tmp_path / "flight.ulg"
    renamed.write_bytes(one.read_bytes())
    assert any("the content is hilnav, whatever the extension .ulg says" in n for n in load_log(renamed).notes)
