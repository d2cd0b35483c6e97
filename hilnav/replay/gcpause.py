"""Pausing Python's cyclic garbage collector over a bounded loop that allocates much and cycles nothing.

Reading a recording builds one object per record and a replay a tuple per IMU step. None of them can
be part of a reference cycle, yet every 700 allocations start a collection of the young objects and
every hundred or so a full one, which walks every object alive: the whole log. That was about 10 % of
a replay of hilnav's own recording (~0.1 ms per second of log). Reference counting still frees
everything as before; only the search for cycles waits for the end of the loop.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The cyclic collector off inside the block, back on after it (if it was on before)."""
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


__all__ = ["gc_paused"]
