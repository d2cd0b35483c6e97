"""gc_paused: the collector off inside, back as it was after, the objects made inside in the oldest generation."""

from __future__ import annotations

import gc
import weakref

from hilnav.replay.gcpause import gc_paused


class _Thing:
    __slots__ = ("x",)

    def __init__(self, x: int) -> None:
        self.x = x


def test_off_inside_restored_after_and_objects_promoted() -> None:
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
        made = [_Thing(i) for i in range(1000)]
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0
    oldest = {id(o) for o in gc.get_objects(generation=2)}
    assert all(id(t) in oldest for t in made)


def test_a_disabled_collector_stays_disabled() -> None:
    gc.disable()
    try:
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_objects_the_process_froze_stay_frozen() -> None:
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        assert frozen > 0
        with gc_paused():
            made = _Thing(1)
        assert gc.get_freeze_count() == frozen
        assert gc.is_tracked(made)
    finally:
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
