"""Golden outputs and the docs generated from them (``hilnav docs``).

Every figure the README and ``docs/`` show comes from a JSON file under ``tests/golden/``, written by a
real ``hilnav`` command (:data:`GOLDENS` says which). Docs hold generated blocks between two markers::

    <!-- generated: NAME -->
    ...the table, written by TABLES[NAME] from the golden files...
    <!-- end generated -->

``hilnav docs`` rewrites every block from the golden files; ``--check`` fails when a committed block
differs; ``--refresh`` first re-runs the commands and rewrites the golden files (review the diff: a
changed number is a changed behaviour); ``--figures`` redraws the PNGs the docs show. The test suite
re-runs the golden commands marked ``ci`` and compares them with the committed files within
:attr:`Golden.rtol`, so a behaviour change shows in review.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import tempfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hilnav.cli import main

GOLDEN_DIR = Path("tests") / "golden"
DOC_FILES: tuple[str, ...] = ("README.md", "docs")
BLOCK_RE = re.compile(r"(<!-- generated: ([a-z0-9_\-]+) -->\n)(.*?)(<!-- end generated -->)", re.S)
SHARED_DATA = Path("..") / "shared" / "data"


@dataclass(frozen=True)
class Golden:
    """One golden output: ``hilnav ARGV`` writes ``tests/golden/NAME.json``.

    ``argv`` may hold ``{json}`` (the output path) and ``{data}`` (the shared data folder). ``needs`` are
    files under the data folder the command reads (absent: skipped, as the tests skip). ``ci``: the suite
    re-runs it. ``rtol``: relative tolerance of numbers (0 = exact); ``ignore``: keys whose values are
    not compared (timings, absolute paths).
    """

    name: str
    argv: tuple[str, ...]
    needs: tuple[str, ...] = ()
    ci: bool = True
    rtol: float = 1e-9
    atol: float = 1e-12
    ignore: frozenset[str] = field(default_factory=lambda: frozenset({"elapsed_s", "wall_s", "path", "speed"}))

    def path(self, root: Path) -> Path:
        return root / GOLDEN_DIR / f"{self.name}.json"

    def available(self, data: Path) -> bool:
        return all((data / n).exists() for n in self.needs)

    def command(self, json_path: Path, data: Path) -> list[str]:
        return [a.format(json=str(json_path), data=str(data)) for a in self.argv]


def run_golden(g: Golden, data: Path) -> Any:
    """Run the golden's command in this process and return the JSON it wrote (its stdout is dropped)."""
    with tempfile.TemporaryDirectory(prefix="hilnav-golden-") as tmp:
        out = Path(tmp) / f"{g.name}.json"
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink):
            rc = main(g.command(out, data))
        if rc != 0:
            raise RuntimeError(f"golden {g.name}: `hilnav {' '.join(g.command(out, data))}` exited {rc}")
        return json.loads(out.read_text())


def differences(expected: Any, actual: Any, rtol: float, atol: float, ignore: frozenset[str],
                where: str = "$") -> Iterator[str]:
    """Every place where ``actual`` differs from ``expected`` (numbers within rtol/atol are equal)."""
    if isinstance(expected, Mapping) and isinstance(actual, Mapping):
        for k in sorted(set(expected) | set(actual), key=str):
            if k in ignore:
                continue
            if k not in actual:
                yield f"{where}.{k}: missing now"
            elif k not in expected:
                yield f"{where}.{k}: new key (refresh the golden file)"
            else:
                yield from differences(expected[k], actual[k], rtol, atol, ignore, f"{where}.{k}")
        return
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            yield f"{where}: {len(expected)} items golden, {len(actual)} now"
            return
        for i, (e, a) in enumerate(zip(expected, actual)):
            yield from differences(e, a, rtol, atol, ignore, f"{where}[{i}]")
        return
    num = (int, float)
    if isinstance(expected, num) and isinstance(actual, num) and not isinstance(expected, bool):
        e, a = float(expected), float(actual)
        if math.isnan(e) and math.isnan(a):
            return
        if not math.isclose(e, a, rel_tol=rtol, abs_tol=atol):
            yield f"{where}: golden {e!r}, now {a!r}"
        return
    if expected != actual:
        yield f"{where}: golden {expected!r}, now {actual!r}"


def load_goldens(root: Path) -> dict[str, Any]:
    """The committed golden files by name."""
    out: dict[str, Any] = {}
    for p in sorted((root / GOLDEN_DIR).glob("*.json")):
        out[p.stem] = json.loads(p.read_text())
    return out


def doc_paths(root: Path) -> list[Path]:
    paths: list[Path] = []
    for name in DOC_FILES:
        p = root / name
        paths.extend(sorted(p.glob("*.md")) if p.is_dir() else [p])
    return [p for p in paths if p.exists()]


TableFn = Callable[[Mapping[str, Any]], str]


def render(text: str, tables: Mapping[str, TableFn], goldens: Mapping[str, Any], where: str) -> str:
    """``text`` with every generated block rewritten; an unknown block name or a missing golden is an error."""

    def sub(m: re.Match[str]) -> str:
        name = m.group(2)
        if name not in tables:
            raise KeyError(f"{where}: generated block {name!r} has no generator (known: {', '.join(sorted(tables))})")
        try:
            body = tables[name](goldens).rstrip("\n") + "\n"
        except KeyError as exc:
            raise KeyError(f"{where}: block {name!r} needs golden output {exc} (run `hilnav docs --refresh`)") from None
        return m.group(1) + body + m.group(4)

    return BLOCK_RE.sub(sub, text)


def stale_docs(root: Path, tables: Mapping[str, TableFn]) -> list[str]:
    """Names of doc files whose generated blocks differ from what the golden outputs give."""
    goldens = load_goldens(root)
    stale = []
    for p in doc_paths(root):
        text = p.read_text()
        if render(text, tables, goldens, str(p)) != text:
            stale.append(str(p.relative_to(root)))
    return stale


def write_docs(root: Path, tables: Mapping[str, TableFn]) -> list[str]:
    """Rewrite every generated block; the names of the files that changed."""
    goldens = load_goldens(root)
    changed = []
    for p in doc_paths(root):
        text = p.read_text()
        new = render(text, tables, goldens, str(p))
        if new != text:
            p.write_text(new)
            changed.append(str(p.relative_to(root)))
    return changed
