"""The ``hilnav`` command. With no subcommand it runs the service; the subcommands are tools.

Each subcommand lives in its own module under ``hilnav.cmd`` with ``HELP``, ``add_arguments(parser)``
and ``run(args) -> int``; they are imported only when chosen, so ``hilnav --help`` stays fast and a
tool's optional dependency (matplotlib, pyulog, allantools) is needed only by that tool.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Any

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
    "evaluate": "evaluate",
}


def add_json_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--json PATH`` as every subcommand takes it: write ``what`` as JSON to PATH, ``-`` for stdout
    (the human-readable text then goes to stderr, so that stdout is pure JSON)."""
    parser.add_argument("--json", metavar="PATH", help=f"write {what} as JSON to PATH ('-' = stdout)")


def write_json_output(doc: Any, path: str) -> None:
    """The ``--json PATH`` document: indented, one trailing newline; ``-`` is stdout."""
    import json

    text = json.dumps(doc, indent=2) + "\n"
    if path == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        with open(path, "w") as fh:
            fh.write(text)


def text_stream(json_path: str | None) -> Any:
    """Where a subcommand prints its human-readable text: stderr when ``--json -`` owns stdout."""
    return sys.stderr if json_path == "-" else sys.stdout


def _module(name: str) -> Any:
    return importlib.import_module(f"hilnav.cmd.{SUBCOMMANDS[name]}")


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hilnav",
        description="Adaptive INS/GPS/baro vertical-channel navigation service (MAVLink 2 out). "
        "Without a subcommand it runs the service (see 'hilnav run --help').",
    )
    from hilnav import __version__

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
    try:
        return int(_module(args.command).run(args) or 0)
    except ConfigError as exc:
        print(f"hilnav: configuration error: {exc}", file=sys.stderr)
        return EX_CONFIG
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `hilnav gains ... | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
