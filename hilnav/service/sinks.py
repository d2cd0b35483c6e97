"""The fusion step's sinks (:class:`~hilnav.service.protocols.Sink`): the MAVLink component, HIL-out and
the recorder, which writes from its own thread.

A sink is called on the event loop and must not block it. The MAVLink component is called
directly (a UDP ``sendto`` of a few dozen bytes); the recorder is not: its ``os.write`` and ``fsync``
can block for tens of milliseconds on an SD card, so :class:`RecorderSink` queues items (bounded: the
oldest are dropped and counted) and a worker of its own hands them to the
:class:`~hilnav.replay.record.Recorder`. The worker wakes every ``flush_interval_s`` or when the queue
passes a high-water mark — not per item: a wake-up per sample would cost more CPU than the writing.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
from collections.abc import Callable
from typing import Any

from hilnav.samples import ImuSample, NavSolution
from hilnav.service.sources import Sample, worth_logging
from hilnav.telemetry.component import MavlinkComponent
from hilnav.telemetry.health import Health
from hilnav.telemetry.hil import HilOut

log = logging.getLogger("hilnav")


class MavlinkSink:
    """The MAVLink component as a sink: the raw streams take the baro and GPS samples, ODOMETRY and the
    position streams the solutions (the component then sends what is due: the link pump reads the
    links, :mod:`hilnav.service.link_pump`), HEARTBEAT and SYS_STATUS the health report."""

    name = "mavlink"

    def __init__(self, component: MavlinkComponent) -> None:
        self.component = component
        self.ticked_s = -math.inf  # the last time a solution ticked the component (the link pump's cue)

    def sample(self, s: Sample, now_s: float) -> None:
        if type(s) is not ImuSample:  # the IMU's raw stream is not sent (200 Hz over a radio link)
            self.component.publish_raw(s)

    def solution(self, sol: NavSolution, now_s: float) -> bool:
        comp = self.component
        comp.publish(sol)
        before = comp.counters.get("sent", 0)
        comp.tick(now_s, poll=False)  # the link pump reads the links when they are readable
        self.ticked_s = now_s
        return comp.counters.get("sent", 0) > before

    def health(self, h: Health) -> None:
        self.component.set_health(h)

    def restarted(self) -> None:
        self.component.rezero()  # ODOMETRY's reset_counter steps

    def output_period_s(self) -> float:
        """The output grid follows the stream rates (MAV_CMD_SET_MESSAGE_INTERVAL)."""
        return self.component.output_period_s()


class HilOutSink:
    """``--hil-out``: the (simulated) sensors out as HIL_SENSOR / HIL_GPS (:class:`~hilnav.telemetry.hil.HilOut`)."""

    name = "hil_out"

    def __init__(self, hil_out: HilOut) -> None:
        self.hil_out = hil_out

    def sample(self, s: Sample, now_s: float) -> None:
        self.hil_out.put(s, now_s)

    @staticmethod
    def solution(sol: NavSolution, now_s: float) -> bool:
        return False

    def health(self, h: Health) -> None:
        pass  # a HIL consumer simulates its own sensors' health

    def restarted(self) -> None:
        pass


class RecorderSink:
    """A bounded queue in front of a recorder; :meth:`step` (the worker) writes what is queued."""

    name = "recorder"

    def __init__(self, write: Callable[[Any], None], close: Callable[[], None], *, maxlen: int = 100000,
                 interval_s: float = 1.0) -> None:
        if maxlen < 2 or not interval_s > 0:
            raise ValueError("RecorderSink: maxlen must be >= 2 and interval_s > 0")
        self._write = write
        self._close = close
        self.queue: collections.deque[Any] = collections.deque(maxlen=maxlen)
        self.interval_s = interval_s
        self._high_water = maxlen // 4
        self.wake = threading.Event()
        self.put_count = 0
        self.written = 0
        self.errors = 0
        self.closed = False

    @property
    def dropped(self) -> int:
        """Items the full queue pushed out before the worker took them (exact once the worker stopped)."""
        return max(0, self.put_count - self.written - self.errors - len(self.queue))

    def sample(self, s: Sample, now_s: float) -> None:
        self.put(s)

    def solution(self, sol: NavSolution, now_s: float) -> bool:
        self.put(sol)
        return False

    def health(self, h: Health) -> None:
        pass  # the recording is what replay needs: samples and solutions

    def restarted(self) -> None:
        pass  # replay sees the new world's samples start again

    def put(self, item: Any) -> None:
        """On the event loop: O(1), never blocks (a full deque drops its oldest item itself)."""
        self.queue.append(item)
        self.put_count += 1
        if len(self.queue) >= self._high_water and not self.wake.is_set():
            self.wake.set()

    def step(self) -> float:
        """The worker: write what is queued; the service seconds until it looks again."""
        self.wake.clear()
        q = self.queue
        write = self._write
        while q:
            try:
                item = q.popleft()
            except IndexError:  # pragma: no cover - only this thread takes
                break
            try:
                write(item)
                self.written += 1
            except Exception:  # a full disk is counted and logged now and then, never fatal
                self.errors += 1
                if worth_logging(self.errors):
                    log.exception("recorder failed to write (%d failures so far)", self.errors)
        return self.interval_s

    def finish(self) -> None:
        """On the worker, when it stops: write the rest and close the recording."""
        self.step()
        try:
            self._close()
        except Exception:
            self.errors += 1
            log.exception("recorder failed to close its file")
        self.closed = True

    def counters(self) -> dict[str, int]:
        return {"queued": len(self.queue), "written": self.written, "dropped": self.dropped, "errors": self.errors}


__all__ = ["HilOutSink", "MavlinkSink", "RecorderSink"]
