"""``--sim-truth URL``: the link to the external simulator whose vehicle the simulated chips follow.

The rig (:mod:`hilnav.service.simrig`) decodes and keeps the truth (``sim.livetruth``); this is the MAVLink
side, and needs nothing simulated: it asks the simulator for its true-state stream with
MAV_CMD_SET_MESSAGE_INTERVAL (SIM_STATE #108 for ArduPilot SITL, HIL_STATE_QUATERNION #115 for PX4:
both are asked, each autopilot answers the one it has), again every :data:`REQUEST_EVERY_S` while no
truth arrives (a simulator that restarted forgets it), and hands every message of those kinds to
``on_truth(msg, now_s)``.

Two ways to reach the simulator:

* its own link (``url`` is not one of ``[mavlink] outputs``): a :class:`~hilnav.telemetry.links.Link` of
  its own, read on the event loop when readable (:meth:`TruthLink.attach`);
* the output link itself (``url`` is one of them, e.g. SITL's SERIAL1 carrying ODOMETRY out and
  SIM_STATE back): the component reads that link, and hands every message to :meth:`TruthLink.observe`;
  the requests go out on the component's link. Until the component is up (at start, while waiting for
  the first message) a link of its own on the same URL is used, then closed.

The requests go to the simulator's autopilot: the sender of the truth, or before any, component 1 of
our own system id (hilnav shares the vehicle's system id beside an autopilot).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from hilnav.service.sources import Scheduler, rewatch
from hilnav.telemetry.links import Link, Transport, open_transport
from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.signing import SigningMAVLink

log = logging.getLogger("hilnav")

#: message type -> id, both asked for (sim.livetruth decodes them)
TRUTH_MESSAGES = {"SIM_STATE": 108, "HIL_STATE_QUATERNION": 115}
#: while no truth arrives, the stream is asked for again this often
REQUEST_EVERY_S = 1.0
#: a poll handles at most this many messages (1.3 s of a 100 Hz stream with a few others)
MESSAGES_PER_POLL = 256


class TruthLink:
    """See the module docstring. ``counters`` gets truth_* counts (and the link's sent/dropped/errors)."""

    def __init__(self, url: str, rate_hz: float, on_truth: Callable[[Any, float], object], *,
                 now: Callable[[], float], system_id: int, component_id: int,
                 opener: Callable[[str], Transport] = open_transport) -> None:
        self.url = url
        self.now = now  # the rig's clock
        self.rate_hz = rate_hz
        self.on_truth = on_truth
        self.system_id, self.component_id = system_id, component_id
        self.counters: dict[str, int] = dict.fromkeys(
            ("truth_messages", "truth_requests", "truth_acks_refused", "sent", "dropped", "link_errors"), 0)
        self._opener = opener
        self.link: Link | None = Link(url, self._mav_factory, self.counters, opener)
        self.target = (system_id, 1)
        self._target_learnt = False
        self._last_request_s = -1e9
        self._last_truth_s = -1e9
        self._shared: tuple[Any, Any] | None = None  # (component, its link) once observing
        self.armed = False  # the autopilot's HEARTBEAT says armed: its motors run
        self._sched: Scheduler | None = None
        self._fd: int | None = None

    def _mav_factory(self, link: Link) -> SigningMAVLink:
        return SigningMAVLink(link, self.system_id, self.component_id)

    # --- start ----------------------------------------------------------------------------------
    def wait_first(self, wait_s: float, have_truth: Callable[[], bool],
                   sleep: Callable[[float], None] = time.sleep) -> bool:
        """At start, before the service runs: read and ask until ``have_truth()`` (True) or ``wait_s``."""
        t_end = time.monotonic() + wait_s
        while time.monotonic() < t_end:
            now = self.now()
            self.poll(now)
            if have_truth():
                return True
            self.tick(now)
            sleep(0.01)
        return False

    def share(self, component: Any) -> bool:
        """When ``url`` is one of the component's links: read through it from now on (True)."""
        for link in getattr(component, "links", []):
            if link.url == self.url:
                if self.link is not None:
                    self.link.close()
                    self.link = None
                self._shared = (component, link)
                component.observers.append(self.observe)
                return True
        return False

    def attach(self, sched: Scheduler) -> None:
        """Read the own link on the loop when readable; ask for the stream while none arrives."""
        self._sched = sched
        self._register()
        sched.every("sim-truth", 0.25, self._periodic)

    def _register(self) -> None:
        if self.link is None or self._sched is None:
            return
        self.link.ensure_open(self.now())
        self._fd = rewatch(self._sched, self._fd, self.link.fileno(), self._on_readable)

    def _periodic(self) -> None:
        self._register()
        self.tick(self.now())

    def _on_readable(self) -> None:
        self.poll(self.now())

    # --- input ----------------------------------------------------------------------------------
    def poll(self, now_s: float) -> None:
        """Read what the own link holds (nothing to do when the component's link is shared)."""
        link = self.link
        if link is None or not link.ensure_open(now_s):
            return
        handled = 0
        for chunk, source in link.read(now_s):
            for msg in link.mav.parse_buffer(chunk) or []:
                handled += 1
                if handled > MESSAGES_PER_POLL:
                    break
                if msg.get_type() != "BAD_DATA":
                    link.admit(source, now_s)  # udpin: the simulator becomes the peer the requests go to
                self.observe(link, msg, now_s)
            if link.datagram:
                link.mav.reset_parser()

    def read_pending(self, now_s: float) -> None:
        """Read what waits on the link now (before the truth is called lost: the loop may have been busy,
        with the messages queued in the socket)."""
        if self._shared is not None:
            self._shared[0].poll(now_s)
        else:
            self.poll(now_s)

    def observe(self, link: Any, msg: Any, now_s: float) -> None:
        """One received message (from the own link, or the component's shared one)."""
        kind = msg.get_type()
        if kind in TRUTH_MESSAGES:
            self.counters["truth_messages"] += 1
            self._last_truth_s = now_s
            if not self._target_learnt:
                self.target = (msg.get_srcSystem(), msg.get_srcComponent())
                self._target_learnt = True
            self.on_truth(msg, now_s)
        elif kind == "HEARTBEAT" and int(msg.autopilot) != mavlink.MAV_AUTOPILOT_INVALID:
            # the autopilot's: armed means its motors run (the simulated IMU's vibration, simrig)
            self.armed = bool(int(msg.base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif (kind == "COMMAND_ACK" and int(msg.command) == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
              and int(msg.result) != mavlink.MAV_RESULT_ACCEPTED):
            self.counters["truth_acks_refused"] += 1  # the other autopilot's message: expected once each

    # --- output ---------------------------------------------------------------------------------
    def tick(self, now_s: float) -> None:
        """Ask for the stream when none arrived for REQUEST_EVERY_S (and not asked since)."""
        if now_s - self._last_truth_s < REQUEST_EVERY_S or now_s - self._last_request_s < REQUEST_EVERY_S:
            return
        self._last_request_s = now_s
        self.request(now_s)

    def request(self, now_s: float) -> None:
        interval_us = round(1e6 / self.rate_hz)
        sysid, compid = self.target
        for msg_id in TRUTH_MESSAGES.values():
            msg = mavlink.MAVLink_command_long_message(sysid, compid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       float(msg_id), float(interval_us), 0, 0, 0, 0, 0)
            if self._shared is not None:
                comp, link = self._shared
                comp.send(link, [msg], now_s)
            elif self.link is not None and self.link.ensure_open(now_s):
                self.link.send(msg, now_s)
            self.counters["truth_requests"] += 1

    def close(self) -> None:
        if self._sched is not None and self._fd is not None:
            self._sched.unwatch(self._fd, self._on_readable)
            self._fd = None
        if self.link is not None:
            self.link.close()
        if self._shared is not None:
            comp, _ = self._shared
            if self.observe in comp.observers:
                comp.observers.remove(self.observe)
            self._shared = None


__all__ = ["REQUEST_EVERY_S", "TRUTH_MESSAGES", "TruthLink"]
