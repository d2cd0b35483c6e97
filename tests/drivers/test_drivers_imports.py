"""The dependency direction of ARCHITECTURE.md for drivers/: smbus2, pyserial, numpy, hilnav.samples only."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import drivers

ALLOWED_THIRD_PARTY = {"smbus2", "serial", "numpy"}
ALLOWED_OURS = {"drivers", "hilnav.samples"}


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_drivers_import_only_what_they_may() -> None:
    files = sorted(Path(drivers.__file__).parent.glob("*.py"))
    assert len(files) >= 8
    for f in files:
        for name in _imports(f):
            top = name.split(".")[0]
            if top in sys.stdlib_module_names or top == "__future__":
                continue
            ok = top in ALLOWED_THIRD_PARTY or any(name == a or name.startswith(a + ".") for a in ALLOWED_OURS)
            assert ok, f"{f.name} imports {name}"
