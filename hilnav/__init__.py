"""hilnav: adaptive vertical-channel INS/GPS/baro navigation service.

Packages: ``hilnav.nav`` (the estimator, pure), ``hilnav.telemetry`` (MAVLink), ``hilnav.replay``
(recordings and flight logs), ``hilnav.study`` (the Monte Carlo study), ``hilnav.cmd`` (the
subcommands); ``drivers`` (hardware), ``sim`` (device simulators). See README.md, Architecture.
"""

__version__ = "0.1.0"
