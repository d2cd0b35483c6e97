"""hilnav.telemetry.mav: one dialect, MAVLink 2, chosen before pymavlink's mavutil is first imported."""

from __future__ import annotations

import os

from hilnav.telemetry import mav


def test_the_dialect_is_mavlink2_ardupilotmega_with_the_messages_hilnav_sends() -> None:
    assert mav.DIALECT == "ardupilotmega" and mav.mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    assert mav.mavlink.MAVLINK_MSG_ID_ODOMETRY == 331 and hasattr(mav.mavlink, "MAVLink_odometry_message")


def test_mavutil_is_loaded_with_mavlink2_selected() -> None:
    mu = mav.mavutil()
    assert os.environ["MAVLINK20"] == "1" and mu.__name__ == "pymavlink.mavutil"
