"""The runtimes (asyncio and virtual): what they watch and stop watching, and the jobs they run off the loop."""

from __future__ import annotations

import asyncio
import socket
import threading

from hilnav.service.runtime import AsyncRuntime, VirtualRuntime
from sim.clock import VirtualClock

PERIOD_S = 0.01


def test_both_runtimes_stop_watching_a_bound_method() -> None:
    # sources pass ``self._on_readable``: a new bound-method object at each access, equal but not identical
    a, b = socket.socketpair()
    calls: list[int] = []

    class Reader:
        def on_readable(self) -> None:
            calls.append(len(a.recv(64)))

    reader = Reader()
    try:
        rt = VirtualRuntime(VirtualClock(), PERIOD_S)
        rt.watch(a.fileno(), reader.on_readable)
        b.send(b"x")
        rt.advance(PERIOD_S)
        rt.unwatch(a.fileno(), reader.on_readable)
        b.send(b"y")
        rt.advance(PERIOD_S)
        assert calls == [1]

        async def on_asyncio() -> bool:
            art = AsyncRuntime(VirtualClock())
            art.bind()
            art.watch(a.fileno(), reader.on_readable)
            art.unwatch(a.fileno(), reader.on_readable)
            removed = asyncio.get_running_loop().remove_reader(a.fileno())  # False: already removed
            return removed

        assert asyncio.run(on_asyncio()) is False
    finally:
        a.close()
        b.close()


def test_a_job_runs_off_the_loop_and_its_result_is_taken_on_the_loop() -> None:
    """AsyncRuntime: the job on the executor's thread, ``done`` on the loop's; a job that raises is counted
    by the barrier and ``done`` is not called. VirtualRuntime: both inline, at once (deterministic)."""
    ran_on: dict[str, int] = {}

    def job() -> int:
        ran_on["job"] = threading.get_ident()
        return 42

    def boom() -> int:
        raise ValueError("singular matrix")

    async def on_asyncio() -> list[int]:
        art = AsyncRuntime(VirtualClock())
        art.bind()
        got: list[int] = []
        finished = asyncio.Event()

        def done(result: int) -> None:
            ran_on["done"] = threading.get_ident()
            got.append(result)
            finished.set()

        art.run_job("noise learning", boom, got.append)
        art.run_job("noise learning", job, done)  # one executor thread: after boom
        await asyncio.wait_for(finished.wait(), 5.0)
        assert art.fault_counts() == {"noise learning": 1}
        await art.shutdown()
        return got

    assert asyncio.run(on_asyncio()) == [42]
    assert ran_on["job"] != threading.get_ident() and ran_on["done"] == threading.get_ident()
    vrt = VirtualRuntime(VirtualClock(), PERIOD_S)
    got: list[int] = []
    vrt.run_job("noise learning", job, got.append)
    assert got == [42] and ran_on["job"] == threading.get_ident()  # inline, before run_job returned
    vrt.run_job("noise learning", boom, got.append)
    assert got == [42] and vrt.fault_counts() == {"noise learning": 1}
