"""hilnav.telemetry.state: the kept signing timestamp and reset counter, written atomically (0600), read back,
and a broken or unwritable file reported without raising."""

from __future__ import annotations

import json
import logging
import os
import stat
from pathlib import Path

import pytest

from hilnav.telemetry.state import STATE_FILE, PersistentState, state_dir_from


def test_save_then_load_round_trips_with_mode_0600(tmp_path: Path) -> None:
    d = tmp_path / "state"
    s = PersistentState(str(d), signing_timestamp=123456789, reset_counter=4)
    assert s.save()
    assert stat.S_IMODE(os.stat(d / STATE_FILE).st_mode) == 0o600 and not (d / (STATE_FILE + ".tmp")).exists()
    back = PersistentState.load(str(d))
    assert (back.signing_timestamp, back.reset_counter) == (123456789, 4)


def test_the_first_start_and_no_directory(tmp_path: Path) -> None:
    s = PersistentState.load(str(tmp_path))
    assert (s.signing_timestamp, s.reset_counter, s.path) == (0, 0, str(tmp_path / STATE_FILE))
    assert PersistentState.load("").path == "" and not PersistentState("").save()


@pytest.mark.parametrize("text", ["{not json", json.dumps({"signing_timestamp": -1}),
                                  json.dumps({"signing_timestamp": 2**48}), json.dumps({"reset_counter": 1.5}),
                                  json.dumps([1, 2])])
def test_a_broken_file_is_reported_and_replaced(tmp_path: Path, text: str, caplog: pytest.LogCaptureFixture) -> None:
    (tmp_path / STATE_FILE).write_text(text)
    with caplog.at_level(logging.WARNING, logger="hilnav.telemetry"):
        s = PersistentState.load(str(tmp_path))
    assert (s.signing_timestamp, s.reset_counter) == (0, 0)
    assert "cannot be used" in caplog.text and "starting afresh" in caplog.text


def test_an_unwritable_directory_is_counted_and_logged_once(tmp_path: Path,
                                                            caplog: pytest.LogCaptureFixture) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")  # a file where the directory should be: makedirs fails as on a read-only mount
    s = PersistentState(str(blocker / "state"), signing_timestamp=5)
    with caplog.at_level(logging.ERROR, logger="hilnav.telemetry"):
        assert not s.save() and not s.save()
    assert s.save_errors == 2 and caplog.text.count("cannot be written") == 1


def test_the_state_directory_is_configured_or_systemds(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/hilnav:/var/lib/other")
    assert state_dir_from("/srv/x") == "/srv/x" and state_dir_from("") == "/var/lib/hilnav"
    monkeypatch.delenv("STATE_DIRECTORY")
    assert state_dir_from("") == ""
