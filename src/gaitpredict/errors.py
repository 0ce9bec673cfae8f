"""User-facing errors: one clear line, naming the file or field and what was expected."""

from __future__ import annotations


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


class ConfigError(GaitError):
    """A bad configuration field or value."""
