"""The navigation service, cut by owner (docs/architecture.md): each module's state belongs to one thread.

* :mod:`.sources` — the seams: a Source of samples, the Inlet it delivers to, the Scheduler that runs it,
  the Platform its devices are on;
* :mod:`.board` — the real board as a Platform (:mod:`.simrig` is the simulated one);
* :mod:`.builder` — the parts built on a platform, attached, finished and closed in one order;
* :mod:`.devices` — drivers from the config, ChipSupervisor / BusSupervisor, the serial GPS source;
* :mod:`.i2c_worker` — the I2C source, owned by its worker thread;
* :mod:`.fusion` — the estimator, publish gate, output grid and sinks, owned by the event loop;
* :mod:`.recovery` — what replaces a failed estimator, and when (the replay, the back-off);
* :mod:`.publish_gate` — the withhold rule as a pure state machine;
* :mod:`.health` — sensor timeouts from the devices config, the health report, the watchdog rule;
* :mod:`.sinks` — the recorder sink, which writes from its own thread;
* :mod:`.params` — the estimator's tunables as MAVLink parameters;
* :mod:`.link_pump` — the MAVLink component's ticks and its links' input, on the event loop;
* :mod:`.report` — the counters by source, the status and summary lines, READY=1;
* :mod:`.runtime` — asyncio + threads, or one thread on a virtual clock; barriers; process state restored;
* :mod:`.simrig` — everything ``--sim`` adds (the only module here that imports ``sim``).

:mod:`hilnav.daemon` composes them (the composition root only).
"""
