"""The suite's own hygiene (tests/conftest.py): what one test configures does not outlive it.

The two tests run in this order (pytest keeps a module's order): the first installs a root handler on its
captured stderr, as ``hilnav soak`` does through ``setup_logging``; the second finds it gone.
"""

from __future__ import annotations

import logging
import sys

import pytest

from hilnav.service.report import setup_logging


def test_a_test_installs_a_root_handler_on_its_captured_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    setup_logging("warning")
    assert any(getattr(h, "stream", None) is sys.stderr for h in logging.getLogger().handlers)


def test_the_next_test_finds_no_handler_on_a_closed_stream() -> None:
    closed = [h for h in logging.getLogger().handlers if getattr(getattr(h, "stream", None), "closed", False)]
    assert closed == []
