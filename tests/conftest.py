"""Suite-wide settings.

- Property-based tests are deterministic (the same examples on every run and on every machine), so a CI
  run cannot pass or fail by the luck of the draw.
- The ArduCopter SITL flight (real time, about 3.5 min, a third of one core) starts in a process of its own
  as soon as collection has selected one of its tests, and flies while the suite runs the others
  (tests/system/ardupilot_flight.py). From then on the test process and what it starts run at a lower
  priority (nice +10): on 2 cores the flight's SITL and hilnav, which must keep real time, go first, and the
  CPU-bound tests take what is left. (The priority only matters while both cores are busy.)
- A test leaves the logging configuration as it found it: a handler that a test installed on the root
  logger (``setup_logging``, as ``hilnav soak`` calls it) would hold that test's captured stderr, closed
  once the test ends, and a later record from any thread would fail on it.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("hilnav", derandomize=True, database=None, print_blob=True)
settings.load_profile("hilnav")

#: the suite's share of the CPU while the background flight runs (0 to leave it alone)
SUITE_NICE = 10


def pytest_collection_finish(session: pytest.Session) -> None:
    from tests.system import ardupilot_flight

    if session.config.option.collectonly or not any(
            item.nodeid.startswith(ardupilot_flight.TEST_FILE) for item in session.items):
        return
    factory = getattr(session.config, "_tmp_path_factory", None)
    workdir = Path(factory.mktemp("sitl-bg") if factory is not None else tempfile.mkdtemp(prefix="hilnav-sitl-"))
    if ardupilot_flight.start_background(workdir) and SUITE_NICE:
        os.nice(SUITE_NICE)


def pytest_sessionfinish(session: pytest.Session) -> None:
    from tests.system import ardupilot_flight

    ardupilot_flight.stop_background()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    # around all three phases of a test: pytest's own capturing handlers come and go inside them
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
