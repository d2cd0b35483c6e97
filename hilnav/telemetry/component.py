"""The MAVLink 2 component of the navigation service: identity, streams, parameters, commands.

The daemon owns one :class:`MavlinkComponent`, hands it the latest solution (:meth:`publish`), raw
samples (:meth:`publish_raw`) and health (:meth:`set_health`), and calls :meth:`tick` from its event
loop 50-100 times a second. A tick reads what the links have received (bounded, non-blocking),
answers it, and sends the streams that are due. Everything a peer sends is untrusted: a bad packet,
an unknown id or a refused value is counted in :attr:`counters` and never raised.

Streams (name in ``[mavlink.rates]``, message, parameter id of its rate in Hz):

=================== ========================= =================
heartbeat           HEARTBEAT #0              SR_HEARTBEAT_HZ
sys_status          SYS_STATUS #1             SR_SYS_STATUS_HZ
altitude            ALTITUDE #141             SR_ALTITUDE_HZ
local_position_ned  LOCAL_POSITION_NED #32    SR_LPOS_NED_HZ
odometry            ODOMETRY #331             SR_ODOMETRY_HZ
estimator_status    ESTIMATOR_STATUS #230     SR_EST_STATUS_HZ
named_value_float   NAMED_VALUE_FLOAT #251    SR_NVF_HZ
global_position_int GLOBAL_POSITION_INT #33   SR_GPOS_INT_HZ
vfr_hud             VFR_HUD #74               SR_VFR_HUD_HZ
scaled_pressure     SCALED_PRESSURE #29       SR_SCALED_PRS_HZ
highres_imu         HIGHRES_IMU #105          SR_HRES_IMU_HZ
gps_raw_int         GPS_RAW_INT #24           SR_GPS_RAW_HZ
=================== ========================= =================

A stream carries each solution or sample at most once: when nothing new has arrived it waits and goes
out at the first tick after something does. The position streams (ALTITUDE, LOCAL_POSITION_NED,
ODOMETRY, GLOBAL_POSITION_INT, VFR_HUD) carry only navigating solutions; home is the first one.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution
from hilnav.telemetry import encode
from hilnav.telemetry.config import MavlinkConfig, StreamRates, check_rate_hz
from hilnav.telemetry.health import Health
from hilnav.telemetry.links import Link, Transport, open_transport
from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.params import Param, ParamStore
from hilnav.telemetry.signing import SigningMAVLink

log = logging.getLogger("hilnav.telemetry")


@dataclass(frozen=True)
class Stream:
    name: str  # field of StreamRates
    msg_id: int
    param_id: str


STREAMS: tuple[Stream, ...] = (
    Stream("heartbeat", mavlink.MAVLINK_MSG_ID_HEARTBEAT, "SR_HEARTBEAT_HZ"),
    Stream("sys_status", mavlink.MAVLINK_MSG_ID_SYS_STATUS, "SR_SYS_STATUS_HZ"),
    Stream("altitude", mavlink.MAVLINK_MSG_ID_ALTITUDE, "SR_ALTITUDE_HZ"),
    Stream("local_position_ned", mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "SR_LPOS_NED_HZ"),
    Stream("odometry", mavlink.MAVLINK_MSG_ID_ODOMETRY, "SR_ODOMETRY_HZ"),
    Stream("estimator_status", mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS, "SR_EST_STATUS_HZ"),
    Stream("named_value_float", mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, "SR_NVF_HZ"),
    Stream("global_position_int", mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "SR_GPOS_INT_HZ"),
    Stream("vfr_hud", mavlink.MAVLINK_MSG_ID_VFR_HUD, "SR_VFR_HUD_HZ"),
    Stream("scaled_pressure", mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, "SR_SCALED_PRS_HZ"),
    Stream("highres_imu", mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, "SR_HRES_IMU_HZ"),
    Stream("gps_raw_int", mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, "SR_GPS_RAW_HZ"),
)
STREAM_BY_MSG_ID = {s.msg_id: s for s in STREAMS}
assert {s.name for s in STREAMS} == {f.name for f in fields(StreamRates)}

#: the bench identity turns the HUD streams on at this rate when the config leaves them at 0 (auto)
BENCH_HUD_HZ = 5.0
_BENCH_AUTO = ("global_position_int", "vfr_hud")
_POSITION_STREAMS = frozenset({"altitude", "local_position_ned", "odometry", "global_position_int", "vfr_hud"})
_RAW_SOURCES = {"scaled_pressure": BaroSample, "highres_imu": ImuSample, "gps_raw_int": GpsFix}

#: PARAM_VALUEs sent per link per tick after PARAM_REQUEST_LIST: a request flood cannot amplify
PARAMS_PER_TICK = 32

COUNTER_NAMES = (
    "sent",  # packets written to a link
    "received",  # packets decoded (any type)
    "dropped",  # packets not sent: link down, no peer yet, or no room
    "bad_crc",
    "bad_signature",  # signed with a wrong key or a stale/replayed timestamp
    "unsigned_rejected",  # unsigned PARAM_SET / command while signing is on
    "malformed",  # bytes that are not MAVLink (bad prefix, length, payload)
    "unknown_messages",  # message ids outside the dialect
    "param_set_rejected",  # PARAM_SET refused: unknown id, wrong type, NaN, or the parameter said no
    "param_read_rejected",  # PARAM_REQUEST_READ of an id or index that does not exist
    "unknown_commands",
    "commands_denied",  # known command with unusable parameters
    "legacy_stream_requests",  # REQUEST_DATA_STREAM, ignored: rates are parameters here
    "link_errors",  # a link that failed to open or failed in use
    "identity_conflicts",  # another component's heartbeat carries our system and component id
    "internal_errors",  # an exception in our own handling (a bug); counted, logged once, survived
)


def next_output_instant_s(t_s: float, period_s: float) -> float:
    """The first multiple of ``period_s`` after ``t_s``: the grid of sample time on which the daemon takes
    its solutions and the position streams go out, so that each instant's solution meets a due stream."""
    return (math.floor(t_s / period_s) + 1) * period_s


class MavlinkComponent:
    """See the module docstring. ``clock`` is the monotonic clock the daemon ticks with (seconds);
    ``wall_clock`` (UNIX seconds) is used only for signing timestamps; ``opener`` opens a link URL
    (tests pass in-memory transports)."""

    def __init__(
        self,
        config: MavlinkConfig,
        params: list[Param],
        clock: Callable[[], float],
        *,
        wall_clock: Callable[[], float] = time.time,
        opener: Callable[[str], Transport] = open_transport,
    ) -> None:
        self.config = config
        self._clock = clock
        self._wall_clock = wall_clock
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self.system_id = config.system_id
        self.component_id = config.component_id
        self.bench = config.identity == "bench"

        self._default_hz: dict[str, float] = {}
        for s in STREAMS:
            hz = float(getattr(config.rates, s.name))
            if self.bench and s.name in _BENCH_AUTO and hz == 0.0:
                hz = BENCH_HUD_HZ
            self._default_hz[s.name] = hz
        self._rate_hz = dict(self._default_hz)
        self._next_due_s: dict[str, float] = dict.fromkeys(self._rate_hz, -math.inf)
        self._quiet_until_s: dict[str, float] = dict.fromkeys(self._rate_hz, -math.inf)

        self._sol: NavSolution | None = None
        self._sol_seq = 0
        self._raw: dict[str, Any] = {}
        self._raw_seq: dict[str, int] = dict.fromkeys(_RAW_SOURCES, 0)
        self._sent_seq: dict[str, int] = dict.fromkeys(self._rate_hz, 0)
        self.home_alt_m: float | None = None
        self._health = Health()
        self.peers: dict[tuple[int, int], tuple[int, float]] = {}  # (sysid, compid) -> (MAV_TYPE, last heard)
        self.last_refusal = ""
        self._logged_internal = False

        self.params = ParamStore([*params, *self._rate_params()])
        key = config.signing_key
        self.signing = key is not None
        self.links: list[Link] = []
        for link_id, url in enumerate(config.outputs):
            self.links.append(Link(url, self._mav_factory(key, link_id), self.counters, opener))

    # --- construction helpers ------------------------------------------------------------------------

    def _mav_factory(self, key: bytes | None, link_id: int) -> Callable[[Link], SigningMAVLink]:
        def make(link: Link) -> SigningMAVLink:
            mav = SigningMAVLink(
                link,
                self.system_id,
                self.component_id,
                on_bad_signature=lambda: self._count("bad_signature"),
                on_unsigned_rejected=lambda: self._count("unsigned_rejected"),
            )
            if key is not None:
                mav.enable_signing(key, link_id, self._wall_clock())
            return mav

        return make

    def _rate_params(self) -> list[Param]:
        def getter(name: str) -> Callable[[], float]:
            return lambda: self._rate_hz[name]

        def setter(name: str) -> Callable[[float], None]:
            return lambda hz: self.set_rate_hz(name, hz)

        return [
            Param(s.param_id, getter(s.name), setter(s.name), f"rate of {s.name} in Hz (0 = off)")
            for s in STREAMS
        ]

    def _count(self, name: str, n: int = 1) -> None:
        self.counters[name] += n

    # --- the daemon's interface ----------------------------------------------------------------------

    def open(self) -> None:
        """Open every link now; one that cannot open is reported and retried at later ticks."""
        now = self._clock()
        for link in self.links:
            link.ensure_open(now)

    def close(self) -> None:
        for link in self.links:
            link.close()

    def publish(self, sol: NavSolution) -> None:
        """The latest solution; the streams carry it at their rates from the next tick."""
        self._sol = sol
        self._sol_seq += 1
        if self.home_alt_m is None and encode.is_navigating(sol):
            self.home_alt_m = sol.alt_m

    def publish_raw(self, sample: ImuSample | BaroSample | GpsFix) -> None:
        """The latest raw sample for SCALED_PRESSURE / HIGHRES_IMU / GPS_RAW_INT."""
        for stream, kind in _RAW_SOURCES.items():
            if isinstance(sample, kind):
                self._raw[stream] = sample
                self._raw_seq[stream] += 1
                return
        raise TypeError(f"publish_raw takes ImuSample, BaroSample or GpsFix, not {type(sample).__name__}")

    def set_health(self, health: Health) -> None:
        """New health; a change of system_status is announced by a heartbeat at the next tick."""
        if health.system_status != self._health.system_status:
            self._next_due_s["heartbeat"] = -math.inf
        self._health = health

    @property
    def health(self) -> Health:
        return self._health

    def tick(self, now_s: float) -> None:
        """Answer what was received, send what is due. Never blocks, never raises for a peer's input."""
        self.poll(now_s)
        for link in self.links:
            link.mav.bump_timestamp(self._wall_clock())
        sol_t = self._sol.t_s if self._sol is not None else None
        for s in STREAMS:
            hz = self._rate_hz[s.name]
            # the position streams are paced in the solutions' own (sample) time: "20 Hz" means solutions
            # 50 ms apart, also when the service runs faster than real time and its ticks are coarse
            by_solution = sol_t is not None and s.name in _POSITION_STREAMS
            t = sol_t if by_solution and sol_t is not None else now_s
            if hz <= 0.0 or t < self._next_due_s[s.name]:
                continue
            msgs = self._guarded([], self._build, s.name, True)
            if not msgs:  # nothing new: goes out as soon as something is, at a tick
                self._quiet_until_s[s.name] = now_s + 1.0 / hz
                continue
            self._broadcast(msgs, now_s)
            period = 1.0 / hz
            if by_solution:
                self._next_due_s[s.name] = next_output_instant_s(t, period)
            else:
                nxt = self._next_due_s[s.name] + period
                self._next_due_s[s.name] = nxt if nxt > t else t + period
        for link in self.links:
            for index in link.take_params(PARAMS_PER_TICK):
                self._send(link, [self._param_value(index)], now_s)

    def next_due_s(self, now_s: float) -> float:
        """When :meth:`tick` next has something to do by the clock alone: a time-paced stream due, a queued
        PARAM_VALUE, a link to reopen. Position streams are left out: they follow the solutions, and
        the daemon ticks at each one it publishes. A stream that was due with nothing new to send
        looks again one period later (or at any earlier tick). Lets the daemon sleep between ticks
        instead of polling."""
        t = math.inf
        for link in self.links:
            if link.has_pending_params():
                return now_s
            if not link.up:
                t = min(t, link.retry_at_s)
        for name, hz in self._rate_hz.items():
            if hz <= 0.0 or name in _POSITION_STREAMS:
                continue
            due = self._next_due_s[name]
            t = min(t, due if due > now_s else max(now_s, self._quiet_until_s[name]))
        return t

    def poll(self, now_s: float | None = None) -> None:
        """Read and answer everything the links hold now (bounded); reopen links whose time has come."""
        now = self._clock() if now_s is None else now_s
        for link in self.links:
            if not link.ensure_open(now):
                continue
            datagram = link.datagram
            for chunk in link.read(now):
                msgs = self._guarded(None, link.mav.parse_buffer, chunk) or []
                for msg in msgs:
                    self._guarded(None, self._handle, link, msg, now)
                if datagram and link.mav.reset_parser():
                    # a datagram carries whole packets: what is left is a truncated one, not the start
                    # of the next datagram's packet (it would swallow a good packet that follows)
                    self.counters["malformed"] += 1

    def filenos(self) -> list[int]:
        """File descriptors of the open links, for ``loop.add_reader(fd, component.poll)``."""
        return [fd for fd in (link.fileno() for link in self.links) if fd is not None]

    # --- rates ---------------------------------------------------------------------------------------

    def rate_hz(self, stream: str) -> float:
        return self._rate_hz[stream]

    def set_rate_hz(self, stream: str, hz: float) -> None:
        """Change a stream's rate (ValueError if out of range); it starts at the next tick."""
        if stream not in self._rate_hz:
            raise ValueError(f"no stream {stream!r}")
        check_rate_hz(stream, hz)
        self._rate_hz[stream] = float(hz)
        self._next_due_s[stream] = self._quiet_until_s[stream] = -math.inf

    # --- building messages ---------------------------------------------------------------------------

    def _build(self, stream: str, fresh_only: bool) -> list[Any]:
        if stream == "heartbeat":
            return [encode.heartbeat(self.config.identity, self._health.system_status)]
        if stream == "sys_status":
            errors = self.counters["bad_crc"] + self.counters["malformed"]
            return [encode.sys_status(self._health, errors, 0.0)]
        if stream in _RAW_SOURCES:
            sample = self._raw.get(stream)
            if sample is None or (fresh_only and self._sent_seq[stream] == self._raw_seq[stream]):
                return []
            self._sent_seq[stream] = self._raw_seq[stream]
            if stream == "scaled_pressure":
                return [encode.scaled_pressure(sample)]
            if stream == "highres_imu":
                return [encode.highres_imu(sample)]
            return [encode.gps_raw_int(sample)]
        sol = self._sol
        if sol is None or (fresh_only and self._sent_seq[stream] == self._sol_seq):
            return []
        if stream in _POSITION_STREAMS and (not encode.is_navigating(sol) or self.home_alt_m is None):
            return []
        self._sent_seq[stream] = self._sol_seq
        home = self.home_alt_m if self.home_alt_m is not None else math.nan
        if stream == "altitude":
            return [encode.altitude(sol, home)]
        if stream == "local_position_ned":
            return [encode.local_position_ned(sol, home)]
        if stream == "odometry":
            return [encode.odometry(sol, home)]
        if stream == "global_position_int":
            return [encode.global_position_int(sol, home)]
        if stream == "vfr_hud":
            return [encode.vfr_hud(sol)]
        if stream == "estimator_status":
            return [encode.estimator_status(sol)]
        return list(encode.named_value_floats(sol))

    def _param_value(self, index: int) -> Any:
        return encode.param_value(self.params.param(index).name, self.params.value(index), self.params.count, index)

    # --- sending -------------------------------------------------------------------------------------

    def _send(self, link: Link, msgs: Iterable[Any], now_s: float) -> None:
        for msg in msgs:
            self._guarded(None, link.send, msg, now_s)

    def _broadcast(self, msgs: Iterable[Any], now_s: float) -> None:
        msgs = list(msgs)
        for link in self.links:
            self._send(link, msgs, now_s)

    def _guarded(self, default: Any, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception:
            # our own bug, not the peer's: counted, logged once with its traceback, and survived
            self.counters["internal_errors"] += 1
            if not self._logged_internal:
                log.exception("MAVLink component internal error (counted in internal_errors)")
                self._logged_internal = True
            return default

    # --- receiving -----------------------------------------------------------------------------------

    def _for_us(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.system_id) and target_component in (0, self.component_id)

    def _handle(self, link: Link, msg: Any, now_s: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                self.counters["bad_crc"] += 1
            elif "signature" not in reason:  # rejected signatures are counted where they are checked
                self.counters["malformed"] += 1
            return
        self.counters["received"] += 1
        if kind.startswith("UNKNOWN"):
            self.counters["unknown_messages"] += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.system_id, self.component_id):
            # our own packet echoed back (broadcast links) - or another component using our ids
            if kind == "HEARTBEAT":
                self._check_identity(msg)
            return
        handler = self._HANDLERS.get(kind)
        if handler is not None:
            handler(self, link, msg, now_s, src)

    def _on_heartbeat(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if src in self.peers or len(self.peers) < 64:
            self.peers[src] = (int(msg.type), now_s)

    def _check_identity(self, msg: Any) -> None:
        """A heartbeat with our ids that is not ours: someone else (in bench identity: an autopilot,
        which the bench vehicle must never stand beside) uses them; ground stations see one flickering
        vehicle and sequence errors (mavlink.md §6.3)."""
        own = encode.heartbeat(self.config.identity, 0)
        if (int(msg.type), int(msg.autopilot)) == (own.type, own.autopilot):
            return
        self.counters["identity_conflicts"] += 1
        if self.counters["identity_conflicts"] == 1:
            hint = 'set [mavlink] identity = "onboard"' if self.bench else "give [mavlink] a free component_id"
            log.error(
                "MAVLink: another component beats as system %d component %d (type %d); %s",
                self.system_id,
                self.component_id,
                int(msg.type),
                hint,
            )

    def _on_param_request_list(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            link.queue_params(list(range(self.params.count)))

    def _on_param_request_read(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        index = self.params.request_read(str(msg.param_id), int(msg.param_index))
        if index is None:
            self.counters["param_read_rejected"] += 1
            return
        self._send(link, [self._param_value(index)], now_s)

    def _on_param_set(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        outcome = self.params.set(str(msg.param_id), float(msg.param_value), int(msg.param_type))
        if outcome.refused:
            self.counters["param_set_rejected"] += 1
            self.last_refusal = f"PARAM_SET {msg.param_id!r} = {msg.param_value!r} from {src}: {outcome.refused}"
            log.debug("%s", self.last_refusal)
        if outcome.index is not None:
            # broadcast the value really held, refused or not: ground stations resend until they see it
            self._broadcast([self._param_value(outcome.index)], now_s)

    def _on_command(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        command = int(msg.command)
        replies: list[Any] = []
        result = self._command(command, float(msg.param1), float(msg.param2), replies)
        if result is None:
            self.counters["unknown_commands"] += 1
            if msg.target_component == 0 and not self.bench:
                # a broadcast command we do not know is the autopilot's: do not answer for it. The bench
                # vehicle has no autopilot beside it, so it answers (MAVProxy polls GET_HOME_POSITION so)
                return
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif result != mavlink.MAV_RESULT_ACCEPTED:
            self.counters["commands_denied"] += 1
        self._send(link, [encode.command_ack(command, result, src[0], src[1]), *replies], now_s)

    def _command(self, command: int, p1: float, p2: float, replies: list[Any]) -> int | None:
        """Run one command; None = unknown. Replies to send after the ACK go into ``replies``."""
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
                hz = self._default_hz[stream.name]
            elif p2 == -1:
                hz = 0.0
            elif p2 > 0:
                hz = 1e6 / p2
            else:
                return denied
            try:
                self.set_rate_hz(stream.name, hz)
            except ValueError:
                return denied
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            stream = STREAM_BY_MSG_ID.get(int(p1))
            hz = self._rate_hz[stream.name] if stream is not None else 0.0
            interval_us = round(1e6 / hz) if hz > 0 else -1
            replies.append(encode.message_interval(int(p1), interval_us))
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p1)
            if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                replies.append(self._autopilot_version())
                return mavlink.MAV_RESULT_ACCEPTED
            stream = STREAM_BY_MSG_ID.get(msg_id)
            if stream is None:
                return denied
            msgs = self._build(stream.name, fresh_only=False)
            if not msgs:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # nothing to send yet (no solution)
            replies.extend(msgs)
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            replies.append(self._autopilot_version())
            return mavlink.MAV_RESULT_ACCEPTED
        return None

    def _autopilot_version(self) -> Any:
        return encode.autopilot_version((self.system_id << 8) | self.component_id)

    def _on_request_data_stream(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            self.counters["legacy_stream_requests"] += 1

    def _on_timesync(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        if int(msg.tc1) == 0:  # a request; tc1 != 0 is someone's answer
            self._send(link, [encode.timesync_reply(int(msg.ts1), int(now_s * 1e9))], now_s)

    def _on_mission_request_list(self, link: Link, msg: Any, now_s: float, src: tuple[int, int]) -> None:
        # only the bench vehicle speaks for the vehicle's mission; beside an autopilot it is the autopilot's
        if self.bench and self._for_us(msg.target_system, msg.target_component):
            mission_type = int(getattr(msg, "mission_type", 0))
            self._send(link, [encode.mission_count_empty(src[0], src[1], mission_type)], now_s)

    _HANDLERS: ClassVar[dict[str, Callable[[MavlinkComponent, Link, Any, float, tuple[int, int]], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "REQUEST_DATA_STREAM": _on_request_data_stream,
        "TIMESYNC": _on_timesync,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
    }
