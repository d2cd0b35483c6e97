"""The dependency direction of ARCHITECTURE.md, checked mechanically by parsing every import.

* the whole house has no import cycle, and the packages depend one way, down the layers of ``LAYERS``;
  no module outside ``hilnav.cmd`` imports one of ours inside a function (only optional extras there);
* ``hilnav.samples`` and ``hilnav.atmosphere`` import nothing of ours; ``hilnav.nav`` imports only numpy,
  the standard library, those two and itself (no I/O, no clock, no asyncio);
* ``drivers`` is the only code that imports smbus2 or pyserial, and imports only those two of ours;
* ``sim`` imports of hilnav only ``hilnav.atmosphere`` (an independent reading of the datasheets);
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

import pytest

from tests.importgraph import STDLIB, cycles, function_imports, graph, imports, is_in, modules, top

MODULES = modules()
GRAPH = graph(MODULES)

#: the packages from the ground up: a module imports only from a lower layer or from its own unit (a unit
#: is a package such as ``hilnav.nav``, or a module of the top level such as ``hilnav.samples``)
LAYERS: tuple[tuple[str, ...], ...] = (
    # the data and the physics everyone shares, and the config reader: nothing of ours
    ("hilnav", "hilnav.samples", "hilnav.atmosphere", "hilnav.configload", "hilnav.errstats", "hilnav.sdnotify"),
    # the engine that runs independent units over processes or Dask: nothing of ours either
    ("hilnav.parallel",),
    # the estimator and its gain design, a log's samples, the devices, the simulators, MAVLink, the CLI's helpers
    ("hilnav.nav", "hilnav.logdata", "drivers", "sim", "hilnav.telemetry", "hilnav.cli"),
    # noise identification from recordings and logs; the named [nav] presets
    ("hilnav.calib", "hilnav.presets"),
    # recordings, log importers, replay and the window evaluation
    ("hilnav.replay",),
    # the Monte Carlo study and the paper's protocols (above replay: they hand evaluate a plan); the config
    ("hilnav.study", "hilnav.config"),
    ("hilnav.service",),
    # the composition root; the golden outputs' runner
    ("hilnav.daemon", "hilnav.docgen"),
    # engines that run the whole service (soak, bench) and the tables the docs are generated from
    ("hilnav.soak", "hilnav.bench", "hilnav.parallelbench", "hilnav.doctables"),
    ("hilnav.docfigures",),
    # the subcommands: the only wiring allowed to import anything, lazily
    ("hilnav.cmd", "hilnav.__main__"),
)
#: the modules that import nothing of ours: the samples and the shared physics
BOTTOM = ("hilnav.samples", "hilnav.atmosphere")
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}
#: function-level imports outside hilnav.cmd: only of optional third-party extras (the package works
#: without them and says which extra to install), never of the project's own modules
OPTIONAL_EXTRAS = {"matplotlib", "pyulog", "pymavlink", "filterpy", "allantools", "distributed"}


def unit_of(mod: str) -> str:
    """The unit of a module: ``drivers`` and ``sim`` whole, a package of hilnav, or a top-level module."""
    parts = mod.split(".")
    if parts[0] != "hilnav" or len(parts) == 1:
        return parts[0]
    sub = ".".join(parts[:2])
    return sub if any(is_in(m, sub) and m != sub for m in MODULES) else mod


def test_modules_found():
    assert "hilnav.nav.vertical" in MODULES and "drivers.mpu6050" in MODULES and "sim.mpu6050" in MODULES
    assert len(GRAPH) == len(MODULES) and sum(map(len, GRAPH.values())) > 200


def test_every_unit_has_a_layer():
    units = {unit_of(m) for m in MODULES}
    assert units == set(RANK), f"unplaced: {units - set(RANK)}; gone: {set(RANK) - units}"


def test_no_import_cycle_anywhere():
    """No two modules of the whole house import each other, directly or round a loop (imports inside
    functions and under TYPE_CHECKING count: they only hide a cycle)."""
    assert cycles(GRAPH) == []


def test_packages_depend_one_way():
    """Every import runs down the layers of LAYERS (or stays inside its own unit)."""
    upward = sorted(f"{a} -> {b}" for a, targets in GRAPH.items() for b in targets
                    if unit_of(a) != unit_of(b) and not RANK[unit_of(b)] < RANK[unit_of(a)])
    assert not upward, upward


def test_no_function_level_import_outside_cmd():
    """An import inside a function hides a dependency (and a cycle) from the module's top: outside the
    subcommands only the standard library and the optional extras may be imported there."""
    hidden = [str(h) for name, path in MODULES.items() if not is_in(name, "hilnav.cmd")
              for h in function_imports(name, path)
              if top(h.module) not in STDLIB and top(h.module) not in OPTIONAL_EXTRAS]
    assert not hidden, "\n".join(hidden)


def test_the_cycle_test_sees_a_cycle():
    """The walker and Tarjan's algorithm find a loop when there is one (the tests above cannot pass blind)."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


WIRING = ("hilnav.daemon", "hilnav.cli", "hilnav.cmd", "hilnav.config", "hilnav.__main__",
          "hilnav.service.devices", "hilnav.service.i2c_worker", "hilnav.service.board", "hilnav.service.builder")
#: who may import whom inside hilnav.service (and the daemon on top): the cut of docs/architecture.md
SERVICE_IMPORTS: dict[str, set[str]] = {
    "hilnav.service": set(),
    "hilnav.service.sources": set(),
    "hilnav.service.protocols": {"hilnav.service.sources"},
    "hilnav.service.publish_gate": set(),
    "hilnav.service.params": {"hilnav.service.fusion"},
    "hilnav.service.sinks": {"hilnav.service.sources"},
    "hilnav.service.runtime": {"hilnav.service.sources", "hilnav.service.protocols"},
    "hilnav.service.health": set(),
    "hilnav.service.devices": {"hilnav.service.sources"},
    "hilnav.service.i2c_worker": {"hilnav.service.sources", "hilnav.service.devices", "hilnav.service.protocols"},
    "hilnav.service.noiselearn": set(),
    "hilnav.service.handoff": set(),
    "hilnav.service.recovery": {"hilnav.service.sources"},
    "hilnav.service.fusion": {"hilnav.service.health", "hilnav.service.publish_gate", "hilnav.service.protocols",
                              "hilnav.service.sources", "hilnav.service.noiselearn", "hilnav.service.recovery",
                              "hilnav.service.handoff"},
    "hilnav.service.simtruth": {"hilnav.service.sources"},
    "hilnav.service.simrig": {"hilnav.service.devices", "hilnav.service.simtruth", "hilnav.service.protocols",
                              "hilnav.service.sources"},
    "hilnav.service.hil_source": {"hilnav.service.sources", "hilnav.service.devices", "hilnav.service.protocols"},
    "hilnav.service.board": {"hilnav.service.health", "hilnav.service.protocols"},
    "hilnav.service.link_pump": {"hilnav.service.sources", "hilnav.service.protocols", "hilnav.service.sinks"},
    "hilnav.service.builder": {"hilnav.service.protocols", "hilnav.service.devices", "hilnav.service.fusion",
                               "hilnav.service.health", "hilnav.service.hil_source", "hilnav.service.i2c_worker",
                               "hilnav.service.noiselearn", "hilnav.service.params", "hilnav.service.sinks",
                               "hilnav.service.sources"},
    "hilnav.service.report": {"hilnav.service.builder", "hilnav.service.fusion", "hilnav.service.health",
                              "hilnav.service.protocols"},
    # the composition root: it picks the platform (the rig only for --sim) and the runtime; what it
    # builds, it builds through the builder
    "hilnav.daemon": {"hilnav.service.board", "hilnav.service.builder", "hilnav.service.devices",
                      "hilnav.service.protocols",
                      "hilnav.service.link_pump", "hilnav.service.params", "hilnav.service.report",
                      "hilnav.service.runtime", "hilnav.service.simrig"},
}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_dependency_direction(name):
    found = imports(name, MODULES[name])
    ours = {m for m in found if top(m) in ("hilnav", "drivers", "sim")}
    third = {top(m) for m in found if top(m) not in STDLIB and top(m) not in ("hilnav", "drivers", "sim")}
    if name in BOTTOM:
        assert not ours, ours
    if is_in(name, "hilnav.nav"):
        assert third <= {"numpy"}, third
        assert all(is_in(m, "hilnav.nav") or m in BOTTOM for m in ours), ours
        assert not {top(m) for m in found} & {"asyncio", "socket", "threading", "time", "logging", "os"}
    if top(name) == "drivers":
        assert all(top(m) == "drivers" or m in BOTTOM for m in ours), ours
    else:
        assert not third & {"smbus2", "serial"}, f"{name} imports {third & {'smbus2', 'serial'}}"
    if top(name) == "sim":  # the datasheets read independently: of hilnav only the shared physics
        assert all(top(m) == "sim" or m == "hilnav.atmosphere" for m in ours), ours
    if not any(is_in(name, w) for w in WIRING) and top(name) != "drivers":
        assert not any(is_in(m, "drivers") for m in ours), f"{name} imports a driver: only wiring modules may"
    if is_in(name, "hilnav.telemetry"):
        assert not any(is_in(m, "hilnav.nav") or top(m) in ("drivers", "sim") for m in ours), ours


def test_every_service_module_is_in_the_import_table():
    found = {m for m in MODULES if is_in(m, "hilnav.service")}
    assert found == set(SERVICE_IMPORTS) - {"hilnav.daemon"}, found ^ (set(SERVICE_IMPORTS) - {"hilnav.daemon"})


@pytest.mark.parametrize("name", sorted(SERVICE_IMPORTS))
def test_service_layering(name):
    found = imports(name, MODULES[name])
    inside = {m for m in found if is_in(m, "hilnav.service")}
    assert inside <= SERVICE_IMPORTS[name], f"{name} imports {inside - SERVICE_IMPORTS[name]}"
    if name != "hilnav.service.simrig":  # production code: nothing simulated
        assert not any(top(m) == "sim" for m in found), f"{name} imports sim"
    if name != "hilnav.service.simrig" and name != "hilnav.daemon":
        assert not {"hilnav.service.simrig", "hilnav.service.runtime"} & inside
    pure = ("hilnav.service.publish_gate",)
    if name in pure:  # the gate is a pure state machine: no clock, no I/O, no logging
        assert not {top(m) for m in found} & {"time", "logging", "asyncio", "threading", "os", "socket"}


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
