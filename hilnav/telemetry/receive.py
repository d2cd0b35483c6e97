"""What the MAVLink component does with what it receives: parameters, commands, heartbeats, time sync.

Everything a peer sends is untrusted: a bad packet, an unknown id or a refused value is counted and
never raised. Replies (COMMAND_ACK, PARAM_VALUE, MESSAGE_INTERVAL, TIMESYNC, ...) are rate-limited per
peer (:class:`ReplyLimiter`), so a flood of requests, or one request with a spoofed source, costs a
bounded number of packets: the limited ones are dropped and counted in ``replies_limited``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, Protocol

from hilnav.telemetry import encode
from hilnav.telemetry.budget import InputBudget
from hilnav.telemetry.config import MavlinkConfig
from hilnav.telemetry.links import Link
from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.params import ParamStore
from hilnav.telemetry.streams import STREAM_BY_MSG_ID, StreamSchedule

log = logging.getLogger("hilnav.telemetry")

#: replies per second and burst per peer: a parameter list (about 25 values) fits in one burst
REPLY_RATE_HZ = 20.0
REPLY_BURST = 60.0
LIST_COST = 10
#: replies per second and burst of one link, whatever the peers: a flood with a new source id in every
#: packet (each a fresh bucket) is still bounded. 200: PX4's 50 TIMESYNC a second leave 150 for the rest
LINK_REPLY_RATE_HZ = 200.0
LINK_REPLY_BURST = 200.0
#: peers whose buckets are kept (the least recently used goes first)
REPLY_PEERS = 64
#: a byte-stream link whose unparsed backlog exceeds this drops it (the budget was exhausted)
MAX_STREAM_BACKLOG_BYTES = 4096
#: with profile "px4": the TIMESYNC rate hilnav asks PX4 for. PX4 stamps an EV sample with the sender's
#: time only once its offset filter has taken 500 replies with a round trip under 10 ms
#: (src/lib/timesync/Timesync.hpp CONVERGENCE_WINDOW, MAX_RTT_SAMPLE); at PX4's own 10 Hz that is
#: 50 s or more, and every sample before it is stamped with its arrival time. At 50 Hz: 10 s
PX4_TIMESYNC_HZ = 50.0
#: the request is repeated this often until PX4 acknowledges it (a lost datagram, PX4 still booting),
#: at most this many times (a PX4 that never answers is not asked forever)
PX4_TIMESYNC_RETRY_S = 1.0
PX4_TIMESYNC_TRIES = 30
#: a rate set by SET_MESSAGE_INTERVAL lasts until PX4 reboots. A PX4 heard again after this long without a
#: heartbeat (it beats at 1 Hz; a reboot takes longer), or whose TIMESYNC clock (ts1: its boot time in ns)
#: went back, has rebooted or lost the link, and is asked again from the start
PX4_REBOOT_SILENCE_S = 3.0
#: TIMESYNC replies have a budget of their own per peer (twice the rate asked of PX4), outside the
#: per-peer reply budget (REPLY_RATE_HZ would answer 20 of PX4's 50 requests a second); the link's
#: budget still bounds them with every other reply
TIMESYNC_REPLY_RATE_HZ = 2.0 * PX4_TIMESYNC_HZ
TIMESYNC_REPLY_BURST = 2.0 * PX4_TIMESYNC_HZ


class ReplyLimiter:
    """A token bucket per peer key; :meth:`take` says whether ``n`` replies may go now."""

    def __init__(self, rate_hz: float = REPLY_RATE_HZ, burst: float = REPLY_BURST) -> None:
        self.rate_hz = rate_hz
        self.burst = burst
        self._buckets: dict[Any, tuple[float, float]] = {}  # key -> (tokens, at time)

    def take(self, key: Any, now_s: float, n: int = 1) -> bool:
        tokens, t = self._buckets.pop(key, (self.burst, now_s))
        tokens = min(self.burst, tokens + max(0.0, now_s - t) * self.rate_hz)
        ok = tokens >= n
        self._buckets[key] = (tokens - n if ok else tokens, now_s)
        while len(self._buckets) > REPLY_PEERS:
            self._buckets.pop(next(iter(self._buckets)))
        return ok


class Component(Protocol):
    """What the handlers use of the component they act for (hilnav.telemetry.component.MavlinkComponent):
    its identity, parameters, stream schedule, counters and links."""

    config: MavlinkConfig
    counters: dict[str, int]
    system_id: int
    component_id: int
    bench: bool
    schedule: StreamSchedule
    params: ParamStore
    input_budget: InputBudget
    #: callables given every message handled, after its handler (the --sim-truth reader, a test's probe)
    observers: list[Callable[[Link, Any, float], None]]

    def clock_now(self) -> float: ...
    def make_durable(self, link: Link, now_s: float) -> bool: ...
    def rate_hz(self, stream: str) -> float: ...
    def set_rate_hz(self, stream: str, hz: float) -> None: ...
    def param_value(self, index: int) -> Any: ...
    def autopilot_version(self) -> Any: ...
    def send(self, link: Link, msgs: Iterable[Any], now_s: float) -> None: ...
    def broadcast(self, msgs: Iterable[Any], now_s: float) -> None: ...
    def guarded(self, default: Any, fn: Callable[..., Any], *args: Any) -> Any: ...


class Receiver:
    """The handlers of received messages, on behalf of ``comp`` (its params, schedule, links, counters)."""

    def __init__(self, comp: Component) -> None:
        self.comp = comp
        self.limiter = ReplyLimiter()
        self.timesync_limiter = ReplyLimiter(TIMESYNC_REPLY_RATE_HZ, TIMESYNC_REPLY_BURST)
        self.link_limiter = ReplyLimiter(LINK_REPLY_RATE_HZ, LINK_REPLY_BURST)
        self.peers: dict[tuple[int, int], tuple[int, float]] = {}  # (sysid, compid) -> (MAV_TYPE, last heard)
        self.last_refusal = ""
        # (link url, PX4 sysid) -> when the TIMESYNC rate was last asked for (inf: acknowledged)
        self.timesync_asked: dict[tuple[str, int], float] = {}
        self.timesync_tries: dict[tuple[str, int], int] = {}
        self._px4_ts1_ns: dict[tuple[str, int], int] = {}  # PX4's newest TIMESYNC request time, per key

    def _for_us(self, target_system: int, target_component: int) -> bool:
        c = self.comp
        return target_system in (0, c.system_id) and target_component in (0, c.component_id)

    def _allowed(self, link: Link, src: tuple[int, int], now_s: float, n: int,
                 limiter: ReplyLimiter | None = None) -> bool:
        """``n`` replies to ``src`` on ``link`` within both the peer's (in ``limiter``, by default the
        common one) and the link's budget (else counted)."""
        peer = self.limiter if limiter is None else limiter
        if peer.take((link.url, src), now_s, n) and self.link_limiter.take(link.url, now_s, n):
            return True
        self.comp.counters["replies_limited"] += n
        return False

    def _reply(self, link: Link, src: tuple[int, int], msgs: list[Any], now_s: float) -> None:
        if self._allowed(link, src, now_s, len(msgs)):
            self.comp.send(link, msgs, now_s)

    def admissible(self, msg: Any) -> bool:
        """A valid MAVLink packet of another component: its sender may become a udpin peer."""
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            return False
        return (msg.get_srcSystem(), msg.get_srcComponent()) != (self.comp.system_id, self.comp.component_id)

    def handle(self, link: Link, msg: Any, now_s: float) -> bool:
        """Handle one decoded message; True when it was a valid MAVLink packet of another component."""
        counters = self.comp.counters
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                counters["bad_crc"] += 1
            elif "signature" not in reason:  # rejected signatures are counted where they are checked
                counters["malformed"] += 1
            return False
        counters["received"] += 1
        if kind.startswith("UNKNOWN"):
            counters["unknown_messages"] += 1
            return False
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.comp.system_id, self.comp.component_id):
            # our own packet echoed back (broadcast links) - or another component using our ids
            if kind == "HEARTBEAT":
                self._check_identity(msg)
            return False
        handler = self._HANDLERS.get(kind)
        if handler is not None:
            handler(self, link, msg, now_s, src)
        for observer in self.comp.observers:
            observer(link, msg, now_s)
        return True

    def poll_link(self, link: Link, now: float) -> None:
        """Read one link and handle what it holds, within the component's input budget (telemetry.budget)."""
        comp = self.comp
        datagram = link.datagram
        mav = link.mav
        budget = comp.input_budget
        budget.begin_poll(link.url, now)
        chunks = link.read(now)
        if datagram:  # trusted senders' datagrams first (telemetry.budget): a flood cannot delay them
            tagged = [(c, s, link.trusted(s)) for c, s in chunks]
            tagged.sort(key=lambda x: not x[2])
        else:
            tagged = [(c, s, False) for c, s in chunks]
        for chunk, source, trusted in tagged:
            if not budget.take(link.url, trusted, now):
                comp.counters["input_dropped"] += 1  # over budget: dropped unparsed
                if not datagram and mav.buf_len() > MAX_STREAM_BACKLOG_BYTES:
                    mav.reset_parser()
                continue
            m = mav.parse_char(chunk)
            first = True
            while m is not None:
                if not first and not budget.take(link.url, trusted, now):
                    comp.counters["input_dropped"] += 1
                    break
                first = False
                if mav.last_authentic and self.admissible(m):
                    # before the reply: it goes to the peer just admitted
                    link.admit(source, now, m.get_type() != "HEARTBEAT")
                comp.guarded(None, self.handle, link, m, now)
                m = mav.parse_char(b"")
            if datagram and mav.reset_parser():
                # a datagram carries whole packets: what is left is a truncated one (or the unhandled
                # rest of a flood), not the start of the next datagram's packet
                comp.counters["malformed" if m is None else "input_dropped"] += 1

    def _on_heartbeat(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        heard_s = self.peers[src][1] if src in self.peers else None
        if src in self.peers or len(self.peers) < 64:
            self.peers[src] = (int(msg.type), now_s)
        if (self.comp.config.profile == "px4" and int(msg.autopilot) == mavlink.MAV_AUTOPILOT_PX4
                and src[1] == mavlink.MAV_COMP_ID_AUTOPILOT1):
            if heard_s is not None and now_s - heard_s > PX4_REBOOT_SILENCE_S:
                self._px4_restarted(link, src[0], f"silent for {now_s - heard_s:.1f} s")
            self._ask_px4_timesync(link, src, now_s)

    def _px4_restarted(self, link: Link, sysid: int, why: str) -> None:
        """PX4 rebooted (or its link came back): the TIMESYNC rate it was asked for is gone with it, so the
        asking starts again (tries included) at its next heartbeat."""
        key = (link.url, sysid)
        if key in self.timesync_asked:
            log.info("PX4 (system %d) %s: asking again for TIMESYNC at %g Hz", sysid, why, PX4_TIMESYNC_HZ)
            self.comp.counters["px4_timesync_reasked"] += 1
        self.timesync_asked.pop(key, None)
        self.timesync_tries.pop(key, None)

    def _ask_px4_timesync(self, link: Link, src: tuple[int, int], now_s: float) -> None:
        """Ask PX4 for TIMESYNC at PX4_TIMESYNC_HZ (its heartbeat comes at 1 Hz: one try a second until it
        acknowledges), so that its timesync converges in seconds, not minutes."""
        key = (link.url, src[0])
        if len(self.timesync_asked) >= REPLY_PEERS and key not in self.timesync_asked:
            return
        if now_s - self.timesync_asked.get(key, -math.inf) < PX4_TIMESYNC_RETRY_S:
            return
        tries = self.timesync_tries.get(key, 0) + 1
        self.timesync_tries[key] = tries
        if tries > PX4_TIMESYNC_TRIES:
            self.timesync_asked[key] = math.inf
            log.warning("PX4 (system %d) accepted none of %d requests for TIMESYNC at %g Hz: its timesync "
                        "converges at its own rate", src[0], PX4_TIMESYNC_TRIES, PX4_TIMESYNC_HZ)
            return
        self.timesync_asked[key] = now_s
        self.comp.send(link, [encode.command_long(
            src[0], src[1], mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAVLINK_MSG_ID_TIMESYNC, round(1e6 / PX4_TIMESYNC_HZ))], now_s)

    def _on_command_ack(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        # only an acceptance ends the asking: COMMAND_ACK does not say which message a SET_MESSAGE_INTERVAL
        # was about, and another request on the same link (--sim-truth's stream) may be refused (an
        # acceptance of that one ends ours too: ours went out before it). A PX4 that refuses ours is
        # asked PX4_TIMESYNC_TRIES times in all
        key = (link.url, src[0])
        if (int(msg.command) == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and key in self.timesync_asked
                and int(msg.result) == mavlink.MAV_RESULT_ACCEPTED
                and self._for_us(int(getattr(msg, "target_system", 0)), int(getattr(msg, "target_component", 0)))):
            self.timesync_asked[key] = math.inf  # done for this PX4 on this link

    def _check_identity(self, msg: Any) -> None:
        """A heartbeat with our ids that is not ours: someone else (in bench identity: an autopilot,
        which the bench vehicle must never stand beside) uses them; ground stations see one flickering
        vehicle and sequence errors (mavlink.md §6.3)."""
        c = self.comp
        own = encode.heartbeat(c.config.identity, 0)
        if (int(msg.type), int(msg.autopilot)) == (own.type, own.autopilot):
            return
        c.counters["identity_conflicts"] += 1
        if c.counters["identity_conflicts"] == 1:
            hint = 'set [mavlink] identity = "onboard"' if c.bench else "give [mavlink] a free component_id"
            log.error("MAVLink: another component beats as system %d component %d (type %d); %s",
                      c.system_id, c.component_id, int(msg.type), hint)

    def _on_param_request_list(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        n = self.comp.params.count
        # a list costs LIST_COST of the peer's replies (two lists a second at most); the values go out
        # paced, one list in flight per link (Link.queue_params merges requests)
        if self._allowed(link, src, now_s, LIST_COST):
            link.queue_params(list(range(n)))

    def _on_param_request_read(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        index = self.comp.params.request_read(str(msg.param_id), int(msg.param_index))
        if index is None:
            self.comp.counters["param_read_rejected"] += 1
            return
        self._reply(link, src, [self.comp.param_value(index)], now_s)

    def _on_param_set(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        c = self.comp
        if not c.make_durable(link, now_s):
            # not acted on: after a crash its replay would be accepted (ground stations resend a PARAM_SET)
            index = c.params.lookup(str(msg.param_id))
            if index is not None and self._allowed(link, src, now_s, 1):
                c.broadcast([c.param_value(index)], now_s)
            return
        outcome = c.params.set(str(msg.param_id), float(msg.param_value), int(msg.param_type))
        if outcome.refused:
            c.counters["param_set_rejected"] += 1
            self.last_refusal = f"PARAM_SET {msg.param_id!r} = {msg.param_value!r} from {src}: {outcome.refused}"
            log.info("%s", self.last_refusal)
        if outcome.index is not None and self._allowed(link, src, now_s, 1):
            # broadcast the value really held, refused or not: ground stations resend until they see it
            c.broadcast([c.param_value(outcome.index)], now_s)

    def _on_command(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        c = self.comp
        command = int(msg.command)
        replies: list[Any] = []
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and not c.make_durable(link, now_s):
            # changes state: acted on only once its timestamp is durable (component.make_durable)
            self._reply(link, src, [encode.command_ack(command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                                       src[0], src[1])], now_s)
            return
        result = self._command(command, float(msg.param1), float(msg.param2), replies)
        if result is None:
            c.counters["unknown_commands"] += 1
            if msg.target_component == 0 and not c.bench:
                # a broadcast command we do not know is the autopilot's: do not answer for it. The bench
                # vehicle has no autopilot beside it, so it answers (MAVProxy polls GET_HOME_POSITION so)
                return
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif result != mavlink.MAV_RESULT_ACCEPTED:
            c.counters["commands_denied"] += 1
        self._reply(link, src, [encode.command_ack(command, result, src[0], src[1]), *replies], now_s)

    def _command(self, command: int, p1: float, p2: float, replies: list[Any]) -> int | None:
        """Run one command; None = unknown. Replies to send after the ACK go into ``replies``."""
        c = self.comp
        denied = mavlink.MAV_RESULT_DENIED
        if command in (
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
        ) and not (math.isfinite(p1) and 0 <= p1 <= 0xFFFF and p1 == int(p1)):
            return denied  # MESSAGE_INTERVAL.message_id is uint16; every stream here has an id below 2**16
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            stream = STREAM_BY_MSG_ID.get(int(p1))
            if stream is None or not math.isfinite(p2):
                return denied
            if p2 == 0:
                hz = c.schedule.default_hz[stream.name]
            elif p2 == -1:
                hz = 0.0
            elif p2 > 0:
                hz = 1e6 / p2
            else:
                return denied
            try:  # a rate outside check_rate_hz is refused, never ACKed and ignored
                c.set_rate_hz(stream.name, hz)
            except ValueError:
                return denied
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            stream = STREAM_BY_MSG_ID.get(int(p1))
            hz = c.rate_hz(stream.name) if stream is not None else 0.0
            interval_us = round(1e6 / hz) if hz > 0 else -1
            replies.append(encode.message_interval(int(p1), interval_us))
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p1)
            if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                replies.append(c.autopilot_version())
                return mavlink.MAV_RESULT_ACCEPTED
            stream = STREAM_BY_MSG_ID.get(msg_id)
            if stream is None:
                return denied
            msgs = c.schedule.build(stream.name, False)
            if not msgs:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # nothing to send yet (no solution)
            replies.extend(msgs)
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            replies.append(c.autopilot_version())
            return mavlink.MAV_RESULT_ACCEPTED
        return None

    def _on_request_data_stream(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            self.comp.counters["legacy_stream_requests"] += 1

    def _on_timesync(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if int(msg.tc1) == 0:  # a request; tc1 != 0 is someone's answer
            if self.comp.config.profile == "px4" and src[1] == mavlink.MAV_COMP_ID_AUTOPILOT1:
                key = (link.url, src[0])
                ts1 = int(msg.ts1)
                if ts1 < self._px4_ts1_ns.get(key, -1):  # its clock went back: a reboot
                    self._px4_restarted(link, src[0], "restarted its clock")
                if key in self._px4_ts1_ns or len(self._px4_ts1_ns) < REPLY_PEERS:
                    self._px4_ts1_ns[key] = ts1
            # tc1 is the clock the streams' time_usec is on (the sample clock), read now: PX4 takes the
            # offset as the mid-point of its round trip minus tc1, so a stale reading biases every
            # synchronised EV time by its age
            own_ns = int(self.comp.clock_now() * 1e9)
            if self._allowed(link, src, now_s, 1, self.timesync_limiter):
                self.comp.send(link, [encode.timesync_reply(int(msg.ts1), own_ns)], now_s)
                link.flush_held()  # now, not after the rest of this poll's input: PX4 keeps replies under 10 ms

    def _on_mission_request_list(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        # only the bench vehicle speaks for the vehicle's mission; beside an autopilot it is the autopilot's
        if self.comp.bench and self._for_us(msg.target_system, msg.target_component):
            mission_type = int(getattr(msg, "mission_type", 0))
            self._reply(link, src, [encode.mission_count_empty(src[0], src[1], mission_type)], now_s)

    _HANDLERS: ClassVar[dict[str, Callable[[Receiver, Link, Any, float, tuple[int, int]], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "REQUEST_DATA_STREAM": _on_request_data_stream,
        "TIMESYNC": _on_timesync,
        "COMMAND_ACK": _on_command_ack,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
    }
