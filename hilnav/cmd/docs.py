"""``hilnav docs``: regenerate the docs' tables (and figures) from the golden outputs.

Run it from the repository root. ``--refresh`` first re-runs every golden command (tests/golden/*.json);
``--check`` only says whether the committed docs match the golden outputs (exit 1 if not);
``--figures`` also redraws the PNGs under docs/figures (needs matplotlib and the shared data).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "regenerate the docs' tables and figures from the golden outputs (tests/golden)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", default=".", metavar="DIR", help="repository root (default: the current folder)")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="the shared flight data (default: ../shared/data beside the root)")
    p.add_argument("--refresh", action="store_true", help="re-run the golden commands first")
    p.add_argument("--only", action="append", default=[], metavar="NAME", help="with --refresh: only this golden")
    p.add_argument("--check", action="store_true", help="fail if a committed doc differs from the golden outputs")
    p.add_argument("--figures", action="store_true", help="also redraw the figures (needs matplotlib)")


def run(args: argparse.Namespace) -> int:
    from hilnav.docgen import GOLDEN_DIR, run_golden, stale_docs, write_docs
    from hilnav.doctables import GOLDENS, TABLES

    root = Path(args.root).resolve()
    if not (root / GOLDEN_DIR).is_dir():
        print(f"hilnav docs: --root {root}: no {GOLDEN_DIR} there; run it from the repository root", file=sys.stderr)
        return 2
    data = Path(args.data) if args.data else root.parent / "shared" / "data"
    if args.check:
        stale = stale_docs(root, TABLES)
        for name in stale:
            print(f"hilnav docs: {name} differs from the golden outputs; run `hilnav docs`", file=sys.stderr)
        return 1 if stale else 0
    if args.refresh:
        unknown = set(args.only) - {g.name for g in GOLDENS}
        if unknown:
            print(f"hilnav docs: --only {', '.join(sorted(unknown))}: no such golden "
                  f"(known: {', '.join(g.name for g in GOLDENS)})", file=sys.stderr)
            return 2
        for g in GOLDENS:
            if args.only and g.name not in args.only:
                continue
            if not g.available(data):
                print(f"hilnav docs: {g.name}: skipped, {data} lacks {', '.join(g.needs)}", file=sys.stderr)
                continue
            print(f"hilnav docs: running {g.name} ...", file=sys.stderr, flush=True)
            out = run_golden(g, data)
            g.path(root).write_text(json.dumps(out, indent=1) + "\n")
    if args.figures:
        from hilnav.docfigures import draw_all

        for path in draw_all(root, data):
            print(f"hilnav docs: drew {path}", file=sys.stderr)
    for name in write_docs(root, TABLES):
        print(f"hilnav docs: rewrote {name}")
    return 0
