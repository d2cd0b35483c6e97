"""Pausing Python's cyclic garbage collector over a bounded loop that builds many objects in no cycle.

Reading a recording builds one sample object per record, and none of them can be part of a reference
cycle. Left alone, the collector starts a collection of the young objects every 700 of them, then
looks at them again in each older generation's collections: each look visits every slot of every
sample (tens of milliseconds for a 5-minute log, ~10 % of a replay of hilnav's own recording).

Inside :func:`gc_paused` the collector is off; on leaving, the objects made inside are moved straight
to the oldest generation with ``gc.freeze()`` + ``gc.unfreeze()`` (documented: freeze moves every
tracked object to the permanent generation, unfreeze puts them back into the oldest one), where only
full collections look at them, and rarely. Reference counting frees everything as before, and a
cycle among them would still be found by the next full collection. If the process has frozen
objects of its own (``gc.freeze()`` before a fork), they are left frozen and nothing is moved.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The cyclic collector off inside the block, back as it was after it (see the module)."""
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        if gc.get_freeze_count() == 0:
            gc.freeze()
            gc.unfreeze()
        gc.enable()


__all__ = ["gc_paused"]
