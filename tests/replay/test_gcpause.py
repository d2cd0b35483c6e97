"""gc_paused: the collector off inside, back as it was after, the objects made inside in the oldest generation."""

from __future__ import annotations

import gc
import subprocess
import sys
import weakref

from hilnav.replay.gcpause import gc_paused


class _Thing:
    __slots__ = ("x",)

    def __init__(self, x: int) -> None:
        self.x = x


_PROMOTION = """
import gc
from hilnav.replay.gcpause import gc_paused

class Thing:
    __slots__ = ("x",)
    def __init__(self, x):
        self.x = x

assert gc.isenabled() and gc.get_freeze_count() == 0
with gc_paused():
    assert not gc.isenabled()
    made = [Thing(i) for i in range(1000)]
assert gc.isenabled() and gc.get_freeze_count() == 0
oldest = {id(o) for o in gc.get_objects(generation=2)}
assert all(id(t) in oldest for t in made)
print("ok")
"""


def test_off_inside_restored_after_and_objects_promoted() -> None:
    # in a fresh interpreter: this one may hold objects frozen by an in-process service test
    out = subprocess.run([sys.executable, "-c", _PROMOTION], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_a_disabled_collector_stays_disabled() -> None:
    gc.disable()
    try:
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_objects_the_process_froze_stay_frozen() -> None:
    ours = gc.get_freeze_count() == 0  # (an in-process service test may have frozen objects already)
    if ours:
        gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        assert frozen > 0
        with gc_paused():
            made = _Thing(1)
        # not unfrozen (the count would be 0) and nothing frozen more (it would grow by the objects made
        # since); it may shrink, as another thread's last reference to a frozen object goes
        assert 0 < gc.get_freeze_count() <= frozen
        assert gc.is_tracked(made)
    finally:
        if ours:
            gc.unfreeze()


class _Node:
    def __init__(self) -> None:
        self.other: _Node = self


def test_a_cycle_made_inside_is_still_collected() -> None:
    with gc_paused():
        node = _Node()  # refers to itself: only the cyclic collector can free it
        probe = weakref.ref(node)
        del node
    assert probe() is not None
    gc.collect()
    assert probe() is None
