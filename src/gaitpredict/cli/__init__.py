"""The ``gaitpredict`` command line. Errors print one line and exit non-zero.

One module per command group (``data``, ``subject``, ``stages``, ``predict``, ``serve``); each adds its commands to
the parser.
"""

from __future__ import annotations

import argparse
import os
import sys

from gaitpredict.cli import data, predict, serve, stages, subject
from gaitpredict.errors import GaitError


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line, like every other error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gaitpredict", description="Predictive gait simulation.")
    sub = p.add_subparsers(dest="command", required=True)
    for group in (data, subject, stages, predict, serve):
        group.add_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    # Videos render offscreen: MuJoCo picks its GL backend when first imported (after this), and EGL
    # works headless; a MUJOCO_GL the user set (osmesa, glfw) is kept.
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, _Parser) and --help
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(args.func(args) or 0)
    except GaitError as exc:
        print(f"gaitpredict: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the user named, or the disk: one line, not a traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"gaitpredict: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gaitpredict: interrupted", file=sys.stderr)
        return 130
