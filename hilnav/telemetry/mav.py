"""The one place that imports pymavlink, so dialect and protocol version are chosen once.

MAVLink 2 only (ODOMETRY #331 and signing need it): the v20 module of the ``ardupilotmega`` dialect,
a superset of ``common`` that also parses what MAVProxy and ArduPilot send. ``mavutil`` reads the
``MAVLINK20`` environment variable when it is first imported (reference/mavlink.md §4), hence the
loader function.
"""

from __future__ import annotations

import os
from types import ModuleType

from pymavlink.dialects.v20 import ardupilotmega as mavlink

DIALECT = "ardupilotmega"

__all__ = ["DIALECT", "mavlink", "mavutil"]


def mavutil() -> ModuleType:
    """pymavlink.mavutil, imported with MAVLink 2 selected."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as mu

    return mu
