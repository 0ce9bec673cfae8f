"""Pieces every command group shares: argument types, the table printer, loaders of cycles and policies."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gaitpredict.errors import GaitError


def print_table(rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r[k])) for r in rows)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys))
    for r in rows:
        print("  ".join(str(r[k]).ljust(widths[k]) for k in keys))


def load_cycles(name: str, *, model: str | None = None):
    """Gait cycles of a registered dataset name, or of a data file (.mot/.sto/.csv/.mat); ``model``:
    the .osim the file was written for (its own coordinate names are mapped through it)."""
    from gaitpredict.data import preprocess, readers, registry

    if name in registry.DATASETS:
        if name == "opensim-gait2392":
            return preprocess.cycles_from_clip(readers.read_storage(registry.path(name, "subject01_walk1_ik.mot")))
        if name != "falisse2019":
            raise GaitError(f"no cycle loader for dataset {name}")
        return preprocess.falisse_cycles()
    cmap = None
    if model:
        from gaitpredict.model import osim

        cmap = osim.coordinate_map(osim.read_figures(model))
    cycles = []
    for clip in readers.read_any(Path(name), coordinate_map=cmap):
        cycles.extend(preprocess.cycles_from_clip(clip))
    return cycles


def count(lo: int, hi: int | None = None):
    """An argparse type: an integer at least ``lo`` (and at most ``hi``)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, found {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, found {value}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"expected an integer in {lo}..{hi}, found {value}")
        return value
    return parse


def number(lo: float, hi: float, *, low_open: bool = False, high_open: bool = False):
    """An argparse type: a finite number in [lo, hi] (either end open)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
        inside = (value > lo if low_open else value >= lo) and (value < hi if high_open else value <= hi)
        if not inside:  # NaN is never inside
            span = f"{'(' if low_open else '['}{lo}, {hi}{')' if high_open else ']'}"
            raise argparse.ArgumentTypeError(f"expected a number in {span}, found {text}")
        return value
    return parse


def policy_arg(spec: str | None, subject: str = "built-in"):
    """The policy ``spec`` names for ``subject`` (``predict.evaluate.resolve_policy``: "subject",
    "shipped" or a .npz; its note on stderr) and what it resolved to; (None, "none") for open loop."""
    from gaitpredict.predict.evaluate import load_policy, resolve_policy

    if spec in (None, "none"):
        return None, "none"
    resolved, note = resolve_policy(spec, subject)
    policy = load_policy(resolved)  # a bad file is the one line, without the note
    if note:
        print(f"note: {note}", file=sys.stderr)
    return policy, resolved


def library_cycle(k: int, subject: str = "built-in"):
    from gaitpredict.data.subjects import library

    lib = library(subject)
    if not 1 <= k <= len(lib):
        raise GaitError(f"--cycle {k}: expected 1..{len(lib)}")
    return lib[k - 1]


def executor(args):
    from gaitpredict.parallel.executors import make_executor

    return make_executor(args.executor, workers=args.workers, address=args.address)


def add_executor_args(p) -> None:
    p.add_argument("--executor", choices=("serial", "pool", "ray"), default=None)
    p.add_argument("--workers", type=count(0), default=None,
                   help="pool/ray workers (0: all cores; default: the config's workers)")
    p.add_argument("--address", default=None, help="Ray cluster address ('' starts a local instance; "
                   "default: the config's ray_address)")
