"""The page's form, generated from the scenario schema: one field per editable key of a scenario.

Each field is its ``--set`` key (``condition.stops.0.min_deg``), its kind (number, integer, switch,
choice, text), its value, its range when the schema's rule gives one (a slider), its choices when
the rule names them, and the one-line comment above the field in the schema's source. The page
sends back ``key=value`` edits, which ``scenarios.files.load`` applies and checks exactly like the
command line's ``--set``; so the form cannot accept a value the file reader would refuse.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import re
import types
import typing

from gaitpredict import coordinates as C

_RANGE = re.compile(r"a value in [\[(](-?[\d.e+-]+), (-?[\d.e+-]+)[\])]")
_AT_LEAST = re.compile(r"(?:at least|more than) (-?[\d.e+-]+)")
#: Keys the form leaves out: text the page does not edit, and the search's free-form space.
_SKIPPED = ("name", "title", "description", "reference", "policy", "subject", "search.coordinates")


@functools.cache
def _comments(cls) -> dict[str, str]:
    """The ``#:`` comment lines above each field in the class's source."""
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    out, pending = {}, []
    for line in lines:
        s = line.strip()
        if s.startswith("#:"):
            pending.append(s[2:].strip())
            continue
        m = re.match(r"(\w+)\s*:", s)
        if m and pending:
            out[m.group(1)] = " ".join(pending)
        pending = []
    return out


def _choices(rules) -> list[str] | None:
    """The names a string rule accepts (from the model's coordinates and segments, or its one_of)."""
    from gaitpredict.sim.condition import SEGMENTS

    if not rules or all(r.ok("\x00 not a name") for r in rules):
        return None
    pool = list(dict.fromkeys([*C.COORDINATES, *SEGMENTS, *re.findall(r"[\w-]+", " ".join(
        r.expected.removeprefix("one of ") for r in rules if r.expected.startswith("one of ")))]))
    ok = [n for n in pool if all(r.ok(n) for r in rules)]
    return ok or None


def _range(rules) -> tuple[float | None, float | None]:
    lo = hi = None
    for r in rules:
        m = _RANGE.search(r.expected)
        if m:
            lo, hi = float(m.group(1)), float(m.group(2))
        m = _AT_LEAST.search(r.expected)
        if r.expected.startswith("0 or"):
            lo = 0.0
        elif m and lo is None:
            lo = float(m.group(1))
    return lo, hi


def fields(scenario) -> list[dict]:
    """The form of a ``Scenario`` (its current values), in the file's order."""
    out: list[dict] = []
    _walk(scenario, "", out)
    return [f for f in out if not any(f["key"] == s or f["key"].startswith(s + ".") for s in _SKIPPED)]


def _walk(obj, prefix: str, out: list[dict]) -> None:
    cls = type(obj)
    hints = typing.get_type_hints(cls)
    rules = getattr(cls, "__rules__", {})
    notes = _comments(cls)
    for f in dataclasses.fields(obj):
        key = f"{prefix}{f.name}"
        value, typ = getattr(obj, f.name), hints[f.name]
        if dataclasses.is_dataclass(value):
            _walk(value, key + ".", out)
            continue
        inner = typing.get_args(typ)
        if typing.get_origin(typ) is tuple and inner and dataclasses.is_dataclass(inner[0]):
            for i, item in enumerate(value):  # the entries there are (a new entry is written in the file)
                _walk(item, f"{key}.{i}.", out)
            continue
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        optional = typing.get_origin(typ) in (typing.Union, types.UnionType) and len(args) == 1
        base = args[0] if optional else typ
        field = {"key": key, "value": value, "optional": optional, "note": notes.get(f.name, "")}
        r = rules.get(f.name, ())
        if base is bool:
            field["kind"] = "switch"
        elif base in (int, float):
            lo, hi = _range(r)
            field |= {"kind": "integer" if base is int else "number", "min": lo, "max": hi}
            if key.endswith("_deg") and (lo is None or hi is None or hi - lo > 180):
                field["min"], field["max"] = _joint_range(obj, lo, hi)
            if value is not None and isinstance(value, float) and not math.isfinite(value):
                field["value"] = None
        elif base is str:
            choices = _choices(r)
            field |= {"kind": "choice", "choices": choices} if choices else {"kind": "text"}
        else:
            field |= {"kind": "text", "value": None if value is None else ", ".join(map(str, value))
                      if isinstance(value, tuple) else str(value)}
        out.append(field)


def _joint_range(item, lo, hi) -> tuple[float | None, float | None]:
    """The model's range of motion of the joint a stop or lock names (deg), for its slider."""
    from gaitpredict.model import skeleton

    name = getattr(item, "coordinate", None)
    if name not in C.ACTUATED:
        return lo, hi
    model = skeleton.load_model()
    mlo, mhi = (math.degrees(v) for v in model.joint(name).range)
    return float(math.floor(mlo)), float(math.ceil(mhi))


def edits(form: dict, scenario) -> list[str]:
    """``key=value`` edits of the fields whose value the page changed (a GaitError for unknown keys)."""
    from gaitpredict.errors import GaitError

    known = {f["key"]: f for f in fields(scenario)}
    out = []
    if not isinstance(form, dict):
        raise GaitError("values: expected a table of keys")
    for key, value in form.items():
        if key not in known:
            raise GaitError(f"{str(key)[:60]}: not an editable key of this scenario")
        text = "none" if value is None else ("true" if value is True else "false" if value is False else str(value))
        if "\n" in text or len(text) > 200:
            raise GaitError(f"{key}: expected one short value")
        old = known[key]["value"]
        if value != old:
            out.append(f"{key}={text}")
    return out
