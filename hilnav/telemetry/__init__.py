"""The MAVLink 2 side of hilnav: what the navigation service tells a ground station or an autopilot.

Modules (imported on their own, so ``config`` can be loaded without opening anything):

- ``config``: :class:`~hilnav.telemetry.config.MavlinkConfig`, the ``[mavlink]`` table;
- ``health``: :class:`~hilnav.telemetry.health.Health` / ``SensorHealth``, filled by the daemon;
- ``encode``: pure NavSolution / sample / health -> message objects (units and signs of the definitions);
- ``params``: :class:`~hilnav.telemetry.params.Param` (with a hard range), the parameter protocol, and
  ``NAV_PARAMS`` / ``nav_params``, the estimator's tunables;
- ``signing``: MAVLink 2 signing, one :class:`~hilnav.telemetry.signing.SigningState` for all links;
- ``state``: the signing timestamp and ODOMETRY's reset counter kept across restarts;
- ``links``: non-blocking UDP and serial links that reopen with back-off; udpin peers admitted, bounded reads;
- ``streams``: the stream table, rates, the output grid, the autopilot profiles' streams;
- ``receive``: parameters, commands and the rest of what is received, replies rate-limited;
- ``component``: :class:`~hilnav.telemetry.component.MavlinkComponent`, which the service ticks;
- ``hil``: HIL_SENSOR / HIL_GPS in (a source of samples) and out;
- ``mav``: the single pymavlink import (dialect, MAVLink 2).
"""
