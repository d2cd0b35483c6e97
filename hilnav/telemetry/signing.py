"""MAVLink 2 message signing (reference/mavlink.md §1, "Signing"): one state for all links.

When a key is configured every outgoing packet is signed, and every incoming packet must carry a good
signature, except the unsigned allow-list :data:`UNSIGNED_ALLOWED` (RADIO_STATUS, which radios inject
unsigned; the MAVLink signing specification allows exactly that). Everything else unsigned or badly
signed is dropped before it is decoded and counted (``unsigned_rejected`` / ``bad_signature``): a
ground station without the key sees the streams but cannot ask for anything, change anything, or get
a reply (no reflector). HEARTBEAT is not on the list: ours do not depend on anyone else's, and an
unsigned heartbeat would let anyone fake a peer or an identity conflict.

:class:`SigningState` is shared by every link, as in the reference C library and ArduPilot: one stream
table (keyed by the sender's link id, system and component), so a packet recorded on one link and
replayed on another is refused; one outgoing timestamp, which starts from the largest of the persisted
value (plus the save interval: a crash may have used that much), the wall clock and GPS time, so that a
board without a real-time clock never goes back; incoming packets older than the persisted value are
refused (a recording made before the last run).

Every lift of the outgoing timestamp has a ceiling (:meth:`SigningState.ceiling_ts`): the best estimate
of the time now plus :data:`LIFT_MARGIN_S`. The estimate is the largest of the wall clock, the earliest
time this code can run in (:data:`SIGNING_EARLIEST_UNIX_S`), the persisted timestamp plus the monotonic
time since the start, and GPS time once it was found plausible (:meth:`SigningState.bump_gps`). An
authentic packet stamped beyond the ceiling is refused (``future_timestamps``): accepted, it would lift
the timestamp that every new stream is measured against (and the persisted one), and lock every ground
station out across restarts. A persisted value more than :data:`PERSIST_AHEAD_MAX_S` ahead of a set wall
clock (one past :data:`SIGNING_EARLIEST_UNIX_S`) was written by such a lift: it is logged and replaced
by the wall clock at start (docs/service.md, "Security").

Two pymavlink pitfalls handled here:
- the outgoing timestamp only grows by one per packet, so after an idle spell it falls behind and a
  peer rejects a "new stream" more than 60 s old: :meth:`SigningState.bump` lifts it to the wall clock
  (and to GPS time), and the component calls it every tick;
- pymavlink records a stream's timestamp *before* it checks the signature, so one forged packet with a
  timestamp far ahead locks the real sender out. :class:`SigningMAVLink` checks the signature first.
"""

from __future__ import annotations

import calendar
import hashlib
import hmac
import logging
import struct
import time
from collections.abc import Callable

from hilnav.telemetry.mav import mavlink

#: signing timestamps count 10 µs units since 2015-01-01T00:00:00Z
SIGNING_EPOCH_UNIX_S = 1420070400.0
#: a new stream may start at most one minute behind our own timestamp (MAVLINK_SIGNING_TIMESTAMP_LIMIT)
NEW_STREAM_LIMIT = 60 * 100_000

#: the only messages accepted unsigned while signing is on (the specification's allow-list)
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
#: the persisted timestamp is saved this often (telemetry.state); the start adds it, in 10 µs units
PERSIST_MARGIN = 30 * 100_000
#: no clock reading before this is real (2026-01-01T00:00:00Z, the year this code was written): a wall clock
#: below it was never set (a board without a real-time clock boots in 1970), a GPS date below it is wrong
SIGNING_EARLIEST_UNIX_S = float(calendar.timegm((2026, 1, 1, 0, 0, 0)))
#: how far an incoming timestamp (a ground station's clock) may run ahead of our best estimate of the time
LIFT_MARGIN_S = 60.0
#: GPS time is plausible up to this far past our best estimate (a board without a real-time clock that
#: was switched off for weeks learns the date from GPS); further is a spoofed or broken receiver
GPS_AHEAD_MAX_S = 30 * 86400.0
#: a persisted timestamp further than this ahead of a set wall clock was lifted by a bad peer or receiver
PERSIST_AHEAD_MAX_S = 86400.0

log = logging.getLogger("hilnav.telemetry")


def signing_timestamp(wall_s: float) -> int:
    """The 48-bit signing timestamp of a wall-clock (UNIX) time."""
    return max(0, int((wall_s - SIGNING_EPOCH_UNIX_S) * 100_000)) & 0xFFFF_FFFF_FFFF


class SigningState:
    """The signing state of all links: key, outgoing timestamp, stream table, the refusal floor and the
    ceiling of every lift.

    ``persisted`` is the timestamp kept from the last run (0 = none), ``wall_s`` the wall clock now;
    ``clock`` is the monotonic clock (seconds) and ``wall_clock`` the wall clock the ceiling is kept from.
    """

    def __init__(self, key: bytes, persisted: int, wall_s: float, *,
                 clock: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] | None = None) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink 2 signing key is 32 bytes")
        self.signing = mavlink.MAVLinkSigning()
        self.signing.secret_key = key
        self.signing.sign_outgoing = True
        self.signing.allow_unsigned_callback = _allow_unsigned
        self._clock = clock
        self._wall_clock = wall_clock if wall_clock is not None else (lambda: wall_s)
        self.recovered = ""  # why the persisted value was not used ("" = it was)
        persisted = int(persisted)
        if wall_s >= SIGNING_EARLIEST_UNIX_S and persisted > signing_timestamp(wall_s + PERSIST_AHEAD_MAX_S):
            ahead_d = (persisted - signing_timestamp(wall_s)) / 100_000 / 86400.0
            self.recovered = (f"the persisted signing timestamp is {ahead_d:.1f} days ahead of the wall clock "
                              f"(more than {PERSIST_AHEAD_MAX_S / 86400.0:g}); it was lifted by a bad peer or GPS "
                              "receiver: starting from the wall clock instead")
            log.warning("MAVLink signing: %s", self.recovered)
            persisted = signing_timestamp(wall_s)
        self.floor = persisted
        self._start_s = clock()
        self._gps: tuple[float, float] | None = None  # (UNIX seconds, clock()) of the last plausible GPS time
        self.gps_refused = 0  # GPS times found implausible (too far ahead of the estimate)
        start = self.floor + PERSIST_MARGIN if self.floor else 0
        self.signing.timestamp = max(start, signing_timestamp(wall_s))

    @property
    def timestamp(self) -> int:
        return int(self.signing.timestamp)

    def best_unix_s(self) -> float:
        """Our best estimate of the time now (UNIX seconds): the module docstring says of what."""
        now = self._clock()
        best = max(self._wall_clock(), SIGNING_EARLIEST_UNIX_S,
                   self.floor / 100_000 + SIGNING_EPOCH_UNIX_S + (now - self._start_s))
        if self._gps is not None:
            best = max(best, self._gps[0] + (now - self._gps[1]))
        return best

    def ceiling_ts(self) -> int:
        """The highest timestamp anything may lift ours to, and the highest an incoming packet may carry."""
        return signing_timestamp(self.best_unix_s() + LIFT_MARGIN_S)

    def _lift(self, ts: int) -> None:
        self.signing.timestamp = max(self.signing.timestamp, min(ts, self.ceiling_ts()))

    def bump(self, unix_s: float) -> None:
        """Keep the outgoing timestamp at or above the wall clock (mavlink.md §6.6), never past the ceiling."""
        self._lift(signing_timestamp(unix_s))

    def bump_gps(self, unix_s: float) -> bool:
        """GPS time: plausible (True) when not before :data:`SIGNING_EARLIEST_UNIX_S` and at most
        :data:`GPS_AHEAD_MAX_S` past the best estimate; then it lifts the estimate and the timestamp."""
        if not SIGNING_EARLIEST_UNIX_S <= unix_s <= self.best_unix_s() + GPS_AHEAD_MAX_S:
            self.gps_refused += 1
            return False
        self._gps = (unix_s, self._clock())
        self._lift(signing_timestamp(unix_s))
        return True

    def accept_incoming(self, ts: int) -> None:
        """An authentic packet's timestamp (already checked against :meth:`ceiling_ts`) lifts ours."""
        self._lift(ts)


def _allow_unsigned(mav: object, msg_id: int) -> bool:
    return isinstance(mav, SigningMAVLink) and mav.allow_unsigned(msg_id)


class SigningMAVLink(mavlink.MAVLink):
    """pymavlink's MAVLink on a shared :class:`SigningState` (None: signing off), with a signature check
    that verifies before it trusts the timestamp. ``link_id`` goes into this link's signatures.

    ``on_bad_signature`` / ``on_unsigned_rejected`` are called once per dropped packet (counters).
    :attr:`last_authentic` says whether the last decoded packet may admit its sender as a peer: a
    good signature when signing is on, a valid packet otherwise.
    """

    def __init__(
        self,
        file: object,
        src_system: int,
        src_component: int,
        on_bad_signature: Callable[[], None] = lambda: None,
        on_unsigned_rejected: Callable[[], None] = lambda: None,
        on_future_timestamp: Callable[[], None] = lambda: None,
        *,
        shared: SigningState | None = None,
        link_id: int = 0,
    ) -> None:
        super().__init__(file, src_system, src_component)
        self.robust_parsing = True  # bad bytes come back as BAD_DATA messages, never as exceptions
        self._on_bad_signature = on_bad_signature
        self._on_unsigned_rejected = on_unsigned_rejected
        self._on_future_timestamp = on_future_timestamp
        self._last_sig_bad = False
        self._link_id = link_id & 0xFF
        self.shared = shared
        self.last_authentic = False
        self.last_timestamp = 0  # the signing timestamp of the last packet accepted (what make_durable saves)
        if shared is not None:
            self.signing = shared.signing  # one stream table and one outgoing timestamp for all links

    def send(self, mavmsg: mavlink.MAVLink_message, force_mavlink1: bool = False) -> None:
        self.signing.link_id = self._link_id  # the shared state signs for whichever link sends
        super().send(mavmsg, force_mavlink1)

    def reset_parser(self) -> bool:
        """Forget a partly received packet; True if there was one (pymavlink has no public reset)."""
        pending = self.buf_len() > 0
        self.buf = bytearray()
        self.buf_index = 0
        self.expected_length = mavlink.HEADER_LEN_V1 + 2
        return pending

    def decode(self, msgbuf: bytearray) -> object:
        self._last_sig_bad = False
        self.last_authentic = self.shared is None
        return super().decode(msgbuf)

    def allow_unsigned(self, msg_id: int) -> bool:
        if msg_id in UNSIGNED_ALLOWED:
            return True
        if not self._last_sig_bad:  # a bad signature is already counted as such
            self._on_unsigned_rejected()
        return False

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        # trailer: link_id (1), timestamp (6, little-endian), signature (6) = first 6 bytes of
        # SHA-256(key + packet up to and including the timestamp)
        key = self.signing.secret_key
        ok = False
        if key is not None and len(msgbuf) >= 13:
            expected = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
            if hmac.compare_digest(expected, bytes(msgbuf[-6:])):
                ok = self._accept_timestamp(msgbuf, srcSystem, srcComponent)
        if not ok:
            self._last_sig_bad = True
            self._on_bad_signature()
        self.last_authentic = ok
        return ok

    def _accept_timestamp(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        link_id = msgbuf[-13]
        lo, hi = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = lo | (hi << 32)
        stream = (link_id, src_system, src_component)
        last = self.signing.stream_timestamps.get(stream)
        shared = self.shared
        if shared is not None:
            if timestamp <= shared.floor:
                return False  # not newer than what we had reached (and made durable) in the last run: a recording
            if timestamp > shared.ceiling_ts():
                self._on_future_timestamp()  # would lift ours past any clock: every new stream locked out
                return False
        if last is not None:
            if timestamp <= last:  # replayed or reordered
                return False
        elif timestamp + NEW_STREAM_LIMIT < self.signing.timestamp:
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.last_timestamp = timestamp
        if shared is not None:
            shared.accept_incoming(timestamp)
        else:
            self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True
