"""The component on an in-memory link with a virtual clock: identity, rates, parameters, commands."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hilnav.samples import PHASE_ALIGN, BaroSample
from hilnav.telemetry.config import MavlinkConfig, StreamRates
from hilnav.telemetry.health import Health, SensorHealth
from hilnav.telemetry.mav import mavlink
from hilnav.telemetry.params import Param
from hilnav.telemetry.receive import PX4_REBOOT_SILENCE_S

SYS, COMP = 42, 191
m = mavlink


def gain_param(store: dict[str, float], name: str = "C1") -> Param:
    """A parameter that refuses non-positive values, like a loop gain failing Routh-Hurwitz."""

    def set_(v: float) -> None:
        if v <= 0.0:
            raise ValueError("C1 must be > 0 for a stable loop")
        store[name] = v

    return Param(name, lambda: store[name], set_)


def cfg(**kw: Any) -> MavlinkConfig:
    kw.setdefault("system_id", SYS)
    return MavlinkConfig(**kw)


# --- identity ------------------------------------------------------------------------------------------


def test_heartbeat_identity_onboard_and_bench(rig: Any, pick: Any) -> None:
    r = rig(cfg())
    (hb,) = pick(r.tick(), "HEARTBEAT")
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (SYS, 191)
    assert (hb.type, hb.autopilot, hb.system_status) == (18, 8, m.MAV_STATE_BOOT)
    b = rig(cfg(identity="bench"))
    (hb,) = pick(b.tick(), "HEARTBEAT")
    assert (hb.get_srcComponent(), hb.type, hb.autopilot) == (1, 0, 0)


def test_heartbeat_follows_health_and_beats_at_once_on_change(rig: Any, pick: Any) -> None:
    r = rig(cfg())
    r.tick()
    ok = SensorHealth(True, True, True)
    r.comp.set_health(Health(imu=ok, baro=ok, gps=ok, navigating=True, booting=False))
    (hb,) = pick(r.tick(), "HEARTBEAT")  # not a second later: the change is announced
    assert hb.system_status == m.MAV_STATE_ACTIVE
    r.comp.set_health(Health(imu=ok, baro=SensorHealth(True, True, False), gps=ok, navigating=True, booting=False))
    (hb,) = pick(r.tick(), "HEARTBEAT")
    assert hb.system_status == m.MAV_STATE_CRITICAL
    (st,) = pick(r.run(1.0), "SYS_STATUS")
    assert st.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE == 0


def test_bench_turns_hud_streams_on(rig: Any, pick: Any, sol: Any) -> None:
    r = rig(cfg(identity="bench"))
    out = r.run(2.0, each=lambda t: r.comp.publish(sol(t_s=t)))
    assert len(pick(out, "GLOBAL_POSITION_INT")) == pytest.approx(10, abs=1)
    assert len(pick(out, "VFR_HUD")) == pytest.approx(10, abs=1)
    o = rig(cfg())
    out = o.run(2.0, each=lambda t: o.comp.publish(sol(t_s=t)))
    assert not pick(out, "GLOBAL_POSITION_INT") and not pick(out, "VFR_HUD")


# --- rates ---------------------------------------------------------------------------------------------


def test_stream_rates_with_virtual_clock(rig: Any, pick: Any, sol: Any) -> None:
    rates = StreamRates(altitude=20, local_position_ned=10, odometry=5, estimator_status=2, named_value_float=1)
    r = rig(cfg(rates=rates))
    out = r.run(10.0, each=lambda t: r.comp.publish(sol(t_s=t)))  # 100 Hz solutions, 100 Hz ticks
    counts = {k: len(pick(out, k)) for k in ("ALTITUDE", "LOCAL_POSITION_NED", "ODOMETRY", "ESTIMATOR_STATUS")}
    assert counts == {
        "ALTITUDE": pytest.approx(200, abs=1),
        "LOCAL_POSITION_NED": pytest.approx(100, abs=1),
        "ODOMETRY": pytest.approx(50, abs=1),
        "ESTIMATOR_STATUS": pytest.approx(20, abs=1),
    }
    assert len(pick(out, "HEARTBEAT")) == pytest.approx(10, abs=1)
    assert len(pick(out, "NAMED_VALUE_FLOAT")) == pytest.approx(10 * 9, abs=9)
    # the time stamp is the solution's sample time, in order
    stamps = [a.time_usec for a in pick(out, "ALTITUDE")]
    assert stamps == sorted(stamps) and stamps[0] > 0


def test_a_solution_is_sent_once_and_late_ones_at_the_next_tick(rig: Any, pick: Any, sol: Any) -> None:
    r = rig(cfg())
    r.comp.publish(sol(t_s=1.0))
    assert len(pick(r.tick(), "ALTITUDE")) == 1
    assert pick(r.run(1.0), "ALTITUDE") == []  # nothing new: nothing resent
    r.comp.publish(sol(t_s=2.0))
    (alt,) = pick(r.tick(), "ALTITUDE")
    assert alt.time_usec == 2_000_000


def test_home_is_the_first_navigating_altitude(rig: Any, pick: Any, sol: Any) -> None:
    r = rig(cfg())
    r.comp.publish(sol(t_s=1.0, phase=PHASE_ALIGN, alt_m=10.0))
    out = r.tick()
    assert pick(out, "ALTITUDE") == [] and pick(out, "LOCAL_POSITION_NED") == []
    assert len(pick(out, "ESTIMATOR_STATUS")) == 1  # status goes out while aligning, flags 0
    r.comp.publish(sol(t_s=2.0, alt_m=300.0))
    r.run(0.1)
    r.comp.publish(sol(t_s=3.0, alt_m=305.5))
    (alt,) = pick(r.tick(), "ALTITUDE")
    assert (alt.altitude_amsl, alt.altitude_relative) == (305.5, 5.5)


def test_raw_streams_when_enabled(rig: Any, pick: Any) -> None:
    r = rig(cfg(rates=StreamRates(scaled_pressure=10)))
    r.comp.publish_raw(BaroSample(t_s=1.0, pressure_pa=100000.0, temp_c=20.0, alt_m=110.0))
    (p,) = pick(r.tick(), "SCALED_PRESSURE")
    assert p.press_abs == pytest.approx(1000.0)
    with pytest.raises(TypeError):
        r.comp.publish_raw(object())  # type: ignore[arg-type]


def command(target_component: int, cmd: int, p1: float = 0, p2: float = 0) -> Any:
    return m.MAVLink_command_long_message(SYS, target_component, cmd, 0, p1, p2, 0, 0, 0, 0, 0)


def test_set_and_get_message_interval(rig: Any, pick: Any, sol: Any) -> None:
    r = rig(cfg())
    r.send(command(COMP, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ALTITUDE, 200_000))  # 5 Hz
    (ack,) = pick(r.tick(), "COMMAND_ACK")
    assert (ack.command, ack.result) == (m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_RESULT_ACCEPTED)
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert r.comp.rate_hz("altitude") == pytest.approx(5.0)
    r.send(command(COMP, m.MAV_CMD_GET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ALTITUDE))
    out = r.tick()
    assert pick(out, "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED
    (mi,) = pick(out, "MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (m.MAVLINK_MSG_ID_ALTITUDE, 200_000)
    out = r.run(4.0, each=lambda t: r.comp.publish(sol(t_s=t)))
    assert len(pick(out, "ALTITUDE")) == pytest.approx(20, abs=1)
    # the parameter shows the same rate
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"SR_ALTITUDE_HZ", -1))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert pv.param_value == pytest.approx(5.0)
    # -1 disables, 0 restores the default
    r.send(command(COMP, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ALTITUDE, -1))
    r.tick()
    assert r.comp.rate_hz("altitude") == 0.0
    r.send(command(COMP, m.MAV_CMD_GET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ALTITUDE))
    assert pick(r.tick(), "MESSAGE_INTERVAL")[0].interval_us == -1
    r.send(command(COMP, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ALTITUDE, 0))
    r.tick()
    assert r.comp.rate_hz("altitude") == 20.0


@pytest.mark.parametrize(
    ("p1", "p2"),
    [
        (m.MAVLINK_MSG_ID_ALTITUDE, 100.0),  # 10 kHz: faster than the component ticks
        (m.MAVLINK_MSG_ID_ALTITUDE, -5.0),
        (m.MAVLINK_MSG_ID_ALTITUDE, math.nan),
        (m.MAVLINK_MSG_ID_HEARTBEAT, -1.0),  # the heartbeat cannot be switched off
        (m.MAVLINK_MSG_ID_ATTITUDE, 100_000.0),  # not a stream of this component
        (math.nan, 100_000.0),
        (-3.0, 100_000.0),
    ],
)
def test_unusable_intervals_are_denied(rig: Any, pick: Any, p1: float, p2: float) -> None:
    r = rig(cfg())
    r.send(command(COMP, m.MAV_CMD_SET_MESSAGE_INTERVAL, p1, p2))
    (ack,) = pick(r.tick(), "COMMAND_ACK")
    assert ack.result == m.MAV_RESULT_DENIED
    assert r.comp.rate_hz("altitude") == 20.0 and r.comp.rate_hz("heartbeat") == 1.0
    assert r.comp.counters["commands_denied"] == 1


def test_request_message_one_shot(rig: Any, pick: Any, sol: Any) -> None:
    r = rig(cfg(rates=StreamRates(odometry=0)))
    r.send(command(COMP, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_ODOMETRY))
    assert pick(r.tick(), "COMMAND_ACK")[0].result == m.MAV_RESULT_TEMPORARILY_REJECTED  # no solution yet
    r.comp.publish(sol())
    r.tick()
    r.send(command(COMP, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_ODOMETRY))
    out = r.tick()
    assert pick(out, "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED
    assert len(pick(out, "ODOMETRY")) == 1
    r.send(command(COMP, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    (av,) = pick(r.tick(), "AUTOPILOT_VERSION")
    assert av.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT


def test_unknown_command_unsupported_only_when_addressed(rig: Any, pick: Any) -> None:
    r = rig(cfg())
    r.send(command(COMP, m.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    (ack,) = pick(r.tick(), "COMMAND_ACK")
    assert (ack.command, ack.result) == (m.MAV_CMD_COMPONENT_ARM_DISARM, m.MAV_RESULT_UNSUPPORTED)
    r.send(command(0, m.MAV_CMD_COMPONENT_ARM_DISARM, 1))  # broadcast: the autopilot's to answer
    assert pick(r.tick(), "COMMAND_ACK") == []
    r.send(command(1, m.MAV_CMD_GET_MESSAGE_INTERVAL, 141))  # addressed to another component
    assert pick(r.tick(), "COMMAND_ACK") == []
    assert r.comp.counters["unknown_commands"] == 2
    bench = rig(cfg(identity="bench"))
    bench.send(command(0, m.MAV_CMD_GET_HOME_POSITION))  # no autopilot here: the bench vehicle answers
    assert pick(bench.tick(), "COMMAND_ACK")[0].result == m.MAV_RESULT_UNSUPPORTED
    r.send(m.MAVLink_command_int_message(SYS, COMP, 0, 511, 0, 0, 141, 100_000, 0, 0, 0, 0, 0))
    assert pick(r.tick(), "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED  # COMMAND_INT too
    assert r.comp.rate_hz("altitude") == pytest.approx(10.0)


def test_timesync_mission_and_legacy_stream_request(rig: Any, pick: Any) -> None:
    r = rig(cfg(identity="bench"))
    r.send(m.MAVLink_timesync_message(0, 123456789))
    (ts,) = pick(r.tick(), "TIMESYNC")
    assert ts.ts1 == 123456789 and ts.tc1 == round(r.now_s * 1e9)
    r.send(m.MAVLink_timesync_message(5, 6))  # someone's answer: not ours to answer
    assert pick(r.tick(), "TIMESYNC") == []
    r.send(m.MAVLink_mission_request_list_message(SYS, 1, 0))
    (mc,) = pick(r.tick(), "MISSION_COUNT")
    assert (mc.count, mc.target_system, mc.target_component) == (0, 255, 190)
    r.send(m.MAVLink_request_data_stream_message(SYS, 1, 0, 4, 1))
    r.tick()
    assert r.comp.counters["legacy_stream_requests"] == 1
    assert r.comp.rate_hz("altitude") == 20.0
    onboard = rig(cfg())
    onboard.send(m.MAVLink_mission_request_list_message(SYS, 0, 0))
    assert pick(onboard.tick(), "MISSION_COUNT") == []  # the autopilot owns the mission


# --- parameters ----------------------------------------------------------------------------------------


def test_param_list_read_set_round_trip(rig: Any, pick: Any) -> None:
    held = {"C1": 0.04}
    r = rig(cfg(), params=[gain_param(held)])
    r.send(m.MAVLink_param_request_list_message(SYS, COMP))
    values = pick(r.tick(), "PARAM_VALUE")
    count = r.comp.params.count
    assert count == 14 and len(values) == count
    assert {v.param_index for v in values} == set(range(count))
    assert all(v.param_count == count and v.param_type == m.MAV_PARAM_TYPE_REAL32 for v in values)
    by_id = {v.param_id: v.param_value for v in values}
    assert by_id["C1"] == pytest.approx(0.04) and by_id["SR_ALTITUDE_HZ"] == 20.0

    r.send(m.MAVLink_param_set_message(SYS, COMP, b"C1", 0.05, m.MAV_PARAM_TYPE_REAL32))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert (pv.param_id, pv.param_index) == ("C1", 0) and pv.param_value == pytest.approx(0.05)
    assert held["C1"] == pytest.approx(0.05)

    # refused: the echo carries the value really held
    r.send(m.MAVLink_param_set_message(SYS, COMP, b"C1", -1.0, m.MAV_PARAM_TYPE_REAL32))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert pv.param_value == pytest.approx(0.05)
    assert r.comp.counters["param_set_rejected"] == 1
    assert "stable" in r.comp.last_refusal

    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"", 0))  # by index
    assert pick(r.tick(), "PARAM_VALUE")[0].param_id == "C1"


@pytest.mark.parametrize(
    ("pid", "value", "ptype"),
    [
        (b"C1", math.nan, 9),
        (b"C1", math.inf, 9),
        (b"C1", 1.0, m.MAV_PARAM_TYPE_INT32),
        (b"SR_ALTITUDE_HZ", 1e6, 9),
        (b"SR_HEARTBEAT_HZ", 0.0, 9),
    ],
)
def test_param_set_refusals_echo_held_value(rig: Any, pick: Any, pid: bytes, value: float, ptype: int) -> None:
    held = {"C1": 0.04}
    r = rig(cfg(), params=[gain_param(held)])
    before = {n: r.comp.params.value(i) for i, n in enumerate(r.comp.params.names)}
    r.send(m.MAVLink_param_set_message(SYS, COMP, pid, value, ptype))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert pv.param_value == pytest.approx(before[pid.decode()])
    assert r.comp.counters["param_set_rejected"] == 1


def test_bad_param_ids_are_counted_not_echoed(rig: Any, pick: Any) -> None:
    r = rig(cfg(), params=[gain_param({"C1": 0.04})])
    for pid in (b"NOPE", b"c1", b"\xff\xfe", b"C1 ", b"A" * 16):
        r.send(m.MAVLink_param_set_message(SYS, COMP, pid, 1.0, 9))
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"NOPE", -1))
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"", 99))
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"C1", -7))
    assert pick(r.tick(), "PARAM_VALUE") == []
    assert r.comp.counters["param_set_rejected"] == 5
    assert r.comp.counters["param_read_rejected"] == 3


def test_sixteen_character_id_on_the_wire(rig: Any, pick: Any) -> None:
    held = {"ABCDEFGHIJKLMNOP": 1.0}
    r = rig(cfg(), params=[Param("ABCDEFGHIJKLMNOP", lambda: held["ABCDEFGHIJKLMNOP"], lambda v: None)])
    r.send(m.MAVLink_param_request_read_message(SYS, COMP, b"ABCDEFGHIJKLMNOP", -1))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert pv.param_id == "ABCDEFGHIJKLMNOP"


def test_param_declaration_errors() -> None:
    from hilnav.telemetry.params import ParamStore

    with pytest.raises(ValueError, match="16"):
        ParamStore([Param("A" * 17, lambda: 0.0, lambda v: None)])
    with pytest.raises(ValueError, match="twice"):
        ParamStore([Param("X", lambda: 0.0, lambda v: None)] * 2)


def test_requests_for_others_are_ignored(rig: Any, pick: Any) -> None:
    r = rig(cfg())
    r.send(m.MAVLink_param_request_list_message(SYS, 1))
    r.send(m.MAVLink_param_request_list_message(SYS + 1, 0))
    r.send(m.MAVLink_param_set_message(SYS, 1, b"SR_ALTITUDE_HZ", 1.0, 9))
    assert pick(r.tick(), "PARAM_VALUE") == []
    assert r.comp.rate_hz("altitude") == 20.0
    r.send(m.MAVLink_param_request_list_message(0, 0))  # broadcast: everyone answers
    assert len(pick(r.tick(), "PARAM_VALUE")) == r.comp.params.count


def test_request_list_flood_is_paced(rig: Any, pick: Any) -> None:
    params = [Param(f"P{i:03d}", lambda: 1.0, lambda v: None) for i in range(100)]
    r = rig(cfg(), params=params)
    r.send(*[m.MAVLink_param_request_list_message(SYS, COMP) for _ in range(50)])
    first = pick(r.tick(), "PARAM_VALUE")
    assert len(first) == 32  # not 50 x 112: one list per link, paced
    rest = pick(r.run(0.1), "PARAM_VALUE")
    assert len(first) + len(rest) == r.comp.params.count


def test_failing_getter_and_setter_do_not_escape(rig: Any, pick: Any) -> None:
    def boom() -> float:
        raise RuntimeError("sensor gone")

    def bad_set(v: float) -> None:
        raise KeyError("bug")

    r = rig(cfg(), params=[Param("BROKEN", boom, bad_set)])
    r.send(m.MAVLink_param_set_message(SYS, COMP, b"BROKEN", 1.0, 9))
    (pv,) = pick(r.tick(), "PARAM_VALUE")
    assert math.isnan(pv.param_value)
    assert r.comp.counters["param_set_rejected"] == 1 and r.comp.counters["internal_errors"] == 0


def test_own_echo_and_unknown_ids(rig: Any, pick: Any, gcs_cls: Any) -> None:
    r = rig(cfg())
    me = gcs_cls(SYS, COMP)
    r.transport.inbox.append(me.pack(m.MAVLink_param_request_list_message(SYS, COMP)))
    assert pick(r.tick(), "PARAM_VALUE") == []  # our own packet looped back
    # a well-framed packet with message id 12345, which no dialect defines
    r.transport.inbox.append(bytes.fromhex("fd0100000001bf393000") + b"\x07\x00\x00")
    r.tick()
    assert r.comp.counters["unknown_messages"] == 1


def test_peer_heartbeats_are_recorded(rig: Any) -> None:
    r = rig(cfg())
    r.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    r.tick()
    assert r.comp.peers[(255, 190)][0] == m.MAV_TYPE_GCS


def test_corrupted_and_truncated_packets_are_counted(rig: Any, gcs_cls: Any) -> None:
    r = rig(cfg(), datagram=True)
    good = bytearray(gcs_cls().pack(m.MAVLink_param_request_list_message(SYS, COMP)))
    bad = bytearray(good)
    bad[12] ^= 0x40  # a payload bit: the CRC no longer matches
    r.transport.inbox += [bytes(bad), bytes(good[:9]), bytes(good)]
    out = r.tick()
    assert r.comp.counters["bad_crc"] == 1
    assert r.comp.counters["malformed"] == 1  # the truncated datagram, dropped with its datagram
    assert len([x for x in out if x.get_type() == "PARAM_VALUE"]) == r.comp.params.count  # the good one


def test_bench_identity_beside_an_autopilot_is_reported(rig: Any, gcs_cls: Any) -> None:
    r = rig(cfg(identity="bench"))
    autopilot = gcs_cls(SYS, 1)
    r.transport.inbox.append(autopilot.pack(m.MAVLink_heartbeat_message(2, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3)))
    r.tick()
    assert r.comp.counters["identity_conflicts"] == 1
    own_echo = gcs_cls(SYS, 1)
    r.transport.inbox.append(own_echo.pack(m.MAVLink_heartbeat_message(0, 0, 0, 0, 4, 3)))
    r.tick()
    assert r.comp.counters["identity_conflicts"] == 1  # our own beat looped back is not a conflict
    onboard = rig(cfg())
    onboard.transport.inbox.append(autopilot.pack(m.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)))
    onboard.tick()
    assert onboard.comp.counters["identity_conflicts"] == 0  # beside an autopilot is where onboard belongs


# --- PX4 time synchronisation --------------------------------------------------------------------------


def px4_heartbeat() -> Any:
    return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 0, 0, m.MAV_STATE_STANDBY, 3)


def test_px4_is_asked_for_fast_timesync_until_it_acknowledges(rig: Any, pick: Any, gcs_cls: Any) -> None:
    r = rig(cfg(profile="px4"), gcs=gcs_cls(1, 1))  # PX4: system 1, autopilot component 1
    r.send(px4_heartbeat())
    (req,) = pick(r.tick(), "COMMAND_LONG")
    assert (req.target_system, req.target_component, req.command) == (1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert (req.param1, req.param2) == (m.MAVLINK_MSG_ID_TIMESYNC, 20_000)  # 50 Hz
    r.send(px4_heartbeat())  # within a second: not asked again
    assert pick(r.tick(0.5), "COMMAND_LONG") == []
    r.send(px4_heartbeat())  # no answer after a second (a lost datagram): asked again
    assert len(pick(r.tick(0.6), "COMMAND_LONG")) == 1
    r.send(m.MAVLink_command_ack_message(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_RESULT_ACCEPTED, 0, 0, SYS, COMP))
    r.tick()
    r.send(px4_heartbeat())
    assert pick(r.tick(2.0), "COMMAND_LONG") == []  # acknowledged: done
    # a PX4 that never accepts (silent, or refusing: a refusal may be of another request, it ends nothing):
    # 30 tries, then no more
    silent = rig(cfg(profile="px4"), gcs=gcs_cls(1, 1))
    asked = 0
    for _ in range(40):
        silent.send(px4_heartbeat(), m.MAVLink_command_ack_message(
            m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_RESULT_DENIED, 0, 0, SYS, COMP))
        asked += len(pick(silent.tick(1.0), "COMMAND_LONG"))
    assert asked == 30
    # with another profile, or another autopilot, nothing is asked
    for c, hb in ((cfg(profile="ardupilot"), px4_heartbeat()),
                  (cfg(profile="px4"), m.MAVLink_heartbeat_message(2, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3, 3))):
        o = rig(c, gcs=gcs_cls(1, 1))
        o.send(hb)
        assert pick(o.tick(), "COMMAND_LONG") == []


def test_a_px4_that_rebooted_is_asked_again_for_fast_timesync(rig: Any, pick: Any, gcs_cls: Any) -> None:
    """A rate set by SET_MESSAGE_INTERVAL dies with a PX4 reboot: after a heartbeat silence longer than a
    reboot's, or a TIMESYNC request whose clock went back, the asking starts again, tries included."""
    r = rig(cfg(profile="px4"), gcs=gcs_cls(1, 1))
    r.send(px4_heartbeat())
    assert len(pick(r.tick(), "COMMAND_LONG")) == 1
    r.send(m.MAVLink_command_ack_message(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_RESULT_ACCEPTED, 0, 0, SYS, COMP))
    r.tick()
    for _ in range(2):  # beating at 1 Hz, acknowledged: nothing more
        r.send(px4_heartbeat())
        assert pick(r.tick(1.0), "COMMAND_LONG") == []
    r.tick(PX4_REBOOT_SILENCE_S + 0.5)  # the reboot: no heartbeat
    r.send(px4_heartbeat())
    (req,) = pick(r.tick(), "COMMAND_LONG")
    assert (req.command, req.param1, req.param2) == (m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_TIMESYNC, 20_000)
    r.send(m.MAVLink_command_ack_message(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_RESULT_ACCEPTED, 0, 0, SYS, COMP))
    r.tick()
    # a reboot quicker than the silence shows in its TIMESYNC clock (ts1, ns since its boot) going back
    r.send(m.MAVLink_timesync_message(0, 50_000_000_000))
    r.tick(0.5)
    r.send(px4_heartbeat())
    assert pick(r.tick(0.5), "COMMAND_LONG") == []
    r.send(m.MAVLink_timesync_message(0, 2_000_000_000))
    r.tick(0.5)
    r.send(px4_heartbeat())
    assert len(pick(r.tick(0.5), "COMMAND_LONG")) == 1
    assert r.comp.counters["px4_timesync_reasked"] == 2


def test_timesync_reply_leaves_before_the_rest_of_the_poll(rig: Any, gcs_cls: Any) -> None:
    """PX4 uses only round trips under 10 ms (Timesync.hpp MAX_RTT_SAMPLE): the reply is written at once,
    not held in the tick's batch behind the handling of everything else read in the same poll."""
    r = rig(cfg(profile="px4"), gcs=gcs_cls(1, 1), datagram=True)
    r.send(m.MAVLink_timesync_message(0, 123456789), m.MAVLink_param_request_list_message(SYS, COMP))
    r.now_s += 0.01
    writes: list[int] = []
    tr = r.transport
    tr.write = lambda buf: writes.append(len(r.gcs.parse([buf]))) or True  # type: ignore[method-assign]
    r.comp.tick(r.now_s)
    assert len(writes) >= 2 and writes[0] == 1  # the TIMESYNC reply went alone, first


def test_px4_timesync_at_50_hz_is_answered_in_full(rig: Any, pick: Any, gcs_cls: Any) -> None:
    """PX4 asked for 50 Hz gets 50 replies a second, beside a parameter list (outside the 20/s reply budget)."""
    r = rig(cfg(profile="px4"), gcs=gcs_cls(1, 1))
    replies = 0
    for i in range(500):  # 10 s at 50 Hz
        r.send(m.MAVLink_timesync_message(0, 1000 + i))
        if i % 50 == 0:
            r.send(m.MAVLink_param_request_list_message(SYS, COMP))
        replies += len(pick(r.tick(0.02), "TIMESYNC"))
    assert replies == 500 and r.comp.counters["replies_limited"] == 0
    n = 0
    # a flood of requests is still bounded: a burst of 100, then 100 a second per peer (40 a poll: within
    # the input budget's shared 48 a poll, so that every request is parsed and the reply budget decides)
    for i in range(300):
        r.send(m.MAVLink_timesync_message(0, 5000 + i))
        if i % 40 == 39 or i == 299:
            n += len(pick(r.tick(0.001), "TIMESYNC"))
    assert n == pytest.approx(100, abs=2) and r.comp.counters["replies_limited"] == 300 - n


def test_a_busy_autopilot_link_is_read_in_full(rig: Any) -> None:
    """PX4's onboard link carries about 425 messages a second (385 of its streams + TIMESYNC at 50 Hz):
    every one is handled, none dropped for the input budget; a flood beyond the budget still is."""
    from tests.telemetry.conftest import Gcs

    r = rig(cfg(profile="px4"), datagram=True)
    px4 = Gcs(1, 1)
    att = px4.pack(m.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    for _ in range(500):  # 10 s, ticks of 20 ms with 10 datagrams each: 500 messages a second
        r.transport.inbox.extend([att] * 10)
        r.tick(0.02)
    assert r.comp.counters["received"] == 5000 and r.comp.counters["input_dropped"] == 0
    # 3 s at 6400 a second in polls of 10 ms (64 datagrams each: more than the 48 of the shared pool a poll,
    # 14 400 over the 300 polls): the burst (2000) and 2000 a second pass, the rest not
    for _ in range(300):
        r.transport.inbox.extend([att] * 64)
        r.tick(0.01)
    flood = r.comp.counters["received"] - 5000
    assert flood == pytest.approx(2000 + 3 * 2000, abs=100)
    assert r.comp.counters["input_dropped"] == 19200 - flood
