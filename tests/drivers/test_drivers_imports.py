"""The dependency direction of ARCHITECTURE.md for drivers/: smbus2, pyserial, numpy, hilnav.samples and
hilnav.atmosphere only."""

from __future__ import annotations

from tests.importgraph import STDLIB, imports, is_in, modules, top

ALLOWED_THIRD_PARTY = {"smbus2", "serial", "numpy"}
ALLOWED_OURS = {"drivers", "hilnav.samples", "hilnav.atmosphere"}


def test_drivers_import_only_what_they_may() -> None:
    mods = modules(("drivers",))
    assert len(mods) >= 8
    for name, path in mods.items():
        for m in imports(name, path):
            if top(m) in STDLIB or top(m) == "__future__":
                continue
            ok = top(m) in ALLOWED_THIRD_PARTY or any(is_in(m, a) for a in ALLOWED_OURS)
            assert ok, f"{name} imports {m}"
