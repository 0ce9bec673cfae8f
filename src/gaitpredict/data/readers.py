"""Readers: one function per format, each returning ``ReferenceClip`` objects in SI units and rad.

Every malformed input raises ``DataFormatError`` naming the file, the line or column, what was
expected and what was found. The readers are stricter than OpenSim's own.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.data.artefacts import ClipInfo, ReferenceClip
from gaitpredict.errors import DataFormatError

TWO_PI = 2 * math.pi


def _read_text(path: Path) -> list[str]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataFormatError(path, f"cannot read file ({exc.strerror})") from None
    if not raw.strip():
        raise DataFormatError(path, "file is empty")
    if b"\x00" in raw[:4096]:
        raise DataFormatError(path, "binary file; expected a text file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, f"not UTF-8 text (byte {exc.start}); expected a text file") from None
    return text.splitlines()


def _check_names(path: Path, names: list[str], line: int) -> None:
    seen: set[str] = set()
    for col, name in enumerate(names, start=2):
        if name in seen:
            raise DataFormatError(path, f"duplicate column {name!r}", line=line, column=col)
        seen.add(name)
        if name not in C.KNOWN:
            close = difflib.get_close_matches(name, sorted(C.KNOWN), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise DataFormatError(path, f"unknown coordinate {name!r}{hint}; expected gait2392 names",
                                  line=line, column=col)


def _parse_rows(path: Path, lines: list[str], first_line: int, ncol: int, sep: str | None) -> np.ndarray:
    rows = []
    for i, text in enumerate(lines):
        if not text.strip():
            continue
        cells = text.split(sep) if sep else text.split()
        cells = [c.strip() for c in cells]
        lineno = first_line + i
        if len(cells) != ncol:
            raise DataFormatError(path, f"expected {ncol} values, found {len(cells)} (truncated or ragged row)",
                                  line=lineno)
        row = []
        for j, cell in enumerate(cells, start=1):
            try:
                v = float(cell)
            except ValueError:
                raise DataFormatError(path, f"expected a number, found {cell!r}", line=lineno, column=j) from None
            if not math.isfinite(v):
                raise DataFormatError(path, f"expected a finite number, found {cell!r}", line=lineno, column=j)
            row.append(v)
        rows.append(row)
    return np.array(rows, dtype=float).reshape(-1, ncol)


def _finish(path: Path, names: list[str], data: np.ndarray, in_degrees: bool, header_line: int,
            *, source: str, trial: str) -> ReferenceClip:
    if data.shape[0] < 2:
        raise DataFormatError(path, f"expected at least two samples, found {data.shape[0]}")
    time = data[:, 0]
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0])
        raise DataFormatError(path, f"time must increase: {time[k + 1]:g} s follows {time[k]:g} s",
                              line=header_line + k + 2, column=1)
    values = data[:, 1:].copy()
    keep, kept_names, notes = [], [], []
    for j, name in enumerate(names):
        if name in C.IGNORED:
            notes.append(f"column {name} ignored (joint welded in the model)")
            continue
        keep.append(j)
        kept_names.append(name)
    values = values[:, keep]
    units = []
    for j, name in enumerate(kept_names):
        if name in C.TRANSLATIONS:
            units.append("m")
            continue
        units.append("rad")
        if in_degrees:
            values[:, j] = np.deg2rad(values[:, j])
        else:
            peak = float(np.max(np.abs(values[:, j])))
            if peak > TWO_PI:
                raise DataFormatError(path, f"radians declared (inDegrees=no) but |{name}| reaches {peak:g}; "
                                      "values look like degrees", column=name)
    rate = 1.0 / float(np.median(steps))
    info = ClipInfo(source=source, subject="", trial=trial, coordinate_names=tuple(kept_names),
                    units=tuple(units), sample_rate_hz=rate, notes=tuple(notes))
    return ReferenceClip(info=info, time=time, values=values)


def read_storage(path: str | Path) -> ReferenceClip:
    """Read an OpenSim Storage file (``.mot``/``.sto``, header version 1 or 2, tabs or spaces).

    ``inDegrees=yes|no`` is honoured; ``nRows``/``nColumns`` are checked against the body.
    """
    path = Path(path)
    lines = _read_text(path)
    header: dict[str, str] = {}
    end = None
    for i, text in enumerate(lines):
        s = text.strip()
        if s.lower() == "endheader":
            end = i
            break
        if "=" in s:
            k, v = s.split("=", 1)
            header[k.strip().lower()] = v.strip()
    if end is None:
        raise DataFormatError(path, "no 'endheader' line; expected an OpenSim Storage header")
    if end + 1 >= len(lines) or not lines[end + 1].strip():
        raise DataFormatError(path, "expected the column names after 'endheader'", line=end + 2)
    head = lines[end + 1]
    sep = "\t" if "\t" in head else None
    names = [c.strip() for c in (head.split(sep) if sep else head.split())]
    if names[0].lower() != "time":
        raise DataFormatError(path, f"first column must be 'time', found {names[0]!r}", line=end + 2, column=1)
    _check_names(path, names[1:], end + 2)
    data = _parse_rows(path, lines[end + 2:], end + 3, len(names), sep)
    degrees = header.get("indegrees", "no").lower()
    if degrees not in ("yes", "no"):
        raise DataFormatError(path, f"inDegrees must be yes or no, found {degrees!r}")
    for key, actual in (("nrows", data.shape[0]), ("ncolumns", len(names))):
        if key in header:
            try:
                declared = int(header[key])
            except ValueError:
                raise DataFormatError(path, f"{key} must be an integer, found {header[key]!r}") from None
            if declared != actual:
                raise DataFormatError(path, f"header declares {key}={declared} but the body has {actual} "
                                      "(truncated file?)")
    return _finish(path, names[1:], data, degrees == "yes", end + 1, source=str(path), trial=path.stem)


def read_csv(path: str | Path) -> ReferenceClip:
    """Read a plain CSV: optional first line ``# units=deg`` or ``# units=rad`` (default deg),
    then a header row ``time,<coordinate>,...`` with gait2392 names, then one row per sample.
    Time in s, angles in the declared unit, translations in m.
    """
    path = Path(path)
    lines = _read_text(path)
    in_degrees = True
    start = 0
    if lines[0].lstrip().startswith("#"):
        directive = lines[0].lstrip("# ").strip().lower().replace(" ", "")
        if directive not in ("units=deg", "units=rad"):
            raise DataFormatError(path, f"expected '# units=deg' or '# units=rad', found {lines[0]!r}", line=1)
        in_degrees = directive == "units=deg"
        start = 1
    if start >= len(lines):
        raise DataFormatError(path, "expected a header row after the units line", line=start + 1)
    names = [c.strip() for c in lines[start].split(",")]
    if names[0].lower() != "time":
        raise DataFormatError(path, f"first column must be 'time', found {names[0]!r}", line=start + 1, column=1)
    _check_names(path, names[1:], start + 1)
    data = _parse_rows(path, lines[start + 1:], start + 2, len(names), ",")
    return _finish(path, names[1:], data, in_degrees, start, source=str(path), trial=path.stem)


def read_falisse_mat(path: str | Path) -> list[ReferenceClip]:
    """Read Falisse et al. (2019) ExperimentalData.mat: 100 samples x 19 coordinates x 11 trials.

    Right side only, one time-normalised gait cycle per trial from right heel strike. The stride
    time (not stored) is estimated as stride length / mean pelvis forward speed.
    """
    import scipy.io as sio

    path = Path(path)
    try:
        mat = sio.loadmat(path, squeeze_me=True, struct_as_record=False)
        subj = mat["ExperimentalData"].Q.subject1
        qs = np.asarray(subj.Qs.all, dtype=float)
        qdots = np.asarray(subj.Qdots.all, dtype=float)
        cols = [str(c) for c in subj.Qs.colheaders]
        stride = np.atleast_1d(np.asarray(mat["ExperimentalData"].StrideLength.subject1.all, dtype=float))
        grf = np.asarray(mat["ExperimentalData"].GRFs.subject1.all, dtype=float)
    except (OSError, ValueError, KeyError, AttributeError, NotImplementedError) as exc:
        raise DataFormatError(path, f"expected the Falisse ExperimentalData.mat layout ({exc})") from None
    if qs.ndim != 3 or qs.shape[1] != len(cols):
        raise DataFormatError(path, f"Q.subject1.Qs.all: expected samples x {len(cols)} x trials, found {qs.shape}")
    _check_names(path, cols, 0)
    if not np.all(np.isfinite(qs)):
        raise DataFormatError(path, "Q.subject1.Qs.all contains NaN or inf")
    tx = cols.index("pelvis_tx")
    clips = []
    for k in range(qs.shape[2]):
        speed = float(np.mean(qdots[:, tx, k]))
        period = float(stride[k] / speed)
        n = qs.shape[0]
        time = np.linspace(0.0, period, n)
        values = qs[:, :, k].copy()
        units = []
        for j, name in enumerate(cols):
            if name in C.TRANSLATIONS:
                units.append("m")
            else:
                units.append("rad")
                values[:, j] = np.deg2rad(values[:, j])
        info = ClipInfo(source=f"falisse2019:{path.name}", subject="subject1", trial=f"C0-{k + 1}",
                        coordinate_names=tuple(cols), units=tuple(units), stride_time_s=period,
                        notes=("right side only; one gait cycle from right heel strike",
                               f"stride length {stride[k]:.3f} m"))
        # GRFs are stored in % body weight, right foot, columns fore-aft / vertical / lateral.
        clips.append(ReferenceClip(info=info, time=time, values=values, grf_vertical_bw=grf[:, 1, k] / 100.0))
    return clips


def read_falisse_ik_average(path: str | Path) -> ReferenceClip:
    """Read IK_average_walking_FGC.mat: the trial-averaged full gait cycle with both legs."""
    import scipy.io as sio

    path = Path(path)
    try:
        q = sio.loadmat(path, squeeze_me=True, struct_as_record=False)["Qsall"]
        data = np.asarray(q.data, dtype=float)
        cols = [str(c) for c in q.colheaders]
    except (OSError, ValueError, KeyError, AttributeError, NotImplementedError) as exc:
        raise DataFormatError(path, f"expected the Falisse IK average layout ({exc})") from None
    if cols[0] != "time":
        raise DataFormatError(path, f"first column must be 'time', found {cols[0]!r}", column=1)
    _check_names(path, cols[1:], 0)
    clip = _finish(path, cols[1:], data, True, 0, source=f"falisse2019:{path.name}", trial="IK-average")
    info = clip.info
    object.__setattr__(info, "stride_time_s", float(data[-1, 0] - data[0, 0]))
    object.__setattr__(info, "subject", "subject1")
    return clip


def read_any(path: str | Path) -> list[ReferenceClip]:
    """Read a file by its extension (``.mot``, ``.sto``, ``.csv``, ``.mat``)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".mot", ".sto"):
        return [read_storage(path)]
    if ext == ".csv":
        return [read_csv(path)]
    if ext == ".mat":
        return read_falisse_mat(path)
    raise DataFormatError(path, f"unknown extension {ext!r}; expected .mot, .sto, .csv or .mat")
