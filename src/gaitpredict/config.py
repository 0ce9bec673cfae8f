"""The frozen dataclass configs: validation of every field, ``--set section.field=value`` edits,
and their JSON form.

Validation is declared where each config is: ``@checked(field=rule, ...)`` above the dataclass.
Every field is checked against its annotation (a float must be a finite number, an int an
integer, a str a string, ...), and a rule adds the range, sign or choices. It runs whenever a
config is built (its constructor, ``dataclasses.replace``, ``override``, ``from_dict``), so no
config with a bad field exists; the error is one line naming the class, the field, what was
expected and what was found.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import numbers
import re
import types
import typing
from collections.abc import Callable

from gaitpredict.errors import ConfigError

# -- validation ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Rule:
    """A check of a field's value (of each element, for a tuple of numbers; ``whole``: of the
    tuple itself): ``ok(value)`` holds, else ``expected`` is what the error says was expected."""

    expected: str
    ok: Callable[[typing.Any], bool]
    whole: bool = False
    #: Added to the error for a value that fails (e.g. a did-you-mean).
    hint: Callable[[typing.Any], str] | None = None


def at_least(lo: float) -> Rule:
    return Rule(f"at least {lo}", lambda v: v >= lo)


def above(lo: float) -> Rule:
    return Rule(f"more than {lo}", lambda v: v > lo)


def between(lo: float, hi: float, *, low_open: bool = False, high_open: bool = False) -> Rule:
    """lo <= v <= hi, with either end open."""
    text = f"{'(' if low_open else '['}{lo}, {hi}{')' if high_open else ']'}"
    return Rule(f"a value in {text}", lambda v: (v > lo if low_open else v >= lo) and (v < hi if high_open else v <= hi))


def _closest(names) -> Callable[[typing.Any], str]:
    def hint(value) -> str:
        close = difflib.get_close_matches(str(value), [str(n) for n in names], n=1)
        return f" (did you mean {close[0]!r}?)" if close and isinstance(value, str) else ""
    return hint


def one_of(*choices) -> Rule:
    return Rule(f"one of {', '.join(map(str, choices))}", lambda v: v in choices, hint=_closest(choices))


def name_in(names, what: str) -> Rule:
    """One of ``names`` (described as ``what``); the error suggests the closest."""
    return Rule(what, lambda v: v in names, hint=_closest(names))


def zero_or(rule: Rule) -> Rule:
    return Rule(f"0 or {rule.expected}", lambda v: v == 0 or rule.ok(v), rule.whole)


def ordered_pair(rule: Rule | None = None) -> Rule:
    """A (low, high) pair with low <= high (each element also satisfying ``rule``)."""
    inner = f" each {rule.expected}" if rule else ""
    return Rule(f"(low, high) with low <= high{inner}",
                lambda v: len(v) == 2 and v[0] <= v[1] and (rule is None or all(rule.ok(x) for x in v)), whole=True)


NON_EMPTY = Rule("at least one value", lambda v: len(v) > 0, whole=True)
POSITIVE = above(0)
NON_NEGATIVE = at_least(0)
FRACTION = between(0.0, 1.0)


def checked(**rules: Rule | tuple[Rule, ...]):
    """Class decorator (above ``@dataclass``): validate every field on construction, with
    ``rules`` by field name on top of the checks that the annotations imply."""
    def wrap(cls):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(rules) - names
        if unknown:
            raise TypeError(f"{cls.__name__}: rules for unknown fields {sorted(unknown)}")
        cls.__rules__ = {k: (v,) if isinstance(v, Rule) else tuple(v) for k, v in rules.items()}
        if hasattr(cls, "__post_init__"):  # the generated __init__ calls it: validate first
            post = cls.__post_init__

            @functools.wraps(post)
            def __post_init__(self):
                validate(self)
                post(self)

            cls.__post_init__ = __post_init__
        else:
            init = cls.__init__

            @functools.wraps(init)
            def __init__(self, *args, **kwargs):
                init(self, *args, **kwargs)
                validate(self)

            cls.__init__ = __init__
        return cls
    return wrap


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _type_error(typ, value, where: str) -> str | None:
    """Why ``value`` does not fit annotation ``typ`` (None: it fits)."""
    origin = typing.get_origin(typ)
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return f"{where}: expected a number, found {value!r}"
        if not math.isfinite(value):
            return f"{where}: expected a finite number, found {value!r}"
        return None
    if typ is int:
        return None if isinstance(value, numbers.Integral) and not isinstance(value, bool) else \
            f"{where}: expected an integer, found {value!r}"
    if typ is bool:
        return None if isinstance(value, bool) else f"{where}: expected true or false, found {value!r}"
    if typ is str:
        return None if isinstance(value, str) else f"{where}: expected a string, found {value!r}"
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(typ):
            return None
        errors = [_type_error(a, value, where) for a in typing.get_args(typ) if a is not type(None)]
        return None if None in errors else errors[0] + (" (or none)" if type(None) in typing.get_args(typ) else "")
    if origin is tuple:
        args = typing.get_args(typ)
        if not isinstance(value, tuple):
            return f"{where}: expected a tuple, found {value!r}"
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(args) != len(value):
            return f"{where}: expected {len(args)} values, found {value!r}"
        for a, v in zip(args, value):
            err = _type_error(a, v, where)
            if err:
                return err
        return None
    if dataclasses.is_dataclass(typ):
        return None if isinstance(value, typ) else f"{where}: expected a {typ.__name__} section, found {value!r}"
    return None


def validate(cfg) -> None:
    """Raise ConfigError (one line) for the first field of ``cfg`` that breaks its annotation or
    its rules."""
    cls = type(cfg)
    rules = getattr(cls, "__rules__", {})
    for f in dataclasses.fields(cls):
        value = getattr(cfg, f.name)
        where = f"{cls.__name__}.{f.name}"
        err = _type_error(_hints(cls)[f.name], value, where)
        if err:
            raise ConfigError(err)
        if value is None:
            continue
        for rule in rules.get(f.name, ()):
            items = (value,) if rule.whole or not isinstance(value, tuple) else value
            bad = [v for v in items if not rule.ok(v)]
            if bad:
                hint = rule.hint(bad[0]) if rule.hint else ""
                raise ConfigError(f"{where}: expected {rule.expected}, found {value!r}{hint}")


# -- editing and JSON ---------------------------------------------------------------------------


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
        try:
            cfg = _set(cfg, key.strip().split("."), value.strip(), key.strip())
        except ConfigError as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith("--set") else f"--set {item}: {msg}") from None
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
    if len(parts) > 2 and isinstance(current, tuple) and current and dataclasses.is_dataclass(current[0]):
        if not parts[1].isdigit() or int(parts[1]) >= len(current):  # one entry of a list of sections
            raise ConfigError(f"--set {path}: {name} has entries 0..{len(current) - 1}, found {parts[1]!r}")
        items = list(current)
        items[int(parts[1])] = _set(items[int(parts[1])], parts[2:], value, path)
        return dataclasses.replace(obj, **{name: tuple(items)})
    sections = typing.get_args(hints[name])
    if isinstance(current, tuple) and sections and dataclasses.is_dataclass(sections[0]):  # a list of sections
        if not current:
            raise ConfigError(f"--set {path}: {name} has no entries; --set edits entries that exist "
                              "(write a new one in the file)")
        raise ConfigError(f"--set {path}: {name} is a list of sections; set a key of one entry, "
                          f"e.g. {name}.0.<key>")
    if len(parts) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"--set {path}: {name} is not a section")
        return dataclasses.replace(obj, **{name: _set(current, parts[1:], value, path)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(f"--set {path}: {name} is a section; set one of its fields")
    return dataclasses.replace(obj, **{name: _convert(value, hints[name], path)})


def to_dict(cfg) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=list))


def _key(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def from_dict(cls, data, where: str = ""):
    """Build a (nested) config dataclass from plain data (``to_dict`` output, a parsed TOML or JSON
    file), every field validated; ``where`` is the key path of ``data`` in errors. Unknown keys
    (with a did-you-mean) and missing required ones are errors; integers stand for floats, lists
    for tuples. Each error is one line naming the key path, e.g. ``scenario.sim.max_speed: ...``."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a table of keys, found {data!r}")
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            close = difflib.get_close_matches(str(k), fields, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"{_key(where, k)}: unknown key{hint}; keys here: {', '.join(fields)}")
    for name, f in fields.items():
        if name not in data and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{_key(where, name)}: missing (required)")
    values = {k: _value(hints[k], v, _key(where, k)) for k, v in data.items()}
    try:
        return cls(**values)
    except ConfigError as exc:  # "Class.field: ..." from the rules: name the key instead
        msg = str(exc)
        m = re.match(rf"{cls.__name__}\.(\w+): (.*)", msg)
        if m:
            raise ConfigError(f"{_key(where, m.group(1))}: {m.group(2)}") from None
        root = where or cls.__name__
        raise ConfigError(msg if msg.startswith(root) else f"{root}: {msg}") from None


def _value(typ, v, key: str):
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if v is None:
            return None
        return _value(args[0], v, key) if len(args) == 1 else v
    if dataclasses.is_dataclass(typ):
        return from_dict(typ, v, key)
    if origin is tuple:
        args = typing.get_args(typ)
        if not isinstance(v, list | tuple):
            raise ConfigError(f"{key}: expected an array, found {v!r}")
        inner = [args[0]] * len(v) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(inner) != len(v):
            raise ConfigError(f"{key}: expected {len(inner)} values, found {v!r}")
        return tuple(_value(a, x, f"{key}[{i}]") for i, (a, x) in enumerate(zip(inner, v)))
    if typ is float and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    return v
