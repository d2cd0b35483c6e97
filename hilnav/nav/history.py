"""The INS history: the altitude and vertical velocity of the last IMU steps, so that a baro sample or a
GPS fix is fused against the INS state of its own time (SPEC §6 [A]), not against the newest one.

A ring of ``capacity`` steps (:func:`capacity_for`: ``history_s`` at up to :data:`IMU_RATE_MAX_HZ`). The
ring stores h - ``off_h`` and v - ``off_v``: a correction moves the whole history with the state in O(1)
(:meth:`InsHistory.shift`), so the next delayed sample is compared with the corrected past.
"""

from __future__ import annotations

import math

#: the fastest IMU rate the ring is sized for: the MPU-6050's 1 kHz accelerometer output rate (product
#: specification §4.2, SMPLRT_DIV), rounded up to a power of two. A slower IMU's ring spans longer.
IMU_RATE_MAX_HZ = 1024.0


def capacity_for(history_s: float) -> int:
    """The ring's length for ``history_s`` seconds at :data:`IMU_RATE_MAX_HZ` (0.5 s: 512 steps)."""
    if not 0.0 < history_s <= 60.0:
        raise ValueError(f"history_s must be within (0, 60] s, got {history_s!r}")
    return max(2, math.ceil(history_s * IMU_RATE_MAX_HZ))


class InsHistory:
    """See the module docstring. ``n`` steps are held (0 after :meth:`clear`)."""

    __slots__ = ("capacity", "count", "h", "i", "last", "off_h", "off_v", "t", "v")

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise ValueError(f"an INS history needs at least 2 steps, got {capacity}")
        self.capacity = capacity
        self.t = [0.0] * capacity
        self.h = [0.0] * capacity
        self.v = [0.0] * capacity
        self.i = 0  # where the next step goes
        self.last = capacity - 1  # the index before the ring wraps
        self.count = 0  # steps pushed since the last clear (unbounded: n caps it)
        self.off_h = 0.0
        self.off_v = 0.0

    def push(self, t_s: float, h_m: float, v_up_mps: float) -> None:
        """The state after one IMU step (the per-sample hot path)."""
        i = self.i
        self.t[i] = t_s
        self.h[i] = h_m - self.off_h
        self.v[i] = v_up_mps - self.off_v
        self.i = i + 1 if i < self.last else 0
        self.count += 1

    @property
    def n(self) -> int:
        """How many steps are held (at most ``capacity``)."""
        return min(self.count, self.capacity)

    def shift(self, dh_m: float, dv_mps: float) -> None:
        """Move the whole history by a correction of the state (or a datum learnt late)."""
        self.off_h += dh_m
        self.off_v += dv_mps

    def clear(self) -> None:
        """Forget every step (a time base that jumped, navigation stopped); the offsets stay."""
        self.count = 0

    def restart(self) -> None:
        """Forget every step and the offsets (a new channel: its state is the reference again)."""
        self.count = 0
        self.off_h = 0.0
        self.off_v = 0.0

    def at(self, t_s: float) -> tuple[float, float] | tuple[None, None]:
        """Altitude and velocity at ``t_s``, interpolated between the two steps around it (moved by every
        correction since); the oldest step for a time before the history; (None, None) when empty or
        when ``t_s`` is not older than the newest step (the current state is the best there is)."""
        n = self.count
        if n == 0:
            return None, None
        cap = self.capacity
        if n > cap:
            n = cap
        ht, hh, hv = self.t, self.h, self.v
        j = (self.i - 1) % cap
        if t_s >= ht[j]:
            return None, None
        oh, ov = self.off_h, self.off_v
        for _ in range(n - 1):
            k = (j - 1) % cap
            if ht[k] <= t_s:
                w = (t_s - ht[k]) / (ht[j] - ht[k])
                return hh[k] + w * (hh[j] - hh[k]) + oh, hv[k] + w * (hv[j] - hv[k]) + ov
            j = k
        return hh[j] + oh, hv[j] + ov


__all__ = ["IMU_RATE_MAX_HZ", "InsHistory", "capacity_for"]
