"""How much of what a link received is parsed in one poll, and for whom: the input budget.

The one place that decides it (the component's poll asks :class:`InputBudget` before each chunk and
each message it parses). Each link has two pools, each a per-poll count and a token bucket (messages
per second with a burst):

* the **reserved** pool, for *trusted* senders: a udpin link's pinned ground stations
  (``[mavlink] ground_stations``) and, while signing is on, the peers it admitted (they sent a packet
  with a good signature). Nobody else can spend it, so an unauthenticated flood of any kind cannot
  delay a trusted sender's requests: their datagrams are parsed first in each poll, from this pool;
* the **shared** pool, for everyone (untrusted senders, serial links, whose bytes have no sender, and
  trusted senders once their reserved pool is spent).

What is over budget is dropped unparsed and counted (``input_dropped``). Without signing only pinned
ground stations are trusted: an admitted peer proved nothing but that it speaks MAVLink.

A module of its own so that a profile with different needs (an autopilot on a busy link) changes the
pools here, in one place, and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Pool:
    """One pool: ``per_poll`` messages in one poll, ``rate_hz`` per second on average, ``burst`` at once."""

    per_poll: int
    rate_hz: float
    burst: float


#: a ground station sends tens of messages a second (heartbeats, requests, parameter traffic)
RESERVED = Pool(per_poll=16, rate_hz=200.0, burst=200.0)
#: everyone else together. An autopilot's onboard link is busy: PX4 SIH's (mavlink mode onboard, its
#: default rates) carries 385 messages a second, 425 with TIMESYNC at 50 Hz (measured, one message a
#: datagram), which 400 a second dropped ~30 of, TIMESYNC requests among them. More than this is a
#: flood, read and dropped unparsed so that the estimator and the streams keep their time: parsing costs
#: about 7 µs a message here (x86-64), 2000 a second 1.4 % of a core
SHARED = Pool(per_poll=48, rate_hz=2000.0, burst=2000.0)
#: messages handled per link per poll at most, both pools together
MAX_MESSAGES_PER_POLL = RESERVED.per_poll + SHARED.per_poll


class _Bucket:
    __slots__ = ("pool", "t_s", "tokens", "used")

    def __init__(self, pool: Pool, now_s: float) -> None:
        self.pool = pool
        self.tokens = pool.burst
        self.t_s = now_s
        self.used = 0  # messages taken in the current poll

    def take(self, now_s: float) -> bool:
        if self.used >= self.pool.per_poll:
            return False
        self.tokens = min(self.pool.burst, self.tokens + max(0.0, now_s - self.t_s) * self.pool.rate_hz)
        self.t_s = now_s
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        self.used += 1
        return True


class InputBudget:
    """The two pools of every link (keyed by the link's URL); :meth:`begin_poll` starts a poll's counts."""

    def __init__(self, reserved: Pool = RESERVED, shared: Pool = SHARED) -> None:
        self.reserved = reserved
        self.shared = shared
        self._pools: dict[str, tuple[_Bucket, _Bucket]] = {}

    def _of(self, link: str, now_s: float) -> tuple[_Bucket, _Bucket]:
        pools = self._pools.get(link)
        if pools is None:
            pools = self._pools[link] = (_Bucket(self.reserved, now_s), _Bucket(self.shared, now_s))
        return pools

    def begin_poll(self, link: str, now_s: float) -> None:
        for b in self._of(link, now_s):
            b.used = 0

    def take(self, link: str, trusted: bool, now_s: float) -> bool:
        """One message from a trusted sender or not may be parsed now."""
        reserved, shared = self._of(link, now_s)
        return (trusted and reserved.take(now_s)) or shared.take(now_s)


__all__ = ["MAX_MESSAGES_PER_POLL", "RESERVED", "SHARED", "InputBudget", "Pool"]
