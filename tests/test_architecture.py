"""The dependency direction of ARCHITECTURE.md, checked mechanically by parsing every import.

* ``hilnav.samples`` imports nothing of ours; ``hilnav.nav`` imports only numpy, the standard library,
  ``hilnav.samples`` and itself (no I/O, no clock, no asyncio);
* ``drivers`` is the only code that imports smbus2 or pyserial, and imports only ``hilnav.samples`` of ours;
* ``sim`` imports neither ``drivers`` nor ``hilnav.nav`` (an independent reading of the datasheets);
* only the wiring modules — ``hilnav.daemon``, ``hilnav.cli``, ``hilnav.cmd.*``, ``hilnav.config`` — import
  ``drivers``; the tools (``hilnav.study``, ``hilnav.replay``, ``hilnav.calib``) may use ``hilnav.nav`` and
  ``sim``'s error models but never a device driver; ``hilnav.telemetry`` knows neither nav nor devices.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STDLIB = set(sys.stdlib_module_names)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("hilnav", "drivers", "sim"):
        for p in (ROOT / pkg).rglob("*.py"):
            rel = p.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            found.add(mod)
    return found


MODULES = _modules()
WIRING = ("hilnav.daemon", "hilnav.cli", "hilnav.cmd", "hilnav.config", "hilnav.__main__")


def _top(mod: str) -> str:
    return mod.split(".")[0]


def _is(mod: str, prefix: str) -> bool:
    return mod == prefix or mod.startswith(prefix + ".")


def test_modules_found():
    assert "hilnav.nav.vertical" in MODULES and "drivers.mpu6050" in MODULES and "sim.mpu6050" in MODULES


@pytest.mark.parametrize("name", sorted(MODULES))
def test_dependency_direction(name):
    imports = _imports(name, MODULES[name])
    ours = {m for m in imports if _top(m) in ("hilnav", "drivers", "sim")}
    third = {_top(m) for m in imports if _top(m) not in STDLIB and _top(m) not in ("hilnav", "drivers", "sim")}
    if name == "hilnav.samples":
        assert not ours, ours
    if _is(name, "hilnav.nav"):
        assert third <= {"numpy"}, third
        assert all(_is(m, "hilnav.nav") or m == "hilnav.samples" for m in ours), ours
        assert not {_top(m) for m in imports} & {"asyncio", "socket", "threading", "time", "logging", "os"}
    if _top(name) == "drivers":
        assert all(_top(m) == "drivers" or m == "hilnav.samples" for m in ours), ours
    else:
        assert not third & {"smbus2", "serial"}, f"{name} imports {third & {'smbus2', 'serial'}}"
    if _top(name) == "sim":
        assert not any(_is(m, "drivers") or _is(m, "hilnav.nav") for m in ours), ours
    if not any(_is(name, w) for w in WIRING) and _top(name) != "drivers":
        assert not any(_is(m, "drivers") for m in ours), f"{name} imports a driver: only wiring modules may"
    if _is(name, "hilnav.telemetry"):
        assert not any(_is(m, "hilnav.nav") or _top(m) in ("drivers", "sim") for m in ours), ours
