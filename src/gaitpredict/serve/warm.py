"""Which finished run a re-prediction starts from: the nearest of the same scenario family.

Candidates are finished runs of the same subject and the same scenario (its ``name``: the family),
and the same modification space (parameter labels). Nearest: the smallest distance between
the resolved scenarios (every key of ``scenario_resolved.toml``): a number counts its relative
difference, anything else 1 when it differs. Ties go to the newest run.
"""

from __future__ import annotations

import tomllib

from gaitpredict.errors import GaitError
from gaitpredict.predict.warmstart import FINAL_FILE
from gaitpredict.rundir import read_json


def flatten(data, prefix: str = "") -> dict:
    """A nested dict / list as ``{"a.b.0.c": value}``."""
    out = {}
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else None
    if items is None:
        return {prefix: data}
    for k, v in items:
        out |= flatten(v, f"{prefix}.{k}" if prefix else str(k))
    return out


def distance(a: dict, b: dict) -> float:
    """How far apart two flattened scenarios are (module docstring). The search's budget and the
    description do not count: they do not change the problem's answer."""
    skip = ("description", "title", "search.max_generations", "search.max_minutes", "search.target_objective")
    d = 0.0
    for key in set(a) | set(b):
        if key in skip:
            continue
        x, y = a.get(key), b.get(key)
        if isinstance(x, int | float) and isinstance(y, int | float) and not isinstance(x, bool) and not isinstance(y, bool):
            d += abs(x - y) / (1.0 + abs(x) + abs(y))
        elif x != y:
            d += 1.0
    return d


def nearest(store, family: str, resolved_text: str, labels: list[str]) -> str | None:
    """The id of the finished run to warm-start a new run of ``family`` from (None: start cold)."""
    target = flatten(tomllib.loads(resolved_text))
    best: tuple[float, float, str] | None = None
    for run in store.runs():
        if run["family"] != family or run["state"] != "finished":
            continue
        d = store.prediction_dir(run["id"])
        try:
            if not (d / FINAL_FILE).is_file() or read_json(d / "run.json").get("labels") != labels:
                continue
            other = flatten(tomllib.loads((d / "scenario_resolved.toml").read_text()))
        except (GaitError, OSError, tomllib.TOMLDecodeError):
            continue
        if other.get("subject", "built-in") != target.get("subject", "built-in"):
            continue  # another person's body: their vectors are not comparable
        key = (distance(target, other), -run["created"], run["id"])
        if best is None or key < best:
            best = key
    return None if best is None else best[2]
