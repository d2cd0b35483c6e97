"""The project's import graph, read from the source by parsing every import (no module is imported).

One walker for every import-rule test (tests/test_architecture.py, tests/sim, tests/drivers, tests/calib):

* :func:`modules` — every module of ``hilnav``, ``drivers`` and ``sim`` by dotted name;
* :func:`imports` — the dotted names a module imports (relative imports resolved), anywhere in the file;
* :func:`function_imports` — the imports made inside a function body (hidden from the module's top);
* :func:`graph` — module -> the project's modules it imports (``from pkg import mod`` lands on ``pkg.mod``);
* :func:`cycles` — the strongly connected components of more than one module (Tarjan).
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hilnav", "drivers", "sim")
STDLIB = set(sys.stdlib_module_names)


def modules(packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under the given top-level packages."""
    out = {}
    for pkg in packages:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _target(node: ast.Import | ast.ImportFrom, pkg: str) -> list[str]:
    """The dotted names one import statement names (``from x import a, b`` gives ``x`` and ``x.a``, ``x.b``:
    the caller keeps those that are modules)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level:
        base = pkg.split(".")
        base = base[: len(base) - node.level + 1]
        mod = ".".join([*base, node.module] if node.module else base)
    else:
        mod = node.module or ""
    return [mod, *(f"{mod}.{a.name}" for a in node.names)]


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imports(name: str, path: Path) -> set[str]:
    """Every module name the file imports, at its top or inside a function (``from x import a`` gives ``x``)."""
    pkg = _package_of(name, path)
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            found.add(_target(node, pkg)[0])
        elif isinstance(node, ast.Import):
            found.update(_target(node, pkg))
    return found


def top(mod: str) -> str:
    return mod.split(".")[0]


def is_in(mod: str, prefix: str) -> bool:
    """``mod`` is ``prefix`` or inside it."""
    return mod == prefix or mod.startswith(prefix + ".")


@dataclass(frozen=True)
class HiddenImport:
    """An import statement inside a function body."""

    path: Path
    line: int
    function: str
    module: str

    def __str__(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line} in {self.function}(): imports {self.module}"


def function_imports(name: str, path: Path) -> list[HiddenImport]:
    """The imports made inside a function (or method) of the module, in line order."""
    pkg = _package_of(name, path)
    out: dict[int, HiddenImport] = {}
    for fn in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import | ast.ImportFrom) and node.lineno not in out:
                    for mod in (_target(node, pkg)[:1] if isinstance(node, ast.ImportFrom) else _target(node, pkg)):
                        out[node.lineno] = HiddenImport(path, node.lineno, fn.name, mod)
    return [out[k] for k in sorted(out)]


def graph(mods: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """Module -> the project's modules it imports (anywhere in the file). ``from hilnav.study import exact``
    is an arrow to ``hilnav.study.exact``; ``from hilnav.nav import Estimator`` one to ``hilnav.nav``."""
    mods = modules() if mods is None else mods
    out: dict[str, set[str]] = {}
    for name, path in mods.items():
        pkg = _package_of(name, path)
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            names = _target(node, pkg)
            if isinstance(node, ast.ImportFrom):
                subs = [m for m in names[1:] if m in mods]
                edges.update(subs if subs and len(subs) == len(names) - 1 else [names[0], *subs])
            else:
                edges.update(names)
        out[name] = {m for m in edges if m in mods and m != name}
    return out


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan's algorithm), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return sorted(found)
