"""The project's import graph, read from the source by parsing every import (no module is imported).

One walker for every import-rule test (tests/test_architecture.py, tests/sim, tests/drivers, tests/calib):

* :func:`modules` — every module of ``hilnav``, ``drivers`` and ``sim`` by dotted name;
* :func:`imports` — the dotted names a module imports (relative imports resolved), anywhere in the file;
* :func:`function_imports` — the imports made inside a function body (hidden from the module's top);
* :func:`graph` — module -> the project's modules it imports (``from pkg import mod`` lands on ``pkg.mod``);
* :func:`cycles` — the strongly connected components of more than one module (Tarjan);
* :func:`classes` and :func:`constructed` — which of the project's classes a module instantiates (a call of
  a class's name, resolved through the module's own imports);
* :func:`io_uses` — the I/O a module reaches for (modules of the OS, devices, the network, a clock; calls of
  ``open``, ``print``, ``input``).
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


def classes(mods: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """Module -> the names of the classes it defines (at any depth)."""
    mods = modules() if mods is None else mods
    return {name: {n.name for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
                   if isinstance(n, ast.ClassDef)} for name, path in mods.items()}


def _bindings(name: str, path: Path, tree: ast.Module) -> dict[str, str]:
    """Names the file binds by import -> the dotted name each stands for (``from x import A`` binds ``A`` to
    ``x.A``, ``import x.y as z`` binds ``z`` to ``x.y``, ``import x.y`` binds ``x`` to ``x``)."""
    pkg = _package_of(name, path)
    out: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = _target(node, pkg)[0]
            out.update({a.asname or a.name: f"{base}.{a.name}" for a in node.names})
        elif isinstance(node, ast.Import):
            out.update({a.asname or a.name.split(".")[0]: a.name if a.asname else a.name.split(".")[0]
                        for a in node.names})
    return out


def constructed(name: str, path: Path, homes: dict[str, set[str]]) -> set[str]:
    """``module.Class`` for each class of ``homes`` (module -> class names, from :func:`classes`) that the
    file calls: ``Class(...)`` with ``Class`` imported from its module or defined in the file, and
    ``mod.Class(...)`` with ``mod`` an imported module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    bound = _bindings(name, path, tree)
    out: set[str] = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name):
            dotted = bound.get(f.id, f"{name}.{f.id}")
        elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in bound:
            dotted = f"{bound[f.value.id]}.{f.attr}"
        else:
            continue
        mod, _, cls = dotted.rpartition(".")
        if cls in homes.get(mod, ()):
            out.add(dotted)
    return out


#: what only I/O code imports: the OS, files, devices, the network, threads, a clock, logging
IO_MODULES = frozenset({"os", "io", "pathlib", "shutil", "tempfile", "mmap", "socket", "select", "selectors",
                        "ssl", "termios", "tty", "fcntl", "serial", "smbus2", "subprocess", "threading",
                        "asyncio", "time", "logging", "signal"})
IO_CALLS = frozenset({"open", "print", "input"})


def io_uses(name: str, path: Path) -> list[str]:
    """The I/O modules the file imports and the I/O builtins it calls, sorted (empty: the file does no I/O)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = {f"imports {m}" for m in imports(name, path) if top(m) in IO_MODULES}
    found |= {f"calls {n.func.id}()" for n in ast.walk(tree)
              if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in IO_CALLS}
    return sorted(found)
