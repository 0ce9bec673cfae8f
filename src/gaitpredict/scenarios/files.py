"""Scenario files: TOML in, a validated ``Scenario`` out, and back.

The reader builds the ``Scenario`` dataclasses with ``config.from_dict``, the builder of every
config: every table and key must be a field (an unknown key is an error with a did-you-mean),
every value is converted by its annotation and validated by the dataclass's rules. Every error is
one line naming the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import typing
from pathlib import Path

from gaitpredict import config as config_util
from gaitpredict.errors import ConfigError, GaitError
from gaitpredict.scenarios.schema import Scenario, compile_scenario

BUILTIN_DIR = Path(__file__).with_name("builtin")
#: The scenario a prediction runs when none is named.
DEFAULT = "knee_brace"


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def source_of(spec: str) -> tuple[Path, str]:
    """The file a scenario spec names (a built-in name or a .toml path) and its text."""
    if not spec.strip():
        raise GaitError("scenario '': expected a built-in scenario name or a .toml file")
    path = Path(spec) if spec.endswith(".toml") or "/" in spec else BUILTIN_DIR / f"{spec}.toml"
    if path.is_dir():
        raise GaitError(f"{path}: a directory, not a scenario file")
    if not path.is_file():
        if path.parent == BUILTIN_DIR:
            close = difflib.get_close_matches(spec, builtin_names(), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise GaitError(f"scenario {spec!r}: not a built-in scenario{hint} nor a .toml file; built-in: "
                            f"{', '.join(builtin_names())}")
        raise GaitError(f"{path}: no such scenario file")
    try:
        return path, path.read_text(encoding="utf-8-sig")  # a byte-order mark is allowed
    except (OSError, UnicodeDecodeError) as exc:
        raise GaitError(f"{path}: cannot read the scenario file ({exc})") from None


def parse(text: str, where: str = "scenario") -> Scenario:
    """A ``Scenario`` from TOML text (``where`` names it in errors)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GaitError(f"{where}: not valid TOML ({exc})") from None
    except RecursionError:
        raise GaitError(f"{where}: not valid TOML (arrays or tables nested too deeply)") from None
    try:
        return config_util.from_dict(Scenario, data)
    except ConfigError as exc:
        raise GaitError(f"{where}: {exc}") from None


def load(spec: str, assignments: list[str] = ()) -> tuple[Scenario, str]:
    """The scenario ``spec`` names, with ``--set key=value`` edits, and its file's text; checked
    to compile."""
    from gaitpredict import config as config_util
    from gaitpredict.predict.evaluate import load_policy, load_reference

    path, text = source_of(spec)
    scenario = parse(text, str(path))
    try:
        scenario = config_util.override(scenario, list(assignments))
        compile_scenario(scenario)
    except GaitError as exc:  # a bad field, or a subject that is not there
        raise GaitError(f"{path}: {exc}") from None
    for key, check in (("reference", lambda ref: load_reference(ref, scenario.subject)),
                       ("policy", lambda policy: load_policy(policy, scenario.subject))):
        try:
            check(getattr(scenario, key))
        except GaitError as exc:
            raise GaitError(f"{path}: {key}: {exc}") from None
    return scenario, text


def copy_text(spec: str, name: str) -> str:
    """The text of scenario ``spec``'s file with its name changed to ``name``: a copy to edit that
    keeps the file's own keys and comments."""
    path, text = source_of(spec)
    parse(text, str(path))  # a bad source is refused
    new, n = re.subn(r'(?m)^name\s*=\s*(".*?"|\'.*?\')\s*$', f"name = {_scalar(name)}", text, count=1)
    if not n:
        raise GaitError(f"{path}: no top-level name = \"...\" line to change")
    return new


# -- writing ------------------------------------------------------------------------------------

def dump(scenario: Scenario) -> str:
    """TOML text of ``scenario`` with every default filled in (a key whose value is none is written
    as a comment)."""
    lines: list[str] = []
    _table(scenario, "", lines)
    return "\n".join(lines).strip() + "\n"


def _escape(v: str, keep: str = "") -> str:
    """A TOML basic string's body: backslashes, quotes and control characters escaped."""
    out = v.replace("\\", "\\\\").replace('"', '\\"')
    return "".join(c if c in keep or (c >= " " and c != "\x7f") else f"\\u{ord(c):04x}" for c in out)


def _scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        if "\n" in v:
            return '"""\n' + _escape(v, keep="\n\t") + '"""'
        return '"' + _escape(v) + '"'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    return str(v)


def _is_section(v) -> bool:
    return dataclasses.is_dataclass(v)


def _holds_sections(typ) -> bool:
    """Whether an annotation is a tuple of sections (an array of tables)."""
    args = typing.get_args(typ)
    return typing.get_origin(typ) is tuple and bool(args) and dataclasses.is_dataclass(args[0])


def _table(obj, prefix: str, lines: list[str]) -> None:
    later = []
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if _is_section(v) or _holds_sections(hints[f.name]):
            later.append((f.name, v))
        elif v is None:
            lines.append(f"# {f.name} = (none)")
        else:
            lines.append(f"{f.name} = {_scalar(v)}")
    for name, v in later:
        key = f"{prefix}.{name}" if prefix else name
        if _is_section(v):
            lines += ["", f"[{key}]"]
            _table(v, key, lines)
        elif not v:
            lines += ["", f"# [[{key}]]: none"]
        else:
            for item in v:
                lines += ["", f"[[{key}]]"]
                _table(item, key, lines)
