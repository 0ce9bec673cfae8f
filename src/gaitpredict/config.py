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
    """Rebuild a (nested) config dataclass from ``to_dict`` output; unknown keys are errors, and
    every field is validated."""
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__}: expected a mapping of fields, found {data!r}")
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown field(s) {', '.join(sorted(unknown))}")
    return cls(**{k: _build(hints[k], v) for k, v in data.items()})
