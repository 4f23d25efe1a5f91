"""Frozen config dataclasses <-> TOML, shared by every stage.

Each stage owns a frozen dataclass whose field defaults are the single source of truth
(e.g. ``observe.SegmentConfig``). Nested dataclasses become TOML tables. A TOML file
overrides any subset of fields; unknown keys and wrong types raise :class:`ConfigError`
naming the file and the dotted key. Every run writes the resolved config beside its output.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import tomli_w

from pfmocap.errors import ConfigError

T = TypeVar("T")


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as exc:  # try the next alternative
                errors.append(str(exc))
        raise ConfigError(f"{where}: {value!r} matches none of {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {list(args)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return from_dict(tp, value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} entries, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def _check_keys(cls, data: dict, names: set, where: str) -> None:
    """Unknown keys are an error; a key the class lists in ``RENAMED`` (old name -> what
    replaced it) says what to write instead."""
    unknown = sorted(set(data) - names)
    if not unknown:
        return
    renamed = getattr(cls, "RENAMED", {})
    moved = [f"{k!r} was replaced: {renamed[k]}" for k in unknown if k in renamed]
    if moved:
        raise ConfigError(f"{where}: " + "; ".join(moved))
    raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(names)}")


def from_dict(cls: type[T], data: dict, where: str = "config") -> T:
    """Build ``cls`` from a (possibly partial) dict; missing fields keep their defaults."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    _check_keys(cls, data, names, where)
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def override(obj: T, data: dict, where: str = "config") -> T:
    """Return a copy of the dataclass ``obj`` with the (nested) fields in ``data`` replaced."""
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj) if f.init}
    _check_keys(type(obj), data, names, where)
    changes = {}
    for k, v in data.items():
        cur = getattr(obj, k)
        if dataclasses.is_dataclass(cur) and isinstance(v, dict):
            changes[k] = override(cur, v, f"{where}.{k}")
        else:
            changes[k] = _coerce(v, hints[k], f"{where}.{k}")
    try:
        return dataclasses.replace(obj, **changes)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def to_dict(obj: Any) -> dict:
    """Plain-dict view of a config dataclass (tuples become lists, None values dropped)."""

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)
                    if getattr(v, f.name) is not None}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v

    return conv(obj)


def load_toml(path: str | Path) -> dict:
    """Read a TOML file, turning parse errors into :class:`ConfigError` with the file name."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: file not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
                          "save it as UTF-8") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a folder, expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None


def load_config(cls_or_obj: Any, path: str | Path | None) -> Any:
    """Defaults of ``cls_or_obj`` overridden by the TOML file at ``path`` (if given)."""
    base = cls_or_obj() if isinstance(cls_or_obj, type) else cls_or_obj
    if path is None:
        return base
    return override(base, load_toml(path), where=str(path))


def write_toml(path: str | Path, data: dict | Any, header: str | None = None) -> None:
    """Write a dict or config dataclass as TOML (with an optional ``#`` comment header)."""
    d = to_dict(data) if dataclasses.is_dataclass(data) else data
    text = tomli_w.dumps(d)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + "\n" + text
    p = Path(path)
    try:
        p.write_text(text)
    except OSError as exc:
        from pfmocap.errors import OutputError

        raise OutputError(f"{p}: cannot write: {exc.strerror or exc}") from None
