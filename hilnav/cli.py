"""The ``hilnav`` command. With no subcommand it runs the service; the subcommands are tools.

Each subcommand lives in its own module under ``hilnav.cmd`` with ``HELP``, ``add_arguments(parser)``
and ``run(args) -> int``; they are imported only when chosen, so ``hilnav --help`` stays fast and a
tool's optional dependency (matplotlib, pyulog, allantools) is needed only by that tool.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
from collections.abc import Sequence
from typing import Any

from hilnav import __version__
from hilnav.configload import EX_CONFIG, ConfigError

# name -> module under hilnav.cmd; "run" is the service and also what no subcommand means.
SUBCOMMANDS: dict[str, str] = {
    "run": "run",
    "gains": "gains",
    "bench": "bench",
    "montecarlo": "montecarlo",
    "replay": "replay",
    "probe": "probe",
    "monitor": "monitor",
    "calibrate": "calibrate",
    "soak": "soak",
    "docs": "docs",
    "keygen": "keygen",
    "evaluate": "evaluate",
    "fit": "fit",
}


def add_json_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--json PATH`` as every subcommand takes it: write ``what`` as JSON to PATH, ``-`` for stdout
    (the human-readable text then goes to stderr, so that stdout is pure JSON)."""
    parser.add_argument("--json", metavar="PATH", help=f"write {what} as JSON to PATH ('-' = stdout)")


#: where ``--json -`` writes: the process's stdout as it was before :func:`main` moved the text to stderr
_json_stdout: Any = None


def write_json_output(doc: Any, path: str) -> None:
    """The ``--json PATH`` document: indented, one trailing newline; ``-`` is stdout (the real one: under
    ``--json -`` :func:`main` sends every other line a subcommand prints to stderr)."""
    import json

    write_text_output(json.dumps(doc, indent=2) + "\n", path)


def json_stdout() -> Any:
    """The stream of ``--json -`` (stdout as it was before :func:`main` moved the text to stderr)."""
    return _json_stdout if _json_stdout is not None else sys.stdout


def write_text_output(text: str, path: str) -> None:
    """Text that ``--json PATH`` asked for (already serialised): to PATH, or ``-`` for stdout."""
    if path == "-":
        out = json_stdout()
        out.write(text)
        out.flush()
    else:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)


def _module(name: str) -> Any:
    return importlib.import_module(f"hilnav.cmd.{SUBCOMMANDS[name]}")


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hilnav",
        description="Adaptive INS/GPS/baro vertical-channel navigation service (MAVLink 2 out). "
        "Without a subcommand it runs the service (see 'hilnav run --help').",
    )
    parser.add_argument("--version", action="version", version=f"hilnav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name in SUBCOMMANDS:
        if wanted is not None and name != wanted and wanted in SUBCOMMANDS:
            sub.add_parser(name, help=f"(see hilnav {name} --help)", add_help=False)
            continue
        mod = _module(name)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in args_list if not a.startswith("-")), None)
    if first not in SUBCOMMANDS and not any(a in ("-h", "--help", "--version") for a in args_list[:1]):
        # no subcommand: the service, with its own options (hilnav --sim, hilnav --config ...)
        args_list = ["run", *args_list]
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    if args.command is None:
        parser.print_help()
        return 2
    global _json_stdout
    try:
        if getattr(args, "json", None) == "-":
            # stdout is the JSON document's alone: the subcommand's text goes to stderr
            _json_stdout = sys.stdout
            with contextlib.redirect_stdout(sys.stderr):
                return int(_module(args.command).run(args) or 0)
        return int(_module(args.command).run(args) or 0)
    except ConfigError as exc:
        print(f"hilnav: configuration error: {exc}", file=sys.stderr)
        return EX_CONFIG
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `hilnav gains ... | head`
        return 0
    finally:
        _json_stdout = None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
