"""Suite-wide settings.

- Property-based tests are deterministic (the same examples on every run and on every machine), so a CI
  run cannot pass or fail by the luck of the draw.
- A test leaves the logging configuration as it found it: a handler that a test installed on the root
  logger (``setup_logging``, as ``hilnav soak`` calls it) would hold that test's captured stderr, closed
  once the test ends, and a later record from any thread would fail on it.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import pytest
from hypothesis import settings

settings.register_profile("hilnav", derandomize=True, database=None, print_blob=True)
settings.load_profile("hilnav")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    # around all three phases of a test: pytest's own capturing handlers come and go inside them
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
