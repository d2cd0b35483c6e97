"""The I2C worker's samples on their way to the fusion step: the one object both threads touch.

The worker :meth:`Handoff.offer`s each pass's samples; they are held, and the event loop is woken to
take them (:meth:`Handoff.take`) when they reach the next output instant (so the latency from sample to
datagram is the worker's, not this batching's), when the oldest has waited HANDOFF_MAX_S, or after an
IMU gap. Otherwise they wait: each wake-up of the event loop costs far more CPU on a small board than
fusing a few more samples at once. A lock guards the held list; nothing else is shared.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

#: the longest the I2C worker's samples wait for the fusion step between output instants
HANDOFF_MAX_S = 0.1


class Handoff:
    def __init__(self, now: Callable[[], float], wake: Callable[[], None],
                 next_instant_s: Callable[[], float]) -> None:
        self._now = now
        self._wake = wake  # from the worker's thread: have the loop take the held samples
        self._next_instant_s = next_instant_s  # the next output instant, in sample time
        self._held: list[Any] = []
        self._lock = threading.Lock()
        self._held_since_s = 0.0
        self._queued = False
        self._gap = False

    def offer(self, samples: Sequence[Any], gap: bool = False) -> bool:
        """From the worker: hold ``samples``; True when this woke the loop to take them now."""
        now = self._now()
        with self._lock:
            if not self._held:
                self._held_since_s = now
            self._held.extend(samples)
            self._gap = self._gap or gap
            if self._queued:
                return False
            go = (max(s.t_s for s in samples) >= self._next_instant_s() or self._gap
                  or now - self._held_since_s >= HANDOFF_MAX_S)
            self._queued = go
        if go:
            self._wake()
        return go

    def take(self) -> tuple[list[Any], bool]:
        """On the loop: everything held, oldest first, and whether the IMU lost samples in it."""
        with self._lock:
            held, self._held = self._held, []
            gap, self._gap = self._gap, False
            self._queued = False
            return held, gap


__all__ = ["HANDOFF_MAX_S", "Handoff"]
