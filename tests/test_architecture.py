"""The dependency direction of ARCHITECTURE.md, checked mechanically by parsing every import.

* ``hilnav.samples`` imports nothing of ours; ``hilnav.nav`` imports only numpy, the standard library,
  ``hilnav.samples`` and itself (no I/O, no clock, no asyncio);
* ``drivers`` is the only code that imports smbus2 or pyserial, and imports only ``hilnav.samples`` of ours;
* ``sim`` imports neither ``drivers`` nor ``hilnav.nav`` (an independent reading of the datasheets);
* only the wiring modules — ``hilnav.daemon``, ``hilnav.cli``, ``hilnav.cmd.*``, ``hilnav.config`` — and the
  service's device layer (``hilnav.service.devices``, ``hilnav.service.i2c_worker``) import ``drivers``; the
  tools (``hilnav.study``, ``hilnav.replay``, ``hilnav.calib``) may use ``hilnav.nav`` and ``sim``'s error
  models but never a device driver; ``hilnav.telemetry`` knows neither nav nor devices;
* the service (``hilnav.service``, ``hilnav.daemon``) never imports ``sim``: everything simulated is in
  ``hilnav.service.simrig``, which the composition root imports only for ``--sim``; inside the service
  package each module imports only the modules below it (sources < devices < i2c_worker; publish_gate,
  health, sinks, recovery < fusion < builder < report < daemon), and nothing but the daemon imports the runtime
  or the rig;
* the daemon is only the composition root (at most DAEMON_MAX_LINES lines), and it constructs no
  source, sink or component itself: those are the builder's.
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
WIRING = ("hilnav.daemon", "hilnav.cli", "hilnav.cmd", "hilnav.config", "hilnav.__main__",
          "hilnav.service.devices", "hilnav.service.i2c_worker", "hilnav.service.board", "hilnav.service.builder")
#: who may import whom inside hilnav.service (and the daemon on top): the cut of docs/architecture.md
SERVICE_IMPORTS: dict[str, set[str]] = {
    "hilnav.service": set(),
    "hilnav.service.sources": set(),
    "hilnav.service.publish_gate": set(),
    "hilnav.service.params": set(),
    "hilnav.service.sinks": {"hilnav.service.sources"},
    "hilnav.service.runtime": {"hilnav.service.sources"},
    "hilnav.service.health": set(),
    "hilnav.service.devices": {"hilnav.service.sources"},
    "hilnav.service.i2c_worker": {"hilnav.service.sources", "hilnav.service.devices"},
    "hilnav.service.noiselearn": set(),
    "hilnav.service.handoff": set(),
    "hilnav.service.recovery": {"hilnav.service.sources"},
    "hilnav.service.fusion": {"hilnav.service.health", "hilnav.service.publish_gate", "hilnav.service.sinks",
                              "hilnav.service.sources", "hilnav.service.noiselearn", "hilnav.service.recovery",
                              "hilnav.service.handoff"},
    "hilnav.service.simtruth": {"hilnav.service.sources"},
    "hilnav.service.simrig": {"hilnav.service.devices", "hilnav.service.simtruth"},
    "hilnav.service.hil_source": {"hilnav.service.sources", "hilnav.service.devices"},
    "hilnav.service.board": {"hilnav.service.health"},
    "hilnav.service.link_pump": {"hilnav.service.sources"},
    "hilnav.service.builder": {"hilnav.service.board", "hilnav.service.devices", "hilnav.service.fusion",
                               "hilnav.service.health", "hilnav.service.hil_source", "hilnav.service.i2c_worker",
                               "hilnav.service.noiselearn", "hilnav.service.params", "hilnav.service.sinks",
                               "hilnav.service.sources"},
    "hilnav.service.report": {"hilnav.service.builder", "hilnav.service.fusion", "hilnav.service.health"},
    # the composition root: it picks the platform (the rig only for --sim) and the runtime; what it
    # builds, it builds through the builder
    "hilnav.daemon": {"hilnav.service.board", "hilnav.service.builder", "hilnav.service.devices",
                      "hilnav.service.link_pump", "hilnav.service.params", "hilnav.service.report",
                      "hilnav.service.runtime", "hilnav.service.simrig"},
}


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


def test_every_service_module_is_in_the_import_table():
    found = {m for m in MODULES if _is(m, "hilnav.service")}
    assert found == set(SERVICE_IMPORTS) - {"hilnav.daemon"}, found ^ (set(SERVICE_IMPORTS) - {"hilnav.daemon"})


@pytest.mark.parametrize("name", sorted(SERVICE_IMPORTS))
def test_service_layering(name):
    imports = _imports(name, MODULES[name])
    inside = {m for m in imports if _is(m, "hilnav.service")}
    assert inside <= SERVICE_IMPORTS[name], f"{name} imports {inside - SERVICE_IMPORTS[name]}"
    if name != "hilnav.service.simrig":  # production code: nothing simulated
        assert not any(_top(m) == "sim" for m in imports), f"{name} imports sim"
    if name != "hilnav.service.simrig" and name != "hilnav.daemon":
        assert not {"hilnav.service.simrig", "hilnav.service.runtime"} & inside or name == "hilnav.daemon"
    pure = ("hilnav.service.publish_gate",)
    if name in pure:  # the gate is a pure state machine: no clock, no I/O, no logging
        assert not {_top(m) for m in imports} & {"time", "logging", "asyncio", "threading", "os", "socket"}


#: hilnav/daemon.py keeps the composition root only (issue 15: "~150 lines")
DAEMON_MAX_LINES = 150
#: what the builder constructs; the daemon must not (one place that knows the concrete parts)
BUILT_BY_THE_BUILDER = ("I2cSource", "GpsSource", "MavlinkComponent", "HilInput", "HilOut", "Recorder",
                        "RecorderSink", "Fusion", "HealthMonitor", "Watchdog")


def test_the_daemon_is_only_the_composition_root():
    path = MODULES["hilnav.daemon"]
    n_lines = len(path.read_text().splitlines())
    assert n_lines <= DAEMON_MAX_LINES, n_lines
    tree = ast.parse(path.read_text())
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    called |= {n.func.attr for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)}
    assert not called & set(BUILT_BY_THE_BUILDER), called & set(BUILT_BY_THE_BUILDER)


def _class_lengths() -> list[tuple[str, int]]:
    out = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                out.append((f"{name}.{node.name}", node.end_lineno - node.lineno + 1))  # type: ignore[operator]
    return out


#: the estimator's numerical core may stay longer
LONG_CLASSES_ALLOWED = {"hilnav.nav.estimator.Estimator", "hilnav.nav.vertical.VerticalChannel"}


def test_no_class_over_300_lines():
    long = {n: k for n, k in _class_lengths() if k > 300 and n not in LONG_CLASSES_ALLOWED}
    assert not long, long
