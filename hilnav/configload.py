"""TOML -> frozen dataclasses, validated. One loader for every section of every config file.

Each package declares its settings as a frozen dataclass with defaults (the defaults are the
documentation of the key); this module turns a TOML table into such a dataclass and refuses an
unknown key, a wrong type or a bad value with a message that names the key, the file and what was
expected. It imports nothing of hilnav's own, so any package may use it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

#: exit status for a configuration error (sysexits.h EX_CONFIG), which systemd reports as such
EX_CONFIG = 78


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names key, file and expectation."""

    def __init__(self, key: str, source: str, problem: str) -> None:
        self.key = key
        self.source = source
        self.problem = problem
        # "-": the file as a whole (absent, not TOML), no key to name
        super().__init__(f"{source}: {problem}" if key == "-" else f"{source}: key '{key}': {problem}")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing file or a syntax error becomes a ConfigError naming the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("-", str(p), "file not found; pass --config PATH or create it") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("-", str(p), f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError("-", str(p), f"not UTF-8 text (byte {exc.start}: {exc.reason}); TOML files are UTF-8: "
                          "save it as UTF-8 (iconv -t UTF-8)") from None
    except OSError as exc:  # a directory, no permission, an I/O error
        raise ConfigError("-", str(p), f"cannot be read ({exc.strerror or exc})") from None


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (list, tuple):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        inner = _type_name(args[0]) if args else "value"
        return f"a list of {inner}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "nothing"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _convert(tp: Any, value: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin is typing.Literal:
        if value in typing.get_args(tp):
            return value
        raise ConfigError(key, source, f"expected {_type_name(tp)}, got {value!r}")
    if origin in (typing.Union, types.UnionType):
        errors = []
        for alt in typing.get_args(tp):
            if alt is type(None):
                continue
            try:
                return _convert(alt, value, key, source)
            except ConfigError as exc:
                errors.append(exc)
        raise ConfigError(key, source, f"expected {_type_name(tp)}, got {value!r}")
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(key, source, f"expected {_type_name(tp)}, got {value!r}")
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        if origin is tuple and len(args) > 1 and Ellipsis not in typing.get_args(tp):
            if len(value) != len(args):
                raise ConfigError(key, source, f"expected a list of {len(args)} items, got {value!r}")
            return tuple(_convert(a, v, f"{key}[{i}]", source) for i, (a, v) in enumerate(zip(args, value)))
        inner = args[0] if args else Any
        items = [_convert(inner, v, f"{key}[{i}]", source) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(key, source, f"expected a table, got {value!r}")
        return from_mapping(tp, value, source, prefix=key)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise ConfigError(key, source, f"expected a finite number, got {value!r}")
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:  # pragma: no cover - a declaration error in our own code
        raise TypeError(f"configload cannot convert to {tp!r} (key {key})")
    raise ConfigError(key, source, f"expected {_type_name(tp)}, got {value!r}")


def from_mapping(cls: type[T], data: Mapping[str, Any], source: str = "<config>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; every key of ``data`` must be a field of ``cls``.

    After construction the dataclass's own ``__post_init__`` may raise ``ValueError`` for a value
    of the right type but out of range; that becomes a ConfigError naming the table.
    """
    if not dataclasses.is_dataclass(cls):  # pragma: no cover - our own declaration error
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            close = difflib.get_close_matches(key, fields, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise ConfigError(full, source, f"unknown key; {hint}known keys here: {', '.join(sorted(fields))}")
        kwargs[key] = _convert(hints[key], value, full, source)
    try:
        return cls(**kwargs)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(prefix or "(top level)", source, str(exc)) from None


def to_mapping(obj: Any) -> Any:
    """The inverse of :func:`from_mapping`: a dataclass as plain TOML-able values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, list | tuple):
        return [to_mapping(v) for v in obj]
    return obj


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write a nested mapping of scalars, lists and tables as TOML (enough for our own configs)."""

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list | tuple):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} as TOML")

    lines: list[str] = []

    def table(prefix: str, m: Mapping[str, Any]) -> None:
        plain = {k: v for k, v in m.items() if not isinstance(v, Mapping)}
        subs = {k: v for k, v in m.items() if isinstance(v, Mapping)}
        if prefix and plain:
            lines.append(f"[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{k} = {scalar(v)}")
        if plain:
            lines.append("")
        for k, v in subs.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", data)
    return "\n".join(lines).rstrip() + "\n"
