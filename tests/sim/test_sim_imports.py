"""sim/ is an independent reading of the datasheets: it must not import drivers/, hilnav.nav,
smbus2 or pyserial (ARCHITECTURE.md, dependency direction)."""

from __future__ import annotations

import ast
from pathlib import Path

SIM_DIR = Path(__file__).resolve().parents[2] / "sim"
FORBIDDEN = ("drivers", "hilnav", "smbus2", "serial")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_sim_imports_only_numpy_stdlib_and_itself() -> None:
    files = sorted(SIM_DIR.glob("*.py"))
    assert len(files) >= 8
    bad = {
        f"{p.name}: {name}"
        for p in files
        for name in _imports(p)
        if name.split(".")[0] in FORBIDDEN
    }
    assert not bad, f"sim/ must not import these: {sorted(bad)}"
