"""The outgoing streams of the MAVLink component: their table, rates, schedule and messages.

Streams (name in ``[mavlink.rates]``, message, parameter id of its rate in Hz):

======================== ============================== =================
heartbeat                HEARTBEAT #0                   SR_HEARTBEAT_HZ
sys_status               SYS_STATUS #1                  SR_SYS_STATUS_HZ
altitude                 ALTITUDE #141                  SR_ALTITUDE_HZ
local_position_ned       LOCAL_POSITION_NED #32         SR_LPOS_NED_HZ
odometry                 ODOMETRY #331                  SR_ODOMETRY_HZ
vision_position_estimate VISION_POSITION_ESTIMATE #102  SR_VISPOS_HZ
estimator_status         ESTIMATOR_STATUS #230          SR_EST_STATUS_HZ
named_value_float        NAMED_VALUE_FLOAT #251         SR_NVF_HZ
global_position_int      GLOBAL_POSITION_INT #33        SR_GPOS_INT_HZ
vfr_hud                  VFR_HUD #74                    SR_VFR_HUD_HZ
scaled_pressure          SCALED_PRESSURE #29            SR_SCALED_PRS_HZ
highres_imu              HIGHRES_IMU #105               SR_HRES_IMU_HZ
gps_raw_int              GPS_RAW_INT #24                SR_GPS_RAW_HZ
======================== ============================== =================

A stream carries each solution or sample at most once: when nothing new has arrived it waits and goes
out at the first tick after something does. The position streams carry only navigating solutions;
home is the first one, and each new home (a start, a simulator reset) is a re-zero that increments
ODOMETRY's ``reset_counter`` (kept across restarts, telemetry.state). With an autopilot profile,
ODOMETRY also goes out while the solution is withheld, or once none followed the last valid one for
:data:`STALE_ODOMETRY_PERIODS` of its periods while the sensors report errors (they stopped answering:
83 ms at 30 Hz), or for :data:`SILENT_STALE_S` without, paced by the clock, with quality -1 (failed): the
autopilot stops fusing it at once instead of timing it out.

The position streams are paced in the solutions' own (sample) time on a grid the daemon takes its
solutions on (:meth:`StreamSchedule.output_period_s`); the grid follows every rate change, so a rate set
by MAV_CMD_SET_MESSAGE_INTERVAL is the rate sent. It is computed when a rate changes, never per solution,
and in bounded time: a stream that is on runs at MIN_STREAM_HZ (0.1 Hz) at least, so the search looks at
1000 multiples of the fastest rate at most.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from hilnav.samples import BaroSample, GpsFix, ImuSample, NavSolution
from hilnav.telemetry import encode
from hilnav.telemetry.config import (
    MAX_STREAM_HZ,
    MIN_STREAM_HZ,
    PROFILE_NAV_HZ,
    MavlinkConfig,
    StreamRates,
    check_rate_hz,
)
from hilnav.telemetry.health import Health
from hilnav.telemetry.mav import mavlink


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
    Stream("vision_position_estimate", mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE, "SR_VISPOS_HZ"),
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
POSITION_STREAMS = frozenset(
    {"altitude", "local_position_ned", "odometry", "vision_position_estimate", "global_position_int", "vfr_hud"}
)
_RAW_SOURCES = {"scaled_pressure": BaroSample, "highres_imu": ImuSample, "gps_raw_int": GpsFix}
#: the slowest output grid: the daemon takes at least 20 solutions a second (its hand-off latency)
MIN_GRID_HZ = 20.0
#: an autopilot profile's ODOMETRY goes out failed (quality -1) once no valid one followed the last for this
#: many of its periods (83 ms at 30 Hz, so the stream has no gap over 100 ms): the sensors stopped, and the
#: autopilot hears so before its own 500 ms timeout, not at the next 1 Hz health report (1.3 s before).
#: That is when the sensors also reported errors since; without (the host held the I2C worker up, a chip
#: went silent) it waits SILENT_STALE_S: a late solution is not a failed one
STALE_ODOMETRY_PERIODS = 2.5
SILENT_STALE_S = 0.25
#: past those 2.5 periods with no solution and no sensor error yet, how often to look again: the error
#: that makes it stale comes at the I2C worker's next pass, which a loaded host may delay; a period's
#: wait (33 ms) would add up to that to the stream's gap, and the looks happen only while solutions are late
STALE_LOOK_S = 0.01


def next_output_instant_s(t_s: float, period_s: float) -> float:
    """The first multiple of ``period_s`` after ``t_s``: the grid of sample time on which the daemon takes
    its solutions and the position streams go out, so that each instant's solution meets a due stream."""
    return (math.floor(t_s / period_s) + 1) * period_s


def grid_hz(rates_hz: list[float]) -> float:
    """The output grid for these position-stream rates: the smallest multiple of the fastest that every
    whole-Hz rate divides (20 and 30 Hz: 60 Hz, so both go out on time), at most MAX_STREAM_HZ (then
    the fastest: the slower ones jitter by a grid step), at least MIN_GRID_HZ."""
    on = [r for r in rates_hz if r > 0.0]
    if not on:
        return MIN_GRID_HZ
    fastest = g = max(on)
    for k in range(1, min(int(MAX_STREAM_HZ // fastest), round(MAX_STREAM_HZ / MIN_STREAM_HZ)) + 1):
        if all(abs(fastest * k / r - round(fastest * k / r)) < 1e-9 for r in on):
            g = fastest * k
            break
    if g < MIN_GRID_HZ:
        g *= math.ceil(MIN_GRID_HZ / g - 1e-9)
    return g


def default_rates_hz(config: MavlinkConfig) -> dict[str, float]:
    """Each stream's configured rate, its "auto" (0) resolved by the identity and the profile."""
    out: dict[str, float] = {}
    ardupilot_vpe = config.profile == "ardupilot" and config.ardupilot_message == "vision_position_estimate"
    for s in STREAMS:
        hz = float(getattr(config.rates, s.name))
        if hz == 0.0:
            autopilot_stream = "vision_position_estimate" if ardupilot_vpe else "odometry"
            if config.identity == "bench" and s.name in _BENCH_AUTO:
                hz = BENCH_HUD_HZ
            elif config.profile != "gcs" and s.name == autopilot_stream:
                hz = PROFILE_NAV_HZ
        out[s.name] = hz
    return out


class StreamSchedule:
    """Rates, due times and the newest data of every stream; :meth:`due` yields what to send now.

    ``counters`` is the component's dict (``sys_status`` reports its communication errors);
    ``on_rezero`` is called at each new home (the component persists the reset counter there).
    """

    def __init__(self, config: MavlinkConfig, counters: dict[str, int], reset_counter: int,
                 on_rezero: Callable[[int], None]) -> None:
        self.config = config
        self.profile = config.profile
        self._counters = counters
        self.default_hz = default_rates_hz(config)
        self.rate_hz = dict(self.default_hz)
        self._next_due_s: dict[str, float] = dict.fromkeys(self.rate_hz, -math.inf)
        self._quiet_until_s: dict[str, float] = dict.fromkeys(self.rate_hz, -math.inf)
        self._sol: NavSolution | None = None
        self._sol_seq = 0
        self._raw: dict[str, Any] = {}
        self._raw_seq: dict[str, int] = dict.fromkeys(_RAW_SOURCES, 0)
        self._sent_seq: dict[str, int] = dict.fromkeys(self.rate_hz, 0)
        self.home_alt_m: float | None = None
        self._seen_seq = 0  # the solution due() last saw, and when (the staleness of ODOMETRY's)
        self._sol_seen_s = -math.inf
        self._odo_sent_s = -math.inf  # when the last valid (not failed) ODOMETRY went out
        self._looked_s = -math.inf  # the last staleness check
        #: the sensors' error count (the service's I2C errors), read on the loop; None: not known
        self.sensor_errors: Callable[[], int] | None = None
        self._errors_at_odo = 0  # that count when the last valid ODOMETRY went out
        self._stale = False
        self.stale_events = 0
        self.reset_counter = reset_counter
        self._on_rezero = on_rezero
        self.health = Health()
        self._period_s = self._grid_period_s()

    def reconfigure(self, config: MavlinkConfig) -> dict[str, float]:
        """A new config (a reload): the new configured rates, to be applied by the caller with set_rate_hz."""
        self.config = config
        self.default_hz = default_rates_hz(config)
        return dict(self.default_hz)

    # --- input ---------------------------------------------------------------------------------------

    def publish(self, sol: NavSolution) -> None:
        self._sol = sol
        self._sol_seq += 1
        if self.home_alt_m is None and encode.is_navigating(sol):
            self.home_alt_m = sol.alt_m
            self.reset_counter += 1
            self._on_rezero(self.reset_counter)

    def rezero(self) -> None:
        """Forget home: the next navigating solution is the new origin (and a reset_counter step)."""
        self.home_alt_m = None

    def publish_raw(self, sample: ImuSample | BaroSample | GpsFix) -> None:
        for stream, kind in _RAW_SOURCES.items():
            if isinstance(sample, kind):
                self._raw[stream] = sample
                self._raw_seq[stream] += 1
                return
        raise TypeError(f"publish_raw takes ImuSample, BaroSample or GpsFix, not {type(sample).__name__}")

    def set_health(self, health: Health) -> None:
        if health.system_status != self.health.system_status:
            self._next_due_s["heartbeat"] = -math.inf
        if bool(health.nav_lost_reason) != self.withheld:
            # ODOMETRY changes pace (sample time <-> the clock): due at once in the new one
            self._next_due_s["odometry"] = self._quiet_until_s["odometry"] = -math.inf
        self.health = health

    @property
    def withheld(self) -> bool:
        """The daemon withholds the solution (a lost IMU, an estimate not yet consistent again)."""
        return bool(self.health.nav_lost_reason)

    # --- rates ---------------------------------------------------------------------------------------

    def set_rate_hz(self, stream: str, hz: float) -> None:
        if stream not in self.rate_hz:
            raise ValueError(f"no stream {stream!r}")
        check_rate_hz(stream, hz)
        self.rate_hz[stream] = float(hz)
        self._next_due_s[stream] = self._quiet_until_s[stream] = -math.inf
        if stream in POSITION_STREAMS:
            self._period_s = self._grid_period_s()

    def _grid_period_s(self) -> float:
        return 1.0 / grid_hz([self.rate_hz[n] for n in sorted(POSITION_STREAMS)])

    def output_period_s(self) -> float:
        """The period of the output grid the position streams' rates need now (it follows rate changes;
        computed at the change, not here: this runs for every solution)."""
        return self._period_s

    # --- the schedule --------------------------------------------------------------------------------

    def _failed_odometry(self, name: str) -> bool:
        return name == "odometry" and self.profile != "gcs" and self._sol is not None and (self.withheld or self._stale)

    def _stale_at_s(self) -> float:
        """When ODOMETRY turns stale if nothing new comes. With a sensor error since the last valid one (the
        chips stopped answering: ``sensor_errors``), STALE_ODOMETRY_PERIODS after it went out, so the stream's
        gap stays under 100 ms at 30 Hz; without (a host that held the worker up, a chip gone silent),
        SILENT_STALE_S after it. Never within a period of the last solution (a service that is aligning, or
        withholding, sends no valid ODOMETRY yet is not stale)."""
        hz = self.rate_hz["odometry"]
        if hz <= 0.0:
            return math.inf
        errored = self.sensor_errors is not None and self.sensor_errors() != self._errors_at_odo
        after_s = STALE_ODOMETRY_PERIODS / hz if errored else max(SILENT_STALE_S, STALE_ODOMETRY_PERIODS / hz)
        return max(self._odo_sent_s + after_s, self._sol_seen_s + 1.0 / hz)

    def _note_staleness(self, now_s: float) -> None:
        """A new solution since the last look is seen now; when it does not come in time, ODOMETRY is stale
        (an autopilot profile's then goes out failed, paced by the clock, at once)."""
        self._looked_s = now_s
        if self._sol_seq != self._seen_seq:
            self._seen_seq = self._sol_seq
            self._sol_seen_s = now_s
        stale = self.profile != "gcs" and self._sol is not None and now_s >= self._stale_at_s()
        if stale != self._stale:
            self._stale = stale
            self.stale_events += stale
            self._next_due_s["odometry"] = self._quiet_until_s["odometry"] = -math.inf  # at once, new pace

    @property
    def stale(self) -> bool:
        """ODOMETRY turned stale at the last look: no solution followed the last valid one in time, so it
        goes out failed, paced by the clock, until one does."""
        return self._stale

    def next_stale_s(self) -> float:
        """When to look whether ODOMETRY turned stale (inf: gcs profile, already failed, none yet): its
        stale time, or while that is a silent one, from STALE_ODOMETRY_PERIODS on every STALE_LOOK_S (a
        sensor error may come first)."""
        if self.profile == "gcs" or self._sol is None or self._stale or self.withheld:
            return math.inf
        t = self._stale_at_s()
        hz = self.rate_hz["odometry"]
        if self.sensor_errors is not None and hz > 0.0:
            t = min(t, max(self._looked_s + STALE_LOOK_S, self._odo_sent_s + STALE_ODOMETRY_PERIODS / hz))
        return t

    def due(self, now_s: float, build: Callable[[str, bool], list[Any]]) -> list[tuple[str, list[Any]]]:
        """The streams due now with their messages (``build(name, fresh_only)`` makes them, guarded)."""
        out: list[tuple[str, list[Any]]] = []
        self._note_staleness(now_s)
        sol_t = self._sol.t_s if self._sol is not None else None
        for s in STREAMS:
            hz = self.rate_hz[s.name]
            failed = self._failed_odometry(s.name)
            # the position streams are paced in the solutions' own (sample) time: "20 Hz" means solutions
            # 50 ms apart, also when the service runs faster than real time and its ticks are coarse
            by_solution = sol_t is not None and s.name in POSITION_STREAMS and not failed
            t = sol_t if by_solution and sol_t is not None else now_s
            if hz <= 0.0 or t < self._next_due_s[s.name]:
                continue
            msgs = build(s.name, not failed)
            if not msgs:  # nothing new: goes out as soon as something is, at a tick
                self._quiet_until_s[s.name] = now_s + 1.0 / hz
                continue
            out.append((s.name, msgs))
            if s.name == "odometry" and not failed:
                self._odo_sent_s = now_s
                self._errors_at_odo = self.sensor_errors() if self.sensor_errors is not None else 0
            period = 1.0 / hz
            if by_solution:
                self._next_due_s[s.name] = next_output_instant_s(t, period)
            else:
                nxt = self._next_due_s[s.name] + period
                self._next_due_s[s.name] = nxt if nxt > t else t + period
        return out

    def next_due_s(self, now_s: float) -> float:
        """When a clock-paced stream is next due (position streams follow the solutions instead), or
        ODOMETRY turns stale."""
        t = self.next_stale_s()
        for name, hz in self.rate_hz.items():
            if hz <= 0.0 or (name in POSITION_STREAMS and not self._failed_odometry(name)):
                continue
            due = self._next_due_s[name]
            t = min(t, due if due > now_s else max(now_s, self._quiet_until_s[name]))
        return t

    # --- messages ------------------------------------------------------------------------------------

    def build(self, stream: str, fresh_only: bool) -> list[Any]:
        if stream == "heartbeat":
            return [encode.heartbeat(self.config.identity, self.health.system_status)]
        if stream == "sys_status":
            errors = self._counters["bad_crc"] + self._counters["malformed"]
            return [encode.sys_status(self.health, errors, 0.0)]
        if stream in _RAW_SOURCES:
            return self._build_raw(stream, fresh_only)
        sol = self._sol
        if sol is None or (fresh_only and self._sent_seq[stream] == self._sol_seq):
            return []
        home = self.home_alt_m if self.home_alt_m is not None else math.nan
        if stream in POSITION_STREAMS and (not encode.is_navigating(sol) or self.home_alt_m is None):
            return []
        self._sent_seq[stream] = self._sol_seq
        if stream == "altitude":
            return [encode.altitude(sol, home)]
        if stream == "local_position_ned":
            return [encode.local_position_ned(sol, home)]
        if stream == "odometry":
            if self.profile == "gcs":
                return [encode.odometry(sol, home, self.reset_counter)]
            failed = self._failed_odometry(stream)
            return [encode.autopilot_odometry(self.profile, sol, home, self.reset_counter, failed=failed)]
        if stream == "vision_position_estimate":
            return [] if self.withheld else [encode.vision_position_estimate(sol, home, self.reset_counter)]
        if stream == "global_position_int":
            return [encode.global_position_int(sol, home)]
        if stream == "vfr_hud":
            return [encode.vfr_hud(sol)]
        if stream == "estimator_status":
            return [encode.estimator_status(sol)]
        return list(encode.named_value_floats(sol))

    def _build_raw(self, stream: str, fresh_only: bool) -> list[Any]:
        sample = self._raw.get(stream)
        if sample is None or (fresh_only and self._sent_seq[stream] == self._raw_seq[stream]):
            return []
        self._sent_seq[stream] = self._raw_seq[stream]
        if stream == "scaled_pressure":
            return [encode.scaled_pressure(sample)]
        if stream == "highres_imu":
            return [encode.highres_imu(sample)]
        return [encode.gps_raw_int(sample)]
