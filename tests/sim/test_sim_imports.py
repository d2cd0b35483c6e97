"""sim/ is an independent reading of the datasheets: it must not import drivers/, hilnav (but for the shared
physics constants of hilnav.atmosphere), smbus2 or pyserial (ARCHITECTURE.md, dependency direction)."""

from __future__ import annotations

from tests.importgraph import imports, is_in, modules, top

FORBIDDEN = ("drivers", "hilnav", "smbus2", "serial")
ALLOWED = ("hilnav.atmosphere",)


def test_sim_imports_only_numpy_stdlib_and_itself() -> None:
    mods = modules(("sim",))
    assert len(mods) >= 8
    bad = {f"{name}: {m}" for name, path in mods.items() for m in imports(name, path)
           if top(m) in FORBIDDEN and not any(is_in(m, a) for a in ALLOWED)}
    assert not bad, f"sim/ must not import these: {sorted(bad)}"
