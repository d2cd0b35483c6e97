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

Two pymavlink pitfalls handled here:
- the outgoing timestamp only grows by one per packet, so after an idle spell it falls behind and a
  peer rejects a "new stream" more than 60 s old: :meth:`SigningState.bump` lifts it to the wall clock
  (and to GPS time), and the component calls it every tick;
- pymavlink records a stream's timestamp *before* it checks the signature, so one forged packet with a
  timestamp far ahead locks the real sender out. :class:`SigningMAVLink` checks the signature first.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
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


def signing_timestamp(wall_s: float) -> int:
    """The 48-bit signing timestamp of a wall-clock (UNIX) time."""
    return max(0, int((wall_s - SIGNING_EPOCH_UNIX_S) * 100_000)) & 0xFFFF_FFFF_FFFF


class SigningState:
    """The signing state of all links: key, outgoing timestamp, stream table, and the refusal floor.

    ``persisted`` is the timestamp kept from the last run (0 = none), ``wall_s`` the wall clock now.
    """

    def __init__(self, key: bytes, persisted: int, wall_s: float) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink 2 signing key is 32 bytes")
        self.signing = mavlink.MAVLinkSigning()
        self.signing.secret_key = key
        self.signing.sign_outgoing = True
        self.signing.allow_unsigned_callback = _allow_unsigned
        self.floor = int(persisted)
        start = self.floor + PERSIST_MARGIN if self.floor else 0
        self.signing.timestamp = max(start, signing_timestamp(wall_s))

    @property
    def timestamp(self) -> int:
        return int(self.signing.timestamp)

    def bump(self, unix_s: float) -> None:
        """Keep the outgoing timestamp at or above a clock (wall, or GPS time) (mavlink.md §6.6)."""
        self.signing.timestamp = max(self.signing.timestamp, signing_timestamp(unix_s))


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
        *,
        shared: SigningState | None = None,
        link_id: int = 0,
    ) -> None:
        super().__init__(file, src_system, src_component)
        self.robust_parsing = True  # bad bytes come back as BAD_DATA messages, never as exceptions
        self._on_bad_signature = on_bad_signature
        self._on_unsigned_rejected = on_unsigned_rejected
        self._last_sig_bad = False
        self._link_id = link_id & 0xFF
        self.shared = shared
        self.last_authentic = False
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
        if self.shared is not None and timestamp < self.shared.floor:
            return False  # older than what we had reached in the last run: a recording
        if last is not None:
            if timestamp <= last:  # replayed or reordered
                return False
        elif timestamp + NEW_STREAM_LIMIT < self.signing.timestamp:
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True
