"""User-facing errors: one clear line, naming the file or field and what was expected."""

from __future__ import annotations

import zipfile


class GaitError(Exception):
    """An error the user can act on; the CLI prints it as one line and exits non-zero."""


class DataFormatError(GaitError):
    """A malformed input file: names the file, the line/column where known, expected and found."""

    def __init__(self, path, message: str, *, line: int | None = None, column: str | int | None = None):
        where = str(path)
        if line is not None:
            where += f":{line}"
        if column is not None:
            where += f" (column {column})"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
        self.column = column


#: What ``np.load`` of a damaged, empty, truncated or foreign file raises (with ``allow_pickle=False``).
NPZ_ERRORS = (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile)


def npz_reason(exc: BaseException) -> str:
    """Why a .npz could not be read, in one line, without numpy's advice to load pickles (never done here)."""
    if "pickle" in str(exc):
        return "not a numpy .npz archive, or it holds pickled (object) data, which is never loaded"
    return (str(exc).splitlines() or [type(exc).__name__])[0][:160]


class ConfigError(GaitError):
    """A bad configuration field or value."""
