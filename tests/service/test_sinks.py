"""The recorder sink: it writes off the event loop, counts what a full queue drops and survives write
errors; the runtime restores process state after it."""

from __future__ import annotations

import asyncio
import gc
import sys
import threading

import pytest

from hilnav.service.runtime import AsyncRuntime
from hilnav.service.sinks import RecorderSink


class _Clock:
    speed = 1.0

    @staticmethod
    def now() -> float:
        import time

        return time.monotonic()


def test_recorder_writes_off_the_event_loop_and_the_runtime_restores_process_state() -> None:
    written_on: set[int] = set()
    items: list[int] = []

    def write(item: int) -> None:
        written_on.add(threading.get_ident())
        items.append(item)

    closed = threading.Event()
    sink = RecorderSink(write, closed.set, interval_s=0.02)
    switch0, frozen0 = sys.getswitchinterval(), gc.get_freeze_count()

    async def main() -> int:
        rt = AsyncRuntime(_Clock())
        rt.bind()
        rt.start_worker("hilnav-rec", sink.step, sink.finish, wake=sink.wake)
        loop_thread = threading.get_ident()

        async def produce() -> None:
            for i in range(200):
                sink.put(i)  # on the loop: never blocks
                await asyncio.sleep(0.001)
            rt.stop()

        task = asyncio.create_task(produce())
        await rt.run(None)
        await task
        assert sys.getswitchinterval() == pytest.approx(switch0)  # untouched (no interpreter tricks)
        return loop_thread

    loop_thread = asyncio.run(main())
    assert items == list(range(200)) and closed.is_set()
    assert written_on and loop_thread not in written_on
    assert sink.counters()["dropped"] == 0 and sink.errors == 0
    assert gc.get_freeze_count() == frozen0  # nothing frozen


def test_recorder_sink_counts_what_a_full_queue_drops_and_survives_write_errors() -> None:
    def write(item: int) -> None:
        if item == 3:
            raise OSError(28, "No space left on device")

    sink = RecorderSink(write, lambda: None, maxlen=4)
    for i in range(10):
        sink.put(i)
    sink.step()
    c = sink.counters()
    assert c["dropped"] == 6 and c["written"] == 4 - 0 and c["errors"] == 0  # 6..9 kept, 3 pushed out
    sink.put(3)
    sink.step()
    assert sink.counters()["errors"] == 1
