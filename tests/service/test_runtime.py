"""The runtimes (asyncio and virtual): what they watch and stop watching."""

from __future__ import annotations

import asyncio
import socket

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
            art.restore()
            return removed

        assert asyncio.run(on_asyncio()) is False
    finally:
        a.close()
        b.close()
