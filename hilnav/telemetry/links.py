"""MAVLink links: UDP and serial transports that never block, and a Link that reopens with back-off.

The estimator's event loop drives everything: a send that finds no room is dropped and counted, a
read returns what is already there, a serial device that disappears is closed and reopened later
(1 s, doubling to 30 s). Link URLs are parsed by :func:`hilnav.telemetry.config.parse_link_url`.

UDP: ``udpout`` sends to HOST:PORT from an ephemeral port and hears replies there; ``udpin`` binds
ADDR:PORT and sends to its configured ground stations (``[mavlink] ground_stations``, never evicted)
and to the peers it has *admitted* in the last 30 s: a sender becomes a peer only once the component
has decoded a valid packet from it (signed, when signing is on; :meth:`UdpTransport.admit`), so
garbage or a spoofed unsigned request cannot take a place or turn hilnav into a reflector. At most
8 admitted peers. When a ninth comes, the one evicted is the least recently heard of those that only
ever sent heartbeats (a ground station also asks for something: parameters, streams, a command); only
when every peer has asked for something is the least recently heard of all evicted, and a newcomer
that has only beaten is then not admitted. The pinned ground stations are never evicted. Without
signing any sender can fill the places with valid packets: that is what signing is for.
``allow_from`` drops datagrams of any other sender unread. ``udpbcast`` sends to a broadcast address.

Work per poll is bounded in datagrams, bytes and (by the component, hilnav.telemetry.budget) messages;
:meth:`UdpTransport.trusted` says whose datagrams go first. A datagram larger than
:data:`UDP_READ_BYTES` (15 maximum-size packets) is dropped whole and counted. Serial opens through pymavlink's
``mavserial`` (which owns the pyserial import) and writes without ever waiting (SerialTransport).
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import math
import os
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from hilnav.telemetry.config import parse_link_url
from hilnav.telemetry.mav import mavutil
from hilnav.telemetry.signing import SigningMAVLink

log = logging.getLogger("hilnav.telemetry")

#: bounded work per poll, so a flood on one link cannot starve the estimator. Reading a datagram costs
#: a few µs and parsing one a hundred: the polls drain the socket faster than a flood fills it (so a
#: trusted sender's datagram is not lost in a full receive buffer), and the budget decides what is parsed
MAX_DATAGRAMS_PER_POLL = 256
MAX_UDP_BYTES_PER_POLL = 65536
MAX_SERIAL_READ_BYTES = 4096
#: a MAVLink 2 packet is at most 280 bytes; a sender packs a few into one datagram at most (15 here)
UDP_READ_BYTES = 4200
#: udpin: a peer not heard for this long no longer gets our stream
UDPIN_PEER_TIMEOUT_S = 30.0
UDPIN_MAX_PEERS = 8
#: serial: drop whole messages when this much is still waiting in the driver (bounded latency on slow radios)
SERIAL_TX_BACKLOG_BYTES = 2048
RETRY_FIRST_S = 1.0
RETRY_MAX_S = 30.0
#: the messages of one tick leave together, in one datagram or one serial write, as PX4 and ArduPilot
#: send theirs (a MAVLink parser reads a datagram as a byte stream): one system call instead of one per
#: message. Bounded by an Ethernet/Wi-Fi MTU less the IP and UDP headers, so no datagram fragments
BATCH_MAX_B = 1400


class Transport(Protocol):
    #: True when read() returns whole datagrams (UDP): a packet never continues into the next chunk
    datagram: bool

    def read(self, now_s: float) -> list[bytes]:
        """Chunks already received ([] if none). Raises OSError when the link is gone."""
        ...

    def write(self, buf: bytes) -> bool:
        """Send a whole packet or nothing; False = dropped (no room, no peer). Raises OSError when gone."""
        ...

    def fileno(self) -> int: ...

    def close(self) -> None: ...


@dataclass
class UdpPolicy:
    """Who a udpin link reads and talks to (``[mavlink] allow_from`` / ``ground_stations``); ``counters``
    (the component's) gets peer_refused, oversize_datagrams and peers_evicted."""

    allow_from: Sequence[str] = ()
    ground_stations: Sequence[tuple[str, int]] = ()
    counters: dict[str, int] = field(default_factory=dict)
    #: admitted peers are trusted (hilnav.telemetry.budget) only when admission needed a good signature
    trust_admitted: bool = False
    _allowed: dict[str, bool] = field(default_factory=dict, repr=False)

    def allows(self, host: str) -> bool:
        if not self.allow_from:
            return True
        known = self._allowed.get(host)
        if known is None:
            try:
                addr = ipaddress.ip_address(host)
                known = any(addr in ipaddress.ip_network(n, strict=False) for n in self.allow_from)
            except ValueError:
                known = False
            if len(self._allowed) >= 1024:  # a spoofed flood of many source addresses
                self._allowed.clear()
            self._allowed[host] = known
        return known

    def count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1


class UdpTransport:
    """udpout / udpin / udpbcast on a non-blocking datagram socket. :attr:`sources` holds the sender of
    each chunk the last :meth:`read` returned."""

    datagram = True

    def __init__(self, kind: str, host: str, port: int, policy: UdpPolicy | None = None) -> None:
        self.kind = kind
        self.policy = policy or UdpPolicy()
        self.sources: list[tuple[str, int]] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            self._dest: tuple[str, int] | None = None
            if kind == "udpin":
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self._sock.bind((host, port))
            else:
                if kind == "udpbcast":
                    self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
                # resolved once, here: a name lookup must not happen on the send path
                self._dest = (socket.gethostbyname(host), port)
                # bound now, not at the first send, so replies can be read (and polled) from the start
                self._sock.bind(("0.0.0.0", 0))
        except OSError:
            self._sock.close()
            raise
        self._pinned = [(socket.gethostbyname(h), p) for h, p in self.policy.ground_stations] if kind == "udpin" else []
        self._peers: dict[tuple[str, int], float] = {}  # admitted peers -> last heard
        self._asked: set[tuple[str, int]] = set()  # admitted peers that sent more than heartbeats

    @property
    def peers(self) -> list[tuple[str, int]]:
        return [*self._pinned, *(a for a in self._peers if a not in self._pinned)]

    def fileno(self) -> int:
        return self._sock.fileno()

    def read(self, now_s: float) -> list[bytes]:
        chunks: list[bytes] = []
        self.sources = []
        total = 0
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            if total >= MAX_UDP_BYTES_PER_POLL:
                break
            try:
                data, _anc, flags, addr = self._sock.recvmsg(UDP_READ_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port-unreachable for an earlier send: nobody listening yet
                continue
            total += len(data)
            if not data:  # a zero-length datagram carries nothing: not a chunk, not a budget's worth
                continue
            if flags & socket.MSG_TRUNC:
                self.policy.count("oversize_datagrams")  # no MAVLink sender packs this much: a flood
                continue
            if self.kind == "udpin" and not self.policy.allows(addr[0]):
                self.policy.count("peer_refused")
                continue
            chunks.append(data)
            self.sources.append(addr)
        if self.kind == "udpin":
            for a in [a for a, t in self._peers.items() if now_s - t > UDPIN_PEER_TIMEOUT_S]:
                del self._peers[a]
                self._asked.discard(a)
        return chunks

    def trusted(self, addr: tuple[str, int]) -> bool:
        """A pinned ground station, or (signing on) a peer admitted by a good signature."""
        return addr in self._pinned or (self.policy.trust_admitted and addr in self._peers)

    def admit(self, addr: tuple[str, int], now_s: float, asked: bool = True) -> None:
        """udpin: ``addr`` sent a valid (signed, when signing is on) packet: it gets the streams. ``asked``:
        the packet was more than a heartbeat (the module docstring says who is evicted for a newcomer)."""
        if self.kind != "udpin" or addr in self._pinned:
            return
        if asked:
            self._asked.add(addr)
        if addr not in self._peers and len(self._peers) >= UDPIN_MAX_PEERS:
            beaters = [a for a in self._peers if a not in self._asked]  # least recently heard first
            if not beaters and addr not in self._asked:
                self.policy.count("peers_refused_full")  # only beats, and every place is a talking peer's
                return
            victim = beaters[0] if beaters else next(iter(self._peers))
            del self._peers[victim]
            self._asked.discard(victim)
            self.policy.count("peers_evicted")
        self._peers.pop(addr, None)
        self._peers[addr] = now_s

    def write(self, buf: bytes) -> bool:
        targets = self.peers if self.kind == "udpin" else [self._dest] if self._dest else []
        sent = False
        for addr in targets:
            try:
                self._sock.sendto(buf, addr)
                sent = True
            except (BlockingIOError, InterruptedError):
                continue  # socket buffer full: this packet is dropped
            except OSError as exc:
                # a transient network error (unreachable, refused) on a datagram socket is not fatal
                if exc.errno in (errno.ENETUNREACH, errno.EHOSTUNREACH, errno.ECONNREFUSED, errno.ENOBUFS):
                    continue
                raise
        return sent

    def close(self) -> None:
        self._sock.close()


class SerialTransport:
    """A serial port opened through pymavlink's mavserial (pyserial, non-blocking fd), written with
    ``os.write`` on that fd.

    Why not pyserial's ``write``: with ``write_timeout=0`` it retries EAGAIN in a busy loop until the
    whole buffer is gone, so a port whose far end stops reading would freeze the event loop. Here a
    packet either goes into the kernel's buffer or is dropped whole; the tail of a partial write is
    kept and flushed first, so the wire never carries a torn frame.
    """

    datagram = False

    def __init__(self, device: str, baud: int) -> None:
        conn = mavutil().mavserial(device, baud=baud)
        self._conn = conn
        self._port: Any = conn.port
        self._fd = int(self._port.fileno())
        self._tail = b""  # unsent end of a partially written packet

    def fileno(self) -> int:
        return self._fd

    def read(self, now_s: float) -> list[bytes]:
        self._flush()
        try:
            data = bytes(self._port.read(MAX_SERIAL_READ_BYTES))
        except Exception as exc:  # pyserial raises SerialException (an OSError subclass) or OSError
            raise OSError(f"serial read failed: {exc}") from exc
        return [data] if data else []

    def _flush(self) -> bool:
        """Write what is left of a partial packet; True when nothing is left."""
        if self._tail:
            self._tail = self._tail[self._os_write(self._tail) :]
        return not self._tail

    def _os_write(self, buf: bytes) -> int:
        try:
            return os.write(self._fd, buf)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError as exc:
            raise OSError(f"serial write failed: {exc}") from exc

    def _backlog_bytes(self) -> int:
        try:
            return int(self._port.out_waiting)
        except Exception:  # not every tty driver reports its output queue; then the kernel buffer bounds it
            return 0

    def write(self, buf: bytes) -> bool:
        if not self._flush() or self._backlog_bytes() > SERIAL_TX_BACKLOG_BYTES:
            return False
        n = self._os_write(buf)
        if n == 0:
            return False
        self._tail = bytes(buf[n:])
        return True

    def close(self) -> None:
        try:
            self._conn.close()
        except Exception as exc:  # closing a port that is already gone
            log.debug("closing serial port: %s", exc)


def open_transport(url: str, policy: UdpPolicy | None = None) -> Transport:
    """Open the transport of a link URL (OSError / ValueError when it cannot be opened now)."""
    kind, where, number = parse_link_url(url)
    if kind == "serial":
        return SerialTransport(where, number)
    return UdpTransport(kind, where, number, policy)


class Link:
    """One link: its transport, its own MAVLink state (sequence, signing) and its reopen schedule.

    ``counters`` is the component's dict; this class adds to sent, dropped and link_errors.
    """

    def __init__(
        self,
        url: str,
        mav_factory: Callable[[Link], SigningMAVLink],
        counters: dict[str, int],
        opener: Callable[[str], Transport] = open_transport,
    ) -> None:
        parse_link_url(url)  # a bad URL is a configuration error, raised here
        self.url = url
        self.counters = counters
        self._opener = opener
        self.transport: Transport | None = None
        self.mav = mav_factory(self)
        self.retry_at_s = -math.inf
        self._backoff_s = RETRY_FIRST_S
        self.last_error = ""
        self._pending_params: dict[int, None] = {}
        self._now_s = 0.0
        self._batch: bytearray | None = None  # messages packed since begin_batch(), not yet written
        self._batch_msgs = 0

    @property
    def up(self) -> bool:
        return self.transport is not None

    def ensure_open(self, now_s: float) -> bool:
        """Open the link if it is down and its retry time has come; report the first failure only."""
        if self.transport is not None:
            return True
        if now_s < self.retry_at_s:
            return False
        try:
            self.transport = self._opener(self.url)
        except Exception as exc:  # OSError, SerialException, a bad baud (ValueError): never fatal here
            if str(exc) != self.last_error:
                log.warning("MAVLink link %s cannot open (%s); will retry", self.url, exc)
            self.last_error = str(exc)
            self.counters["link_errors"] += 1
            self.retry_at_s = now_s + self._backoff_s
            self._backoff_s = min(self._backoff_s * 2.0, RETRY_MAX_S)
            return False
        if self.last_error:
            log.info("MAVLink link %s open again", self.url)
        self.last_error = ""
        self._backoff_s = RETRY_FIRST_S
        return True

    def fail(self, now_s: float, exc: BaseException) -> None:
        """Close a link that failed and schedule its reopening."""
        log.warning("MAVLink link %s failed (%s); closing, will reopen", self.url, exc)
        self.last_error = str(exc)
        self.counters["link_errors"] += 1
        if self.transport is not None:
            self.transport.close()
        self.transport = None
        if self._batch:  # held for a transport that is gone
            self.counters["dropped"] += self._batch_msgs
            self._batch, self._batch_msgs = bytearray(), 0
        self.retry_at_s = now_s + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2.0, RETRY_MAX_S)

    def fileno(self) -> int | None:
        return self.transport.fileno() if self.transport is not None else None

    # pymavlink's MAVLink.send() packs, then calls file.write(buf): this is that file
    def write(self, buf: bytes) -> None:
        if self.transport is None:
            self.counters["dropped"] += 1
            return
        if self._batch is None:
            self._write_now(bytes(buf), 1)
            return
        if self._batch_msgs and len(self._batch) + len(buf) > BATCH_MAX_B:
            self._write_held()
        self._batch += buf
        self._batch_msgs += 1

    def begin_batch(self) -> None:
        """Hold what is sent from now on until :meth:`flush` (at most :data:`BATCH_MAX_B` at a time)."""
        if self._batch is None:
            self._batch = bytearray()
            self._batch_msgs = 0

    def flush(self) -> None:
        """Write what :meth:`begin_batch` held, as one datagram or one serial write; stop holding."""
        if self._batch:
            self._write_held()
        self._batch = None

    def flush_held(self) -> None:
        """Write what is held now (a reply whose timing matters: TIMESYNC); a batch goes on, empty."""
        if self._batch:
            self._write_held()

    def _write_held(self) -> None:
        """Write the held messages; the batch goes on, empty."""
        assert self._batch is not None
        held, n = bytes(self._batch), self._batch_msgs
        self._batch, self._batch_msgs = bytearray(), 0
        self._write_now(held, n)

    def _write_now(self, buf: bytes, messages: int) -> None:
        if self.transport is None:
            self.counters["dropped"] += messages
            return
        try:
            ok = self.transport.write(buf)
        except OSError as exc:
            self.counters["dropped"] += messages
            self.fail(self._now_s, exc)
            return
        self.counters["sent" if ok else "dropped"] += messages

    def send(self, msg: Any, now_s: float) -> None:
        """Pack and send one message (sequence number and signature are this link's)."""
        self._now_s = now_s
        if self.transport is None:
            self.counters["dropped"] += 1
            return
        self.mav.send(msg)

    @property
    def datagram(self) -> bool:
        return bool(self.transport is not None and self.transport.datagram)

    def read(self, now_s: float) -> list[tuple[bytes, Any]]:
        """(chunk, sender) pairs; the sender is None where the transport does not know it (serial)."""
        if self.transport is None:
            return []
        try:
            chunks = self.transport.read(now_s)
        except OSError as exc:
            self.fail(now_s, exc)
            return []
        sources = getattr(self.transport, "sources", None)
        if not isinstance(sources, list) or len(sources) != len(chunks):
            return [(c, None) for c in chunks]
        return list(zip(chunks, sources, strict=True))

    def admit(self, source: Any, now_s: float, asked: bool = True) -> None:
        """The sender of a valid packet becomes a peer (udpin); a no-op elsewhere."""
        admit = getattr(self.transport, "admit", None)
        if source is not None and admit is not None:
            admit(source, now_s, asked)

    def trusted(self, source: Any) -> bool:
        """Whether ``source``'s datagrams may use the reserved input budget (hilnav.telemetry.budget)."""
        trusted = getattr(self.transport, "trusted", None)
        return bool(source is not None and trusted is not None and trusted(source))

    # parameter values waiting to go out on this link (PARAM_REQUEST_LIST is paced, see component)
    def queue_params(self, indices: list[int]) -> None:
        for i in indices:
            self._pending_params[i] = None

    def has_pending_params(self) -> bool:
        return bool(self._pending_params)

    def take_params(self, limit: int) -> list[int]:
        out: list[int] = []
        while self._pending_params and len(out) < limit:
            i = next(iter(self._pending_params))
            del self._pending_params[i]
            out.append(i)
        return out

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
        self.transport = None
