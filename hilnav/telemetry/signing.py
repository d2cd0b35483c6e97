"""MAVLink 2 message signing for one link (reference/mavlink.md §1, "Signing").

When a key is configured every outgoing packet is signed, and unsigned (or badly signed) PARAM_SET,
commands and SETUP_SIGNING are dropped before they are decoded; other unsigned traffic (heartbeats,
parameter reads) is still accepted, so a ground station without the key can watch but not change.

Two pitfalls handled here:
- the outgoing timestamp only grows by one per packet, so after an idle spell it falls behind and a
  peer rejects a "new stream" more than 60 s old: :func:`bump_timestamp` lifts it to the wall clock,
  and the component calls it every tick;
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

#: messages that change the vehicle: accepted only with a good signature when signing is on
PROTECTED_MSG_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_PARAM_SET,
        mavlink.MAVLINK_MSG_ID_PARAM_EXT_SET,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink.MAVLINK_MSG_ID_SETUP_SIGNING,
    }
)


def signing_timestamp(wall_s: float) -> int:
    """The 48-bit signing timestamp of a wall-clock (UNIX) time."""
    return max(0, int((wall_s - SIGNING_EPOCH_UNIX_S) * 100_000)) & 0xFFFF_FFFF_FFFF


class SigningMAVLink(mavlink.MAVLink):
    """pymavlink's MAVLink with a signature check that verifies before it trusts the timestamp.

    ``on_bad_signature`` / ``on_unsigned_rejected`` are called once per dropped packet (counters).
    """

    def __init__(
        self,
        file: object,
        src_system: int,
        src_component: int,
        on_bad_signature: Callable[[], None] = lambda: None,
        on_unsigned_rejected: Callable[[], None] = lambda: None,
    ) -> None:
        super().__init__(file, src_system, src_component)
        self.robust_parsing = True  # bad bytes come back as BAD_DATA messages, never as exceptions
        self._on_bad_signature = on_bad_signature
        self._on_unsigned_rejected = on_unsigned_rejected
        self._last_sig_bad = False

    def enable_signing(self, key: bytes, link_id: int, wall_s: float) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink 2 signing key is 32 bytes")
        self.signing.secret_key = key
        self.signing.link_id = link_id & 0xFF
        self.signing.sign_outgoing = True
        self.signing.timestamp = signing_timestamp(wall_s)
        self.signing.allow_unsigned_callback = self._allow_unsigned

    def bump_timestamp(self, wall_s: float) -> None:
        """Keep the outgoing timestamp at or above the wall clock (mavlink.md §6.6)."""
        if self.signing.secret_key is not None:
            self.signing.timestamp = max(self.signing.timestamp, signing_timestamp(wall_s))

    def reset_parser(self) -> bool:
        """Forget a partly received packet; True if there was one (pymavlink has no public reset)."""
        pending = self.buf_len() > 0
        self.buf = bytearray()
        self.buf_index = 0
        self.expected_length = mavlink.HEADER_LEN_V1 + 2
        return pending

    def decode(self, msgbuf: bytearray) -> object:
        self._last_sig_bad = False
        return super().decode(msgbuf)

    def _allow_unsigned(self, _mav: object, msg_id: int) -> bool:
        if msg_id in PROTECTED_MSG_IDS:
            if not self._last_sig_bad:  # a bad signature is already counted as such
                self._on_unsigned_rejected()
            return False
        return True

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
        return ok

    def _accept_timestamp(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        link_id = msgbuf[-13]
        lo, hi = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = lo | (hi << 32)
        stream = (link_id, src_system, src_component)
        last = self.signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:  # replayed or reordered
                return False
        elif timestamp + NEW_STREAM_LIMIT < self.signing.timestamp:
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True
