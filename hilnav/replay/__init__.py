"""Recording and replay: hilnav's own recording format and writer (``record``), importers of
ArduPilot DataFlash (``dataflash``) and PX4 ULog (``ulog``) logs recognised by content (``detect``),
the replay engine with GPS outage injection and error statistics (``run``), its outputs
(``output``) and speed figures (``bench``). Imports nothing at package level, so the service can
use ``hilnav.replay.record`` without loading the importers.
"""
