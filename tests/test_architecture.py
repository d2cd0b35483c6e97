"""The dependency direction and the responsibilities of docs/architecture.md, checked mechanically by parsing
every import and every call.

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
* responsibilities, read from the calls as well as the imports: the daemon is only the composition root
  (it constructs the platform, the runtime and the report, and everything else through the builder); only
  the device layer constructs a device driver; sim is imported by the simulated composition, and of it the
  config and the study use only the error and fault models; parsers, encoders and the estimator's maths do
  no I/O. Each rule is shown failing on a deliberate violation.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.importgraph import (
    STDLIB,
    classes,
    constructed,
    cycles,
    function_imports,
    graph,
    imports,
    io_uses,
    is_in,
    modules,
    top,
)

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


def direction_violations(name: str, found: set[str]) -> list[str]:
    """What one module imports (``found``) against the per-module rules of the module docstring."""
    ours = {m for m in found if top(m) in ("hilnav", "drivers", "sim")}
    third = {top(m) for m in found if top(m) not in STDLIB and top(m) not in ("hilnav", "drivers", "sim")}
    out: set[str] = set()
    if name in BOTTOM:
        out |= {f"{name} imports {m}" for m in ours}
    if is_in(name, "hilnav.nav"):
        out |= {f"hilnav.nav imports {m}" for m in third - {"numpy"}}
        out |= {f"hilnav.nav imports {m}" for m in ours if not (is_in(m, "hilnav.nav") or m in BOTTOM)}
        out |= {f"hilnav.nav imports {m}" for m in found
                if top(m) in {"asyncio", "socket", "threading", "time", "logging", "os"}}
    if top(name) == "drivers":
        out |= {f"drivers imports {m}" for m in ours if not (top(m) == "drivers" or m in BOTTOM)}
    else:
        out |= {f"{name} imports {m}" for m in third & {"smbus2", "serial"}}
    if top(name) == "sim":  # the datasheets read independently: of hilnav only the shared physics
        out |= {f"sim imports {m}" for m in ours if not (top(m) == "sim" or m == "hilnav.atmosphere")}
    if not any(is_in(name, w) for w in WIRING) and top(name) != "drivers" and any(top(m) == "drivers" for m in ours):
        out.add(f"{name} imports a driver")  # only wiring modules may
    if is_in(name, "hilnav.telemetry"):
        out |= {f"hilnav.telemetry imports {m}" for m in ours if is_in(m, "hilnav.nav") or top(m) in ("drivers", "sim")}
    return sorted(out)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_dependency_direction(name):
    assert direction_violations(name, imports(name, MODULES[name])) == []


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


# --- responsibilities ---------------------------------------------------------------------------------
#
# Each rule is a function that lists the violations of one module, applied to the project below and shown
# failing on a deliberate violation (a file written to tmp_path) in test_each_responsibility_rule_can_fail.

CLASSES = classes(MODULES)

#: what the composition root may construct itself: the platform (board or, for --sim, the rig), the
#: runtime, the builder's Parts, the link pump, the report, the systemd notifier. Every device, source,
#: sink, link, estimator and recorder is the builder's (hilnav.service.builder), built on the platform.
ROOT_BUILDS_FROM = ("hilnav.daemon", "hilnav.sdnotify", "hilnav.service.board", "hilnav.service.simrig",
                    "hilnav.service.builder", "hilnav.service.runtime", "hilnav.service.link_pump",
                    "hilnav.service.report")


def root_builds(name: str, path: Path, homes: dict[str, set[str]]) -> list[str]:
    """The classes the composition root constructs that are not its to construct."""
    return sorted(c for c in constructed(name, path, homes) if c.rpartition(".")[0] not in ROOT_BUILDS_FROM)


#: who may construct a device driver (a class of drivers/): the device layer, the subcommands (probe)
DRIVER_BUILDERS = ("drivers", "hilnav.service.devices", "hilnav.cmd")


def driver_builds(name: str, path: Path, homes: dict[str, set[str]]) -> list[str]:
    """The device drivers a module outside the device layer constructs."""
    if any(is_in(name, b) for b in DRIVER_BUILDERS):
        return []
    return sorted(c for c in constructed(name, path, homes) if top(c) == "drivers")


#: who may import which of sim: the simulated composition (the rig, and what runs the whole service on
#: it: soak, bench, the subcommands) anything; the config (its [sim] section) and the study only the
#: sensor error and fault models, which are data and maths, not simulated devices
SIM_USERS: dict[str, tuple[str, ...] | None] = {
    "hilnav.service.simrig": None, "hilnav.soak": None, "hilnav.bench": None, "hilnav.cmd": None,
    "hilnav.config": ("sim.errmodels", "sim.faults"), "hilnav.study": ("sim.errmodels",),
}


def sim_uses(name: str, found: set[str]) -> list[str]:
    """The sim modules a hilnav module imports that it may not."""
    used = {m for m in found if top(m) == "sim"}
    if top(name) != "hilnav" or not used:
        return []
    allowed = next((a for user, a in SIM_USERS.items() if is_in(name, user)), ())
    return [] if allowed is None else sorted(m for m in used if not any(is_in(m, a) for a in allowed))


#: modules that parse, encode or compute: no I/O (a parser is fed bytes, the estimator samples, a model
#: numbers), so each can be tested on data alone and replayed bit for bit
PURE = ("drivers.nmea", "drivers.ubx", "drivers.mtk", "hilnav.telemetry.encode", "hilnav.telemetry.hil",
        "hilnav.nav", "hilnav.calib.allan", "hilnav.calib.biaswalk", "hilnav.calib.barobias",
        "hilnav.calib.identify", "hilnav.calib.fromlog", "hilnav.study.exact", "hilnav.study.draws",
        "hilnav.service.publish_gate", "hilnav.samples", "hilnav.atmosphere", "hilnav.logdata",
        "sim.errmodels", "sim.faults", "sim.world")


def test_the_composition_root_builds_through_the_builder():
    assert root_builds("hilnav.daemon", MODULES["hilnav.daemon"], CLASSES) == []


@pytest.mark.parametrize("name", sorted(MODULES))
def test_only_the_device_layer_constructs_drivers(name):
    assert driver_builds(name, MODULES[name], CLASSES) == []


@pytest.mark.parametrize("name", sorted(MODULES))
def test_sim_is_used_only_by_the_simulated_composition(name):
    assert sim_uses(name, imports(name, MODULES[name])) == []


@pytest.mark.parametrize("name", sorted(m for m in MODULES if any(is_in(m, p) for p in PURE)))
def test_parsers_and_models_do_no_io(name):
    assert io_uses(name, MODULES[name]) == []


def test_every_pure_module_exists():
    assert all(any(is_in(m, p) for m in MODULES) for p in PURE), [p for p in PURE if p not in MODULES]


def test_each_responsibility_rule_can_fail(tmp_path):
    """Every rule above finds a deliberate violation (and passes the same file without it)."""
    homes = {"drivers.mpu6050": {"MPU6050"}, "hilnav.nav.estimator": {"Estimator"},
             "hilnav.service.board": {"Board"}}

    def module(text: str) -> Path:
        path = tmp_path / "mod.py"
        path.write_text(text)
        return path

    bad = module("from drivers.mpu6050 import MPU6050\nimport hilnav.nav.estimator as est\n"
                 "from hilnav.service.board import Board\n"
                 "def build(bus):\n    return MPU6050(bus), est.Estimator(), Board()\n")
    assert root_builds("hilnav.daemon", bad, homes) == ["drivers.mpu6050.MPU6050", "hilnav.nav.estimator.Estimator"]
    assert driver_builds("hilnav.service.fusion", bad, homes) == ["drivers.mpu6050.MPU6050"]
    assert driver_builds("hilnav.service.devices", bad, homes) == []
    assert root_builds("hilnav.daemon", module("from hilnav.service.board import Board\nBoard()\n"), homes) == []

    assert sim_uses("hilnav.study.draws", {"sim.errmodels", "sim.mpu6050"}) == ["sim.mpu6050"]
    assert sim_uses("hilnav.replay.run", {"sim.errmodels"}) == ["sim.errmodels"]
    assert sim_uses("hilnav.service.simrig", {"sim.gps"}) == [] and sim_uses("sim.gps", {"sim.clock"}) == []

    assert io_uses("drivers.nmea", module("import socket\nfrom time import monotonic\n"
                                          "def parse(b):\n    print(b)\n    return open(b)\n")) == [
        "calls open()", "calls print()", "imports socket", "imports time"]
    assert io_uses("drivers.nmea", module("import math\ndef parse(b):\n    return math.sqrt(b)\n")) == []


def test_the_direction_rules_can_fail():
    """The layer test sees an upward arrow, and the per-module rules an import each forbids."""
    assert RANK[unit_of("hilnav.nav.estimator")] < RANK[unit_of("hilnav.service.fusion")]
    assert direction_violations("hilnav.nav.vertical", {"socket", "hilnav.service.fusion"}) == [
        "hilnav.nav imports hilnav.service.fusion", "hilnav.nav imports socket"]
    assert direction_violations("drivers.gps", {"serial", "hilnav.config"}) == ["drivers imports hilnav.config"]
    assert direction_violations("hilnav.replay.run", {"serial"}) == ["hilnav.replay.run imports serial"]
    assert direction_violations("sim.gps", {"hilnav.nav"}) == ["sim imports hilnav.nav"]
    assert direction_violations("hilnav.study.draws", {"drivers.mpu6050"}) == ["hilnav.study.draws imports a driver"]
    assert direction_violations("hilnav.telemetry.hil", {"hilnav.nav"}) == ["hilnav.telemetry imports hilnav.nav"]
    assert direction_violations("hilnav.samples", {"hilnav.nav"}) == ["hilnav.samples imports hilnav.nav"]
    assert direction_violations("hilnav.service.devices", {"drivers.mpu6050", "smbus2"}) == [
        "hilnav.service.devices imports smbus2"]
