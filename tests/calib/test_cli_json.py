"""``--json PATH`` means the same in every subcommand ('-' = stdout, pure JSON), and ``hilnav --version``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import hilnav
from hilnav.cli import main


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"hilnav {hilnav.__version__}"


def test_gains_json_to_a_file_and_to_stdout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "g.json"
    assert main(["gains", "--tau", "100", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "C1" in text  # the human-readable text still on stdout
    assert json.loads(out.read_text())["stable"] is True
    assert main(["gains", "--tau", "100", "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["stable"] is True  # stdout is pure JSON


@pytest.mark.parametrize("command", ["gains", "calibrate", "monitor", "evaluate", "replay", "montecarlo", "bench",
                                     "soak"])
def test_every_json_option_takes_a_path(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    from hilnav.cli import build_parser

    parser = build_parser([command])
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]  # type: ignore[union-attr]
    (opt,) = [a for a in sub._actions if "--json" in a.option_strings]
    assert opt.nargs is None and opt.metavar == "PATH"  # takes a value, not a bare flag
