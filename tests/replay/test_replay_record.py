"""The recording format: lossless round trip, rotation, flush policy, crash safety, damage handling."""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import signal
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilnav.replay import record
from hilnav.replay.record import (
    HEADER_LEN,
    LAYOUTS,
    Recorder,
    RecordingError,
    read_recording,
    recording_files,
)
from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution, builder

NAN = math.nan


def _items(n: int) -> list[object]:
    out: list[object] = []
    for i in range(n):
        t = 0.005 * i
        out.append(ImuSample(t, 0.1 * i, -0.2, -9.81, 1e-3, -2e-3, 3e-3, 30.0 + i * 1e-3, "imu0"))
        if i % 10 == 0:
            out.append(BaroSample(t + 1e-4, 95000.0 - i, 25.0, 512.25 + i * 0.01, "baro0"))
        if i % 20 == 5:
            out.append(GpsFix(t + 2e-4, 3, 45.1, 14.2, 530.0 + i, 0.1, -0.2, 0.3, 11, 0.9, 1.3, 0.4, 0.05, "gps0"))
        if i % 20 == 15:
            out.append(GpsFix(t + 2e-4, 0))  # no fix: NaN fields, num_sv 0
        out.append(NavSolution(t, 530.0 + i, -0.5, 0.3, 0.02, "sinh" if i % 2 else "tanh", "nav", i % 3 == 0,
                               c1=0.03, c2=3.124e-4, c3=1.2e-6))
    return out


def _same(a: list[object], b: list[object]) -> bool:
    # repr is exact for floats and equal for NaN, unlike ==
    return [repr(x) for x in a] == [repr(x) for x in b]


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_layouts_follow_the_dataclasses_field_by_field() -> None:
    codes = {float: "d", int: "hHI", bool: "?", str: "s"}
    for code, cls, text in record._LAYOUTS:
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        assert len(text) == len(names), f"{cls.__name__}: add the new field to the format (new VERSION)"
        for name, c in zip(names, text):
            assert c in codes[hints[name]], f"{cls.__name__}.{name}: code {c} for {hints[name]}"
        assert LAYOUTS[code].cls is cls


def test_round_trip_is_lossless_including_nan(tmp_path: Path) -> None:
    items = _items(300)
    with Recorder(tmp_path, meta={"nav": {"mode": "sinh"}}) as rec:
        for it in items:
            rec.write(it)  # type: ignore[arg-type]
    reader = read_recording(tmp_path)
    back = list(reader)
    assert _same(back, items)
    assert reader.counters["records"] == len(items) == rec.records
    assert reader.counters["torn_tails"] == reader.counters["crc_errors"] == 0
    assert reader.counters["unclosed_files"] == 0
    assert reader.meta == [{"nav": {"mode": "sinh"}}]


def test_rotation_by_size_and_every_file_reads_alone(tmp_path: Path) -> None:
    items = _items(2000)
    with Recorder(tmp_path, max_file_bytes=20_000, meta={"run": 1}) as rec:
        for it in items:
            rec.write(it)  # type: ignore[arg-type]
    files = recording_files(tmp_path)
    assert len(files) == rec.files > 5
    assert all(p.stat().st_size <= 20_000 for p in files)
    assert _same(list(read_recording(tmp_path)), items)
    # the string table and the META are repeated in each file
    alone = read_recording(files[3])
    part = list(alone)
    assert part and all(not getattr(x, "device_id", "x").startswith("?") for x in part)
    assert alone.counters["unknown_strings"] == 0 and alone.meta == [{"run": 1}]


def test_types_filter_skips_solutions_but_checks_them(tmp_path: Path) -> None:
    items = _items(100)
    with Recorder(tmp_path) as rec:
        for it in items:
            rec.write(it)  # type: ignore[arg-type]
    reader = read_recording(tmp_path, types=(ImuSample, BaroSample, GpsFix))
    back = list(reader)
    assert _same(back, [x for x in items if not isinstance(x, NavSolution)])


def _reference_reader(path: Path) -> record.RecordingReader:
    """A reader with its quick path off: every record goes through the general path and the
    dataclass's own constructor, the reference the quick path must match exactly."""
    reader = read_recording(path)
    reader._batch = False
    return reader


def test_fast_path_builds_exactly_what_the_general_path_builds(tmp_path: Path) -> None:
    items = _items(300)
    with Recorder(tmp_path, max_file_bytes=20_000) as rec:
        for it in items:
            rec.write(it)  # type: ignore[arg-type]
    fast, ref = read_recording(tmp_path), _reference_reader(tmp_path)
    got, want = list(fast), list(ref)
    assert [type(x) for x in got] == [type(x) for x in want] == [type(x) for x in items]
    assert _same(got, want) and _same(got, items)
    assert fast.counters == ref.counters and fast.meta == ref.meta


def test_builder_gives_the_frozen_class_itself() -> None:
    imu = ImuSample(1.5, 0.1, -0.2, -9.81, 1e-3, -2e-3, 3e-3, 30.0, "imu7")
    built = builder(ImuSample)(*dataclasses.astuple(imu))
    assert type(built) is ImuSample and built == imu and hash(built) == hash(imu) and repr(built) == repr(imu)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.t_s = 2.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        built.extra = 1  # type: ignore[attr-defined]
    assert dataclasses.replace(built, t_s=2.0).t_s == 2.0

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: float

    with pytest.raises(TypeError, match="slots dataclass"):
        builder(NoSlots)


def test_flush_follows_the_clock_not_every_write(tmp_path: Path) -> None:
    clock = Clock()
    rec = Recorder(tmp_path, flush_interval_s=1.0, fsync_interval_s=None, clock=clock)
    path = rec.path
    assert path is not None
    items = _items(50)
    for it in items[:20]:
        rec.write(it)  # type: ignore[arg-type]
    assert path.stat().st_size == HEADER_LEN  # the header is out at once; samples are in the buffer
    clock.t += 1.0
    rec.write(items[20])  # type: ignore[arg-type]
    flushed = path.stat().st_size
    # one flush for the header at open, one after the clock passed 1 s; no fsync
    assert flushed > HEADER_LEN and rec.counters["flushes"] == 2 and rec.counters["fsyncs"] == 0
    # a reader now sees exactly what was flushed, and that the file is not closed
    reader = read_recording(tmp_path)
    assert _same(list(reader), items[:21])
    assert reader.counters["unclosed_files"] == 1 and reader.counters["torn_tails"] == 0
    rec.close()
    rec.write(items[21])  # type: ignore[arg-type]
    assert rec.dropped == 1
    assert rec.fsyncs == 1  # at close even with fsync_interval_s=None


def test_fsync_interval(tmp_path: Path) -> None:
    clock = Clock()
    rec = Recorder(tmp_path, flush_interval_s=1.0, fsync_interval_s=3.0, clock=clock)
    items = _items(10)
    for it in items:
        clock.t += 1.0
        rec.write(it)  # type: ignore[arg-type]
    assert rec.flushes == 1 + len(items)  # the header, then every write (1 s apart)
    assert rec.fsyncs == len(items) // 3
    rec.close()


_WRITER = r"""
import sys
from hilnav.replay.record import Recorder
sys.path.insert(0, {tests!r})
from test_replay_record import _items
items = _items(400)
rec = Recorder({dir!r}, flush_interval_s=1e9, fsync_interval_s=None, clock=lambda: 0.0)
for it in items[:{n1}]:
    rec.write(it)
rec.flush()
for it in items[{n1}:]:
    rec.write(it)   # buffered, never flushed
print("flushed", flush=True)
sys.stdin.read()    # wait to be killed
"""


def test_sigkill_keeps_everything_up_to_the_last_flush(tmp_path: Path) -> None:
    n1 = 250
    script = _WRITER.format(tests=str(Path(__file__).parent), dir=str(tmp_path), n1=n1)
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"flushed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    reader = read_recording(tmp_path)
    back = list(reader)
    expected = [x for x in _items(400)]
    # items[:n1] of the writer's list: n1 counts items, not IMU steps
    assert _same(back, expected[:n1])
    assert reader.counters["unclosed_files"] == 1
    assert reader.counters["torn_tails"] == 0


def _write(tmp_path: Path, items: list[object]) -> Path:
    with Recorder(tmp_path) as rec:
        for it in items:
            rec.write(it)  # type: ignore[arg-type]
    assert rec.path is not None
    return rec.path


@pytest.mark.parametrize("cut", [1, 3, 7, 12, 40, 75])
def test_torn_tail_is_skipped_and_counted(tmp_path: Path, cut: int) -> None:
    items = _items(30)
    path = _write(tmp_path, items)
    data = path.read_bytes()
    # drop the END record (16 bytes) and `cut` bytes of the last solution record
    path.write_bytes(data[: len(data) - 16 - cut])
    reader = read_recording(tmp_path)
    back = list(reader)
    assert _same(back, items[:-1])
    assert reader.counters["torn_tails"] == 1
    assert reader.counters["unclosed_files"] == 1
    assert reader.counters["crc_errors"] == 0


def test_garbage_tail_and_damaged_middle_record(tmp_path: Path) -> None:
    items = _items(30)
    path = _write(tmp_path, items)
    data = bytearray(path.read_bytes())
    # flip one payload byte of a record in the middle: find the 10th record start
    off = HEADER_LEN
    starts = []
    while off < len(data):
        length = int.from_bytes(data[off + 2 : off + 4], "little")
        starts.append(off)
        off += 8 + length
    victim = starts[len(starts) // 2]
    data[victim + 6] ^= 0xFF
    data += b"\xa5\x10\xff\xff garbage after a crash"
    path.write_bytes(bytes(data))
    reader = read_recording(tmp_path)
    back = list(reader)
    assert len(back) == len(items) - 1
    assert reader.counters["crc_errors"] == 1
    assert reader.counters["torn_tails"] == 1
    assert reader.counters["skipped_bytes"] > 0


def test_not_a_recording_and_other_versions(tmp_path: Path) -> None:
    items = _items(5)
    _write(tmp_path, items)
    (tmp_path / "000009.hrec").write_bytes(b"this is not a recording at all, not even close")
    reader = read_recording(tmp_path)
    assert _same(list(reader), items)
    assert reader.counters["bad_headers"] == 1
    newer = tmp_path / "v3"
    path = _write(newer, items)
    data = bytearray(path.read_bytes())
    data[8:10] = (3).to_bytes(2, "little")
    import zlib

    data[28:32] = zlib.crc32(bytes(data[:28])).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="version 3"):
        list(read_recording(newer))
    with pytest.raises(RecordingError, match="no such recording"):
        read_recording(tmp_path / "absent")


def test_a_new_recorder_never_overwrites(tmp_path: Path) -> None:
    a, b = _items(5), _items(7)
    _write(tmp_path, a)
    _write(tmp_path, b)
    reader = read_recording(tmp_path)
    assert _same(list(reader), a + b)
    assert len(recording_files(tmp_path)) == 2


def test_write_errors_are_counted_not_raised(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    clock = Clock()
    rec = Recorder(tmp_path, flush_interval_s=1.0, fsync_interval_s=None, clock=clock)
    items = _items(20)
    real_write = os.write

    def full(fd: int, data: bytes) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(record.os, "write", full)
    for it in items[:10]:
        rec.write(it)  # type: ignore[arg-type]
    rec.flush()
    assert rec.dropped == 10 and rec.write_errors == 1 and "No space" in rec.last_error
    monkeypatch.setattr(record.os, "write", real_write)
    for it in items[10:]:
        rec.write(it)  # type: ignore[arg-type]
    rec.close()
    reader = read_recording(tmp_path)
    assert _same(list(reader), items[10:])
    assert rec.records == len(items) - 10
    assert reader.counters["bad_headers"] == reader.counters["unknown_strings"] == 0


def test_strings_declared_again_after_a_dropped_buffer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A failed flush drops the string declarations with the records: the file then declares the
    same indices again for other strings. The quick path hands over at the second declaration and
    the general path reads on with the new table: both give the items that reached the file."""
    clock = Clock()
    rec = Recorder(tmp_path, flush_interval_s=1.0, fsync_interval_s=None, clock=clock)
    items = _items(60)
    n_first = 40
    for it in items[:n_first]:
        rec.write(it)  # type: ignore[arg-type]
    rec.flush()
    real_write = os.write

    def full(fd: int, data: bytes) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(record.os, "write", full)
    rec.write(items[n_first])  # type: ignore[arg-type]  # dropped, and the string table with it
    rec.flush()
    monkeypatch.setattr(record.os, "write", real_write)
    # GPS fixes first: "gps0" becomes string 0, which was "imu0"
    rest = sorted(items[n_first:], key=lambda x: not isinstance(x, GpsFix))  # stable
    for it in rest:
        rec.write(it)  # type: ignore[arg-type]
    rec.close()
    reader, ref = read_recording(tmp_path), _reference_reader(tmp_path)
    back = list(reader)
    assert _same(back, items[:n_first] + rest) and _same(back, list(ref))
    assert reader.counters == ref.counters and reader.counters["unknown_strings"] == 0
    data = recording_files(tmp_path)[0].read_bytes()
    assert data.count(b"\x00\x00gps0") == 1 and data.count(b"\x00\x00imu0") == 1  # index 0: imu0, then gps0


def test_fsync_zero_means_never_as_in_the_service_config(tmp_path: Path) -> None:
    clock = Clock()
    rec = Recorder(tmp_path, fsync_interval_s=0, clock=clock)
    for it in _items(5):
        clock.t += 100.0
        rec.write(it)  # type: ignore[arg-type]
    assert rec.fsyncs == 0
    rec.close()
    assert rec.fsyncs == 1
    with pytest.raises(ValueError, match="fsync_interval_s"):
        Recorder(tmp_path, fsync_interval_s=-1.0)
    with pytest.raises(ValueError, match="max_file_bytes"):
        Recorder(tmp_path, max_file_bytes=100)


_FUZZ_ITEMS = _items(40)


def _matches(got: object, want: object) -> bool:
    """Equal field by field; a string whose declaration was lost ("?N", counted) matches any."""
    if type(got) is not type(want):
        return False
    for f in dataclasses.fields(got):  # type: ignore[arg-type]
        a, b = getattr(got, f.name), getattr(want, f.name)
        if isinstance(a, str) and a.startswith("?"):
            continue
        if repr(a) != repr(b):
            return False
    return True


def _fuzz_file(tmp: Path) -> bytes:
    with Recorder(tmp) as rec:
        for it in _FUZZ_ITEMS:
            rec.write(it)  # type: ignore[arg-type]
    assert rec.path is not None
    return rec.path.read_bytes()


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    cut=st.integers(min_value=HEADER_LEN, max_value=10_000),
    flips=st.lists(st.tuples(st.integers(min_value=HEADER_LEN, max_value=10_000), st.integers(1, 255)),
                   max_size=5),
)
def test_damage_never_raises_and_yields_only_real_items(tmp_path: Path, cut: int, flips: list[tuple[int, int]]) -> None:
    """Any truncation and byte damage: no exception, and what comes back is a subsequence of
    what was written (a CRC-32 per record makes a false record practically impossible)."""
    d = tmp_path / f"f{cut}-{len(flips)}-{abs(hash(tuple(flips)))}"
    data = bytearray(_fuzz_file(d))
    data = data[: min(cut, len(data))]
    for pos, mask in flips:
        if pos < len(data):
            data[pos] ^= mask
    path = recording_files(d)[0]
    path.write_bytes(bytes(data))
    reader = read_recording(d)
    back = list(reader)
    ref = _reference_reader(d)
    assert _same(back, list(ref)) and reader.counters == ref.counters  # the fast path changes nothing
    written = _FUZZ_ITEMS
    it = iter(written)
    assert all(any(_matches(b, w) for w in it) for b in back)  # in order, each one of the written items
    damaged = reader.counters["torn_tails"] + reader.counters["crc_errors"] + reader.counters["unknown_strings"]
    if len(back) < len(written):
        assert damaged > 0 or reader.counters["unclosed_files"] == 1


def test_a_file_that_cannot_be_created_drops_and_retries(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    clock = Clock()
    rec = Recorder(tmp_path, max_file_bytes=5000, flush_interval_s=1.0, fsync_interval_s=None, clock=clock)
    items = _items(200)
    real_open = os.open
    fail = {"on": True}

    def no_space(path: object, flags: int, mode: int = 0o777) -> int:
        if fail["on"]:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_open(path, flags, mode)  # type: ignore[arg-type]

    monkeypatch.setattr(record.os, "open", no_space)
    written = 0
    for it in items:
        clock.t += 0.1
        rec.write(it)  # type: ignore[arg-type]
        written += 1
        if rec.files == 1 and rec.dropped:
            break
    assert rec.dropped > 0 and "cannot create" in rec.last_error
    assert len(rec._buf) < 20_000  # never grows without bound while there is no file
    fail["on"] = False
    for it in items[written:]:
        clock.t += 0.1
        rec.write(it)  # type: ignore[arg-type]
    rec.close()
    reader = read_recording(tmp_path)
    back = list(reader)
    assert rec.files >= 2 and reader.counters["bad_headers"] == reader.counters["unknown_strings"] == 0
    assert len(back) == rec.records and rec.records + rec.dropped == len(items)


def test_an_unwritable_directory_is_refused_at_once(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError, match="cannot create recording directory"):
        Recorder(blocker / "rec")


def test_one_crc_over_a_run_of_records_holds_only_if_every_record_does(tmp_path: Path) -> None:
    path = _write(tmp_path, _items(50))
    data = path.read_bytes()
    offs, lengths = [], []
    off = HEADER_LEN
    while off < len(data):
        offs.append(off)
        lengths.append(int.from_bytes(data[off + 2 : off + 4], "little"))
        off += 8 + lengths[-1]
    o, n = np.array(offs), np.array(lengths)
    assert record._crcs_hold(data, o, n, len(data))
    for victim in (offs[3] + 5, offs[len(offs) // 2], offs[-2] + 8 + lengths[-2] - 1, len(data) - 1):
        damaged = bytearray(data)
        damaged[victim] ^= 0x10  # a payload byte, a sync byte, a stored CRC byte, the last byte
        assert not record._crcs_hold(bytes(damaged), o, n, len(data))


def test_the_chain_is_the_walk_up_to_the_first_record_without_a_sync_byte(tmp_path: Path) -> None:
    """record._chain (numpy) against record._walk (the loop over the records' length fields)."""
    with Recorder(tmp_path) as rec:
        for it in _items(400):
            rec.write(it)  # type: ignore[arg-type]
    assert rec.path is not None
    clean = rec.path.read_bytes()
    assert record._chain(clean, HEADER_LEN) == record._walk(clean, HEADER_LEN)
    offs, end = record._walk(clean, HEADER_LEN)
    assert end == len(clean) and len(offs) > 400
    rng = np.random.default_rng(3)
    variants = [clean[:cut] for cut in (HEADER_LEN, HEADER_LEN + 5, offs[100] + 3, offs[200], len(clean) - 1)]
    for _ in range(40):
        data = bytearray(clean)
        at = offs[int(rng.integers(1, len(offs)))] + int(rng.integers(0, 4))  # a sync, type or length byte
        data[at] ^= int(rng.integers(1, 256))
        variants.append(bytes(data))
    found = 0
    for data in variants:
        walk = record._walk(data, HEADER_LEN)
        chain = record._chain(data, HEADER_LEN)
        if chain is None:
            continue  # left to the walk
        found += 1
        assert chain[0] == walk[0][: len(chain[0])]
        if len(chain[0]) < len(walk[0]):  # it stopped at a record the walk took: one without its sync byte
            assert data[chain[1]] != record.SYNC and chain[1] == walk[0][len(chain[0])]
        else:
            assert chain[1] == walk[1]
    assert found > 5  # the cut files at least (damage in the middle is mostly left to the walk)
