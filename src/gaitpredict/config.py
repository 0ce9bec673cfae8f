"""Command-line edits of the frozen dataclass configs: ``--set section.field=value``."""

from __future__ import annotations

import dataclasses
import difflib
import json
import typing

from gaitpredict.errors import ConfigError


def _convert(value: str, typ, path: str):
    origin = typing.get_origin(typ)
    if typ is bool:
        if value.lower() in ("1", "true", "yes", "on"):
            return True
        if value.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{path}: expected true or false, found {value!r}")
    if typ in (int, float, str):
        try:
            return typ(value)
        except ValueError:
            raise ConfigError(f"{path}: expected {typ.__name__}, found {value!r}") from None
    if origin is tuple:
        inner = typing.get_args(typ)[0]
        return tuple(_convert(v.strip(), inner, path) for v in value.split(",") if v.strip())
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value.lower() in ("none", "null"):
            return None
        return _convert(value, args[0], path)
    raise ConfigError(f"{path}: cannot set a field of type {typ}")


def override(cfg, assignments: list[str]):
    """A copy of ``cfg`` with each ``dotted.field=value`` applied; unknown fields are errors."""
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected field=value")
        key, value = item.split("=", 1)
        cfg = _set(cfg, key.strip().split("."), value.strip(), key.strip())
    return cfg


def _set(obj, parts: list[str], value: str, path: str):
    fields = {f.name: f for f in dataclasses.fields(obj)}
    name = parts[0]
    if name not in fields:
        close = difflib.get_close_matches(name, fields, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"--set {path}: {type(obj).__name__} has no field {name!r}{hint}; "
                          f"fields: {', '.join(fields)}")
    hints = typing.get_type_hints(type(obj))
    current = getattr(obj, name)
    if len(parts) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"--set {path}: {name} is not a section")
        return dataclasses.replace(obj, **{name: _set(current, parts[1:], value, path)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(f"--set {path}: {name} is a section; set one of its fields")
    return dataclasses.replace(obj, **{name: _convert(value, hints[name], path)})


def to_dict(cfg) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=list))


def _build(typ, v):
    if dataclasses.is_dataclass(typ) and isinstance(v, dict):
        return from_dict(typ, v)
    if typing.get_origin(typ) is tuple and isinstance(v, list | tuple):
        args = typing.get_args(typ)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], x) for x in v)
        return tuple(_build(a, x) for a, x in zip(args, v))
    return v


def from_dict(cls, data: dict):
    """Rebuild a (nested) config dataclass from ``to_dict`` output; unknown keys are errors."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown field(s) {', '.join(sorted(unknown))}")
    return cls(**{k: _build(hints[k], v) for k, v in data.items()})
