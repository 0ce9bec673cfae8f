"""What every run directory records about the code that made it."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path


@functools.cache
def git_hash() -> str:
    """The commit of the installed source tree when this process first asked (the code it runs),
    or "unknown" outside a git checkout."""
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
