"""Waiting on real sockets and threads: for the event itself, with a timeout, never for a fixed time.

Tests of the network code run real sockets on loopback (and a real thread or process behind them), so
their sync is an event of the OS: a socket that has something to read. :func:`wait_readable` returns as
soon as it happens, and at the latest after ``timeout_s``, where a fixed ``time.sleep`` always waits the
whole time and still guesses how long is enough.
"""

from __future__ import annotations

import select
from collections.abc import Iterable
from typing import Protocol


class HasFileno(Protocol):
    def fileno(self) -> int: ...


def wait_readable(fds: Iterable[int | HasFileno], timeout_s: float) -> bool:
    """Block until one of ``fds`` (sockets, or their descriptors) has data to read, at most ``timeout_s``
    of real time; True when one has."""
    ready, _, _ = select.select(list(fds), [], [], max(0.0, timeout_s))
    return bool(ready)
