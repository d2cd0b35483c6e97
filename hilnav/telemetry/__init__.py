"""The MAVLink 2 side of hilnav: what the navigation service tells a ground station or an autopilot.

Modules (imported on their own, so ``config`` can be loaded without opening anything):

- ``config``: :class:`~hilnav.telemetry.config.MavlinkConfig`, the ``[mavlink]`` table;
- ``health``: :class:`~hilnav.telemetry.health.Health` / ``SensorHealth``, filled by the daemon;
- ``encode``: pure NavSolution / sample / health -> message objects (units and signs of the definitions);
- ``params``: :class:`~hilnav.telemetry.params.Param` and the parameter protocol;
- ``signing``: MAVLink 2 signing of one link;
- ``links``: non-blocking UDP and serial links that reopen with back-off;
- ``component``: :class:`~hilnav.telemetry.component.MavlinkComponent`, which the daemon ticks;
- ``mav``: the single pymavlink import (dialect, MAVLink 2).
"""
