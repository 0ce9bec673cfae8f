"""Run directories: atomic writes, a writability check before any work, and the problem hash.

Every output of a run is written to a temporary file beside its destination, flushed to disk and
renamed over it, so a kill or a full disk leaves the previous complete file (or none), never a
truncated one. Append-only logs (``metrics.csv``, ``generations.csv``) are the exception: they
grow by a flushed line per iteration and are cut back to the last checkpoint on resume.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

from gaitpredict.errors import GaitError

_UMASK = os.umask(0o022)
os.umask(_UMASK)
#: What a plainly created file gets (mkstemp makes its files private).
_FILE_MODE = 0o666 & ~_UMASK


@contextlib.contextmanager
def atomic_path(path: str | Path, *, durable: bool = True):
    """A temporary path beside ``path`` (same suffix, so writers that go by the extension pick the
    same format) that replaces ``path`` when the block ends without an exception; removed on one.
    A write error (a full disk, a read-only folder) becomes a one-line ``GaitError``.
    ``durable``: flush the file to the disk before the rename (a power cut, not only a kill, then
    leaves the old or the new file); without, the rename alone protects against kills."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise GaitError(f"{path}: cannot write ({exc.strerror or exc})") from None
    tmp = Path(tmp)
    try:
        yield tmp
        if durable:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except OSError as exc:
        raise GaitError(f"{path}: cannot write ({exc.strerror or exc}); the previous file is kept") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_json(path: str | Path, data) -> Path:
    """``data`` as indented JSON (numpy scalars as floats)."""
    return write_text(path, json.dumps(data, indent=1, default=float))


def save_npz(path: str | Path, *, compressed: bool = True, durable: bool = True, **arrays) -> Path:
    """``numpy.savez[_compressed]`` to exactly ``path``, atomically."""
    import numpy as np

    with atomic_path(path, durable=durable) as tmp, open(tmp, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    return Path(path)


def read_json(path: str | Path):
    """A JSON file's contents; unreadable or invalid JSON is a one-line GaitError naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise GaitError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise GaitError(f"{path}: not valid JSON ({exc})") from None


def check_writable(run_dir: str | Path) -> Path:
    """Create ``run_dir`` if needed and prove a file can be written there, before any work."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".writable.", dir=run_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise GaitError(f"{run_dir}: run directory is not writable ({exc.strerror or exc})") from None
    return run_dir


#: Fields added to the configs after runs were recorded without them, with the value those runs
#: had: at that value they are left out of the hash, so such a run still resumes.
ADDED_FIELDS = {"subject": "built-in", "policy_sha256": ""}


def _without_added(v):
    if isinstance(v, dict):
        return {k: _without_added(x) for k, x in v.items() if not (k in ADDED_FIELDS and x == ADDED_FIELDS[k])}
    if isinstance(v, list):
        return [_without_added(x) for x in v]
    return v


def problem_hash(cfg_dict: dict, *, free: tuple[str, ...] = ()) -> str:
    """sha256 of a config (``config.to_dict`` output) without its top-level ``free`` fields: what
    defines the problem, which a resumed run must not change."""
    kept = _without_added({k: v for k, v in cfg_dict.items() if k not in free})
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()


def truncate_lines(path: Path, keep: int) -> None:
    """Keep the first ``keep`` lines of a log (a header and the rows a checkpoint covers), atomically."""
    if path.is_file():
        lines = path.read_text().splitlines()[:keep]
        write_text(path, "".join(line + "\n" for line in lines))


def write_run_info(run_dir: str | Path, *, problem_sha256: str, versions: dict[str, str], **fields) -> Path:
    """``run.json``: the code (git hash), the Python and library ``versions`` (numpy and MuJoCo
    always), the problem's hash (what a resumed run must not change) and the caller's ``fields``."""
    import platform

    import mujoco
    import numpy as np

    from gaitpredict.provenance import git_hash

    info = {**fields, "problem_sha256": problem_sha256, "git": git_hash(), "python": platform.python_version(),
            "versions": {**versions, "mujoco": mujoco.__version__, "numpy": np.__version__}}
    return write_json(Path(run_dir) / "run.json", info)


def recorded(run_dir: str | Path, key: str = "problem_sha256") -> str | None:
    """The field ``key`` of ``run.json`` (by default the problem hash; None without one)."""
    path = Path(run_dir) / "run.json"
    data = read_json(path) if path.is_file() else {}
    return data.get(key) if isinstance(data, dict) else None


class CsvLog:
    """An append-only CSV log of a run (one flushed row per iteration). A new run writes the
    header; a resumed one (``keep_rows``: the rows its checkpoint covers) cuts the log back to
    them, so the iterations done again are not logged twice."""

    def __init__(self, path: str | Path, header: list[str], *, keep_rows: int | None = None):
        self.path = Path(path)
        if keep_rows is not None:
            truncate_lines(self.path, 1 + keep_rows)
        if keep_rows is None or not self.path.is_file() or not self.path.stat().st_size:
            write_text(self.path, ",".join(header) + "\n")
        try:
            self._file = open(self.path, "a", newline="")
        except OSError as exc:
            raise GaitError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        import csv

        self._writer = csv.writer(self._file)

    def append(self, row: list) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def progress_bar(enabled: bool, *, total: int | None = None, initial: int = 0, unit: str):
    """A tqdm progress bar on stderr, or None when ``enabled`` is false."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, dynamic_ncols=True)
