"""The MAVLink 2 component of the navigation service: identity, links, signing, streams, parameters.

The daemon owns one :class:`MavlinkComponent`, hands it the latest solution (:meth:`publish`), raw
samples (:meth:`publish_raw`) and health (:meth:`set_health`), and calls :meth:`tick` from its event
loop. A tick reads what the links have received (bounded in datagrams, bytes and messages, and by a
per-link message budget with a share reserved for trusted senders, telemetry.budget), answers it
(telemetry.receive), and sends the streams that are due
(telemetry.streams). Everything a peer sends is untrusted: a bad packet, an unknown id or a refused
value is counted in :attr:`counters` and never raised.

With a signing key (``[mavlink] signing_*``) every link shares one :class:`SigningState`; its outgoing
timestamp and ODOMETRY's reset counter are kept in the state directory (telemetry.state), the
timestamp at least every 30 s and at close, and before any command that changes something is acted
on (:meth:`MavlinkComponent.make_durable`): a command recorded and replayed after a crash is older than
the persisted floor and refused (docs/service.md, "Security").

Without a key the component runs unsigned only on purpose: ``[mavlink] insecure = true`` (checked at
start-up on a board, hilnav.cmd.run), which it announces once in a STATUSTEXT.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution
from hilnav.telemetry import encode
from hilnav.telemetry.budget import InputBudget
from hilnav.telemetry.config import MavlinkConfig, parse_host_port
from hilnav.telemetry.health import Health
from hilnav.telemetry.links import Link, Transport, UdpPolicy, open_transport
from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.params import Param, ParamStore
from hilnav.telemetry.receive import Receiver, ReplyLimiter
from hilnav.telemetry.signing import SigningMAVLink, SigningState
from hilnav.telemetry.state import SAVE_INTERVAL_S, PersistentState, state_dir_from
from hilnav.telemetry.streams import STREAMS, StreamSchedule, next_output_instant_s

log = logging.getLogger("hilnav.telemetry")

__all__ = ["COUNTER_NAMES", "MavlinkComponent", "next_output_instant_s"]

#: PARAM_VALUEs sent per link per tick after PARAM_REQUEST_LIST: a request flood cannot amplify
PARAMS_PER_TICK = 32
#: state-changing commands made durable (one fsync each) per second and at once: a peer with the key
#: that floods PARAM_SETs gets "temporarily rejected", the loop keeps its time
DURABLE_SAVES_HZ = 10.0
DURABLE_SAVES_BURST = 20.0
#: what a board without a key says at start when [mavlink] insecure = true (STATUSTEXT is 50 chars), and
#: again every INSECURE_REPEAT_S, so that a ground station that connects later hears it too
INSECURE_TEXT = "hilnav: MAVLink UNSIGNED ([mavlink] insecure)"
INSECURE_REPEAT_S = 60.0

COUNTER_NAMES = (
    "sent",  # packets written to a link
    "received",  # packets decoded (any type)
    "dropped",  # packets not sent: link down, no peer yet, or no room
    "bad_crc",
    "bad_signature",  # signed with a wrong key or a stale/replayed/future timestamp
    "future_timestamps",  # authentic but stamped past the ceiling (signing.LIFT_MARGIN_S ahead of any clock)
    "gps_time_refused",  # GPS times not used for signing: before 2026 or too far ahead (signing.bump_gps)
    "unsigned_rejected",  # unsigned (not RADIO_STATUS) while signing is on
    "malformed",  # bytes that are not MAVLink (bad prefix, length, payload)
    "unknown_messages",  # message ids outside the dialect
    "param_set_rejected",  # PARAM_SET refused: unknown id, wrong type, NaN, out of range, or unstable
    "param_read_rejected",  # PARAM_REQUEST_READ of an id or index that does not exist
    "unknown_commands",
    "commands_denied",  # known command with unusable parameters
    "legacy_stream_requests",  # REQUEST_DATA_STREAM, ignored: rates are parameters here
    "link_errors",  # a link that failed to open or failed in use
    "identity_conflicts",  # another component's heartbeat carries our system and component id
    "internal_errors",  # an exception in our own handling (a bug); counted, logged once, survived
    "replies_limited",  # replies not sent: the peer's reply budget was spent (a request flood)
    "input_dropped",  # received messages/datagrams dropped unparsed: over the link's input budget
    "peer_refused",  # udpin datagrams from a sender outside allow_from
    "oversize_datagrams",  # udpin/udpout datagrams too large for MAVLink, dropped whole
    "peers_evicted",  # admitted udpin peers pushed out by newer ones (configured ones never are)
    "peers_refused_full",  # udpin senders of heartbeats only, not admitted: every place is a talking peer's
    "state_save_errors",  # the state file could not be written
    "commands_not_durable",  # state-changing commands refused: their timestamp could not be made durable
    "px4_timesync_reasked",  # a PX4 that rebooted (or came back after a silence) asked again for fast TIMESYNC
)


class MavlinkComponent:
    """See the module docstring. ``clock`` is the monotonic clock the daemon ticks with (seconds);
    ``wall_clock`` (UNIX seconds) is used only for signing timestamps; ``opener`` opens a link URL
    (tests pass in-memory transports); ``state`` replaces the state loaded from the state directory."""

    def __init__(
        self,
        config: MavlinkConfig,
        params: list[Param],
        clock: Callable[[], float],
        *,
        wall_clock: Callable[[], float] = time.time,
        opener: Callable[[str], Transport] | None = None,
        state: PersistentState | None = None,
    ) -> None:
        self.config = config
        self._clock = clock
        self._wall_clock = wall_clock
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self.system_id = config.system_id
        self.component_id = config.component_id
        self.bench = config.identity == "bench"
        self.state = state if state is not None else PersistentState.load(state_dir_from(config.state_dir))
        self._saved_at_s = clock()
        self.schedule = StreamSchedule(config, self.counters, self.state.reset_counter, self._on_rezero)
        self.receiver = Receiver(self)
        #: called with (link, message, now) for every valid message of another component (``--sim-truth``
        #: on an output link reads the simulator's truth through it: hilnav.service.simtruth)
        self.observers: list[Callable[[Link, Any, float], None]] = []
        self._logged_internal = False
        self._batching = False  # inside _batched: a nested one (poll within tick) adds nothing
        self.params = ParamStore([*params, *self._rate_params()])
        key = config.signing_key
        self.signing: SigningState | None = (
            SigningState(key, self.state.signing_timestamp, wall_clock(), clock=clock, wall_clock=wall_clock)
            if key is not None else None
        )
        self._durable_ts = self.state.signing_timestamp  # the timestamp the state file holds (fsync'd)
        self._durable_limiter = ReplyLimiter(DURABLE_SAVES_HZ, DURABLE_SAVES_BURST)
        self._insecure = key is None and config.insecure
        self._insecure_told_s = -math.inf  # when INSECURE_TEXT last went out
        if self._insecure:
            log.warning("MAVLink signing is OFF ([mavlink] insecure = true): anyone on a link can change every "
                        "parameter and stream and take the udpin places; `hilnav keygen` makes a key")
        if self.signing is not None and self.signing.recovered:
            self._save_state()  # the recovered value replaces the implausible one at once
        if opener is None:
            stations = [parse_host_port(g, "ground_stations") for g in config.ground_stations]
            policy = UdpPolicy(config.allow_from, stations, self.counters, trust_admitted=key is not None)

            def opener(url: str) -> Transport:
                return open_transport(url, policy)

        self.input_budget = InputBudget()
        self.links: list[Link] = [
            Link(url, self.mav_factory(link_id), self.counters, opener) for link_id, url in enumerate(config.outputs)
        ]

    # --- construction helpers ------------------------------------------------------------------------

    def mav_factory(self, link_id: int) -> Callable[[Link], SigningMAVLink]:
        """The MAVLink state of a link on this component's identity and signing state."""

        def make(link: Link) -> SigningMAVLink:
            return SigningMAVLink(
                link, self.system_id, self.component_id,
                on_bad_signature=lambda: self._count("bad_signature"),
                on_unsigned_rejected=lambda: self._count("unsigned_rejected"),
                on_future_timestamp=lambda: self._count("future_timestamps"),
                shared=self.signing, link_id=link_id,
            )

        return make

    def _rate_params(self) -> list[Param]:
        def getter(name: str) -> Callable[[], float]:
            return lambda: self.schedule.rate_hz[name]

        def setter(name: str) -> Callable[[float], None]:
            return lambda hz: self.set_rate_hz(name, hz)

        return [
            Param(s.param_id, getter(s.name), setter(s.name), f"rate of {s.name} in Hz (0 = off)",
                  lo=0.0, hi=10.0 if s.name == "heartbeat" else 100.0)
            for s in STREAMS
        ]

    def _count(self, name: str, n: int = 1) -> None:
        self.counters[name] += n

    def _on_rezero(self, reset_counter: int) -> None:
        self.state.reset_counter = reset_counter
        self._save_state()

    def _save_state(self) -> bool:
        if self.signing is not None:
            self.state.signing_timestamp = self.signing.timestamp
        if not self.state.save():
            if self.state.directory:
                self.counters["state_save_errors"] = self.state.save_errors
            return False
        self._durable_ts = self.state.signing_timestamp
        return True

    def make_durable(self, link: Link, now_s: float) -> bool:
        """Before a command that changes something acts: the timestamp that authorised it is in the state
        file, fsync'd, so that after a crash it is at or below the start-up floor and a replay is refused.
        False (counted in commands_not_durable): the file could not be written, or the peer sends more
        such commands than :data:`DURABLE_SAVES_HZ`; the command is then not acted on."""
        if self.signing is None or not self.state.directory:
            return True  # unsigned, or nothing kept across restarts (a desk simulation): nothing to replay against
        if link.mav.last_timestamp <= self._durable_ts:
            return True
        if self._durable_limiter.take(None, now_s) and self._save_state():
            self._saved_at_s = now_s
            return True
        self.counters["commands_not_durable"] += 1
        return False

    # --- the daemon's interface ----------------------------------------------------------------------

    @property
    def home_alt_m(self) -> float | None:
        return self.schedule.home_alt_m

    @property
    def peers(self) -> dict[tuple[int, int], tuple[int, float]]:
        return self.receiver.peers

    @property
    def last_refusal(self) -> str:
        return self.receiver.last_refusal

    @property
    def health(self) -> Health:
        return self.schedule.health

    def open(self) -> None:
        """Open every link now; one that cannot open is reported and retried at later ticks."""
        now = self._clock()
        for link in self.links:
            link.ensure_open(now)

    def close(self) -> None:
        self._save_state()
        for link in self.links:
            link.close()

    def publish(self, sol: NavSolution) -> None:
        """The latest solution; the streams carry it at their rates from the next tick."""
        self.schedule.publish(sol)

    def publish_raw(self, sample: ImuSample | BaroSample | GpsFix) -> None:
        """The latest raw sample for SCALED_PRESSURE / HIGHRES_IMU / GPS_RAW_INT."""
        self.schedule.publish_raw(sample)

    def set_health(self, health: Health) -> None:
        """New health; a change of system_status is announced by a heartbeat at the next tick."""
        self.schedule.set_health(health)

    def rezero(self) -> None:
        """The estimator restarted (a simulator reset): the next navigating solution is a new home."""
        self.schedule.rezero()

    def note_unix_time(self, unix_s: float) -> None:
        """GPS time (UNIX seconds): the outgoing signing timestamp never falls behind it, if it is plausible
        (:meth:`SigningState.bump_gps`: not before 2026, not far past our best estimate of the time)."""
        if self.signing is not None and math.isfinite(unix_s) and not self.signing.bump_gps(unix_s):
            self.counters["gps_time_refused"] += 1

    def apply_rates(self, config: MavlinkConfig) -> list[str]:
        """A reloaded config's ``[mavlink.rates]``: the streams whose configured rate changed take it now
        (a rate set since by a ground station is replaced); the names of those changed."""
        old, self.config = self.schedule.default_hz, config
        new = self.schedule.reconfigure(config)
        changed = [n for n in new if new[n] != old[n]]
        for name in changed:
            self.set_rate_hz(name, new[name])
        return changed

    def clock_now(self) -> float:
        """The service clock now (seconds): the clock of every sample time and of TIMESYNC's tc1."""
        return self._clock()

    def output_period_s(self) -> float:
        """The grid of sample time the daemon takes its solutions on: it follows every rate change."""
        return self.schedule.output_period_s()

    def tick(self, now_s: float, poll: bool = True) -> None:
        """Answer what was received (unless ``poll`` is False: a caller that watches the links' file
        descriptors polls when one is readable), send what is due, each link's messages in one write.
        Never blocks, never raises for a peer's input."""
        with self._batched():
            if self._insecure and now_s - self._insecure_told_s >= INSECURE_REPEAT_S:
                self._insecure_told_s = now_s
                self.broadcast([mavlink.MAVLink_statustext_message(
                    mavlink.MAV_SEVERITY_WARNING, INSECURE_TEXT.encode("ascii"))], now_s)
            if poll:
                self.poll(now_s)
            if self.signing is not None:
                self.signing.bump(self._wall_clock())
                if now_s - self._saved_at_s >= SAVE_INTERVAL_S:
                    self._saved_at_s = now_s
                    self._save_state()
            for _name, msgs in self.schedule.due(
                    now_s, lambda n, fresh: self.guarded([], self.schedule.build, n, fresh)):
                self.broadcast(msgs, now_s)
            for link in self.links:
                for index in link.take_params(PARAMS_PER_TICK):
                    self.send(link, [self.param_value(index)], now_s)

    @contextlib.contextmanager
    def _batched(self) -> Iterator[None]:
        """What is sent inside goes out per link in one datagram or serial write (links.BATCH_MAX_B)."""
        if self._batching:
            yield
            return
        self._batching = True
        for link in self.links:
            link.begin_batch()
        try:
            yield
        finally:
            self._batching = False  # inside _batched: a nested one (poll within tick) adds nothing
            for link in self.links:
                self.guarded(None, link.flush)

    def next_due_s(self, now_s: float) -> float:
        """When :meth:`tick` next has something to do by the clock alone: a time-paced stream due, a queued
        PARAM_VALUE, a link to reopen. Position streams are left out: they follow the solutions, and
        the daemon ticks at each one it publishes. Lets the daemon sleep between ticks."""
        t = self.schedule.next_due_s(now_s)
        for link in self.links:
            if link.has_pending_params():
                return now_s
            if not link.up:
                t = min(t, link.retry_at_s)
        return t

    def next_stale_s(self) -> float:
        """When an autopilot profile's ODOMETRY turns stale unless a solution comes first (a tick then
        sends it failed; inf when nothing can turn stale)."""
        return self.schedule.next_stale_s()

    def odometry_stale(self) -> bool:
        """Whether an autopilot profile's ODOMETRY has turned stale (the solutions stopped): its failed
        messages are then paced by the clock, since no solution comes to tick the component."""
        return self.schedule.stale

    def next_reopen_s(self) -> float:
        """When a link that is down is next tried (inf: all are up); a tick with ``poll`` reopens it."""
        return min((link.retry_at_s for link in self.links if not link.up), default=math.inf)

    def poll(self, now_s: float | None = None) -> None:
        """Read and answer what the links hold now (bounded); reopen links whose time has come."""
        now = self._clock() if now_s is None else now_s
        with self._batched():
            for link in self.links:
                if link.ensure_open(now):
                    self.guarded(None, self.receiver.poll_link, link, now)

    def filenos(self) -> list[int]:
        """File descriptors of the open links, for ``loop.add_reader(fd, component.poll)``."""
        return [fd for fd in (link.fileno() for link in self.links) if fd is not None]

    # --- rates ---------------------------------------------------------------------------------------

    def rate_hz(self, stream: str) -> float:
        return self.schedule.rate_hz[stream]

    def set_rate_hz(self, stream: str, hz: float) -> None:
        """Change a stream's rate (ValueError if out of range); it starts at the next tick."""
        self.schedule.set_rate_hz(stream, hz)

    # --- sending -------------------------------------------------------------------------------------

    def param_value(self, index: int) -> Any:
        return encode.param_value(self.params.param(index).name, self.params.value(index), self.params.count, index)

    def autopilot_version(self) -> Any:
        return encode.autopilot_version((self.system_id << 8) | self.component_id)

    def send(self, link: Link, msgs: Iterable[Any], now_s: float) -> None:
        for msg in msgs:
            self.guarded(None, link.send, msg, now_s)

    def broadcast(self, msgs: Iterable[Any], now_s: float) -> None:
        msgs = list(msgs)
        for link in self.links:
            self.send(link, msgs, now_s)

    def guarded(self, default: Any, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception:
            # our own bug, not the peer's: counted, logged once with its traceback, and survived
            self.counters["internal_errors"] += 1
            if not self._logged_internal:
                log.exception("MAVLink component internal error (counted in internal_errors)")
                self._logged_internal = True
            return default
