"""Readers: one function per format, each returning ``ReferenceClip`` objects in SI units and rad.

Every malformed input raises ``DataFormatError`` naming the file, the line or column, what was
expected and what was found. The readers are stricter than OpenSim's own where a file is corrupt,
and take what OpenSim's tools write: OpenSim 4 full-path state columns
(``/jointset/hip_r/hip_flexion_r/value``), OpenSim 3 state columns (``hip_flexion_r_u`` speeds),
the gait2392 / gait2354 / Hamner / Rajagopal coordinate sets (docs/data.md has the table), and a
header ``nRows`` one off from the body (OpenSim's own tutorial file ``crouch1.mot``). What a reader
drops, flips or forgives is said in ``ClipInfo.notes``.

(About 400 lines: the readers share one column planner, row parser and finishing step, which stay
private to this module.)
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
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


#: Joint names of OpenSim 4 full-path columns that mark a Rajagopal-family model (knee positive in
#: flexion).
_RAJAGOPAL_JOINTS = ("walker_knee_r", "walker_knee_l", "patellofemoral_r", "patellofemoral_l")
#: Muscle and other non-coordinate state variables of OpenSim 3 states files (``soleus_r.activation``).
_STATE_SUFFIXES = ("activation", "fiber_length", "fiber_velocity", "excitation", "force", "length")
#: gait2392's knee range (rad): a knee column far above it is positive in flexion (Rajagopal's).
_GAIT2392_KNEE_MAX = math.radians(10.0)


@dataclass(frozen=True)
class _Columns:
    """How the file's columns become model coordinates: ``keep`` indices into the file's
    coordinate columns (time excluded), their model ``names`` and ``signs``, and notes."""

    keep: tuple[int, ...]
    names: tuple[str, ...]
    signs: tuple[float, ...]
    notes: tuple[str, ...]
    rajagopal: bool
    #: Columns mapped through a model's own coordinates: that model's signs hold.
    mapped: bool = False


def _plan_columns(path: Path, names: list[str], line: int,
                  coordinate_map: dict[str, tuple[str, float]] | None = None) -> _Columns:
    """Map a file's column names (time excluded) to model coordinates.

    ``coordinate_map`` maps a model's own coordinate names to (model coordinate, sign) (from
    ``model.osim.coordinate_map``): the columns of a file written for that model.
    """
    coordinate_map = coordinate_map or {}
    accepted = set(C.KNOWN) | set(coordinate_map)
    keep, kept, signs = [], [], []
    speeds, coupled, welded, states = [], [], [], []
    rajagopal = False
    seen: set[str] = set()
    for col, raw in enumerate(names, start=2):
        if raw in seen:
            raise DataFormatError(path, f"duplicate column {raw!r}", line=line, column=col)
        seen.add(raw)
        name = raw
        if raw.startswith("/"):
            parts = raw.strip("/").split("/")
            if len(parts) == 4 and parts[0] == "jointset" and parts[3] in ("value", "speed"):
                rajagopal |= parts[1] in _RAJAGOPAL_JOINTS
                if parts[3] == "speed":
                    speeds.append(raw)
                    continue
                name = parts[2]
            elif parts[0] in ("forceset", "controllerset", "probeset"):
                states.append(raw)
                continue
            else:
                raise DataFormatError(path, f"unknown state column {raw!r}; expected "
                                      "/jointset/<joint>/<coordinate>/value or .../speed", line=line, column=col)
        elif name.endswith("_u") and name[:-2] in accepted:
            speeds.append(raw)  # OpenSim 3 states file: the coordinate's speed
            continue
        elif "." in name and name.rsplit(".", 1)[1] in _STATE_SUFFIXES:
            states.append(raw)
            continue
        if name in coordinate_map:
            model, sign = coordinate_map[name]
        elif name in C.COUPLED:
            coupled.append(name)
            rajagopal = True
            continue
        elif name in C.IGNORED:
            welded.append(name)
            continue
        elif name in C.KNOWN:
            model, sign = name, 1.0
        else:
            close = difflib.get_close_matches(name, sorted(accepted), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            expected = "the model's or gait2392 names" if coordinate_map else "gait2392 names"
            raise DataFormatError(path, f"unknown coordinate {name!r}{hint}; expected {expected}",
                                  line=line, column=col)
        if model in kept:
            raise DataFormatError(path, f"duplicate column {model!r} ({raw!r} is the same coordinate)",
                                  line=line, column=col)
        keep.append(col - 2)
        kept.append(model)
        signs.append(float(sign))
    notes = []
    if speeds:
        notes.append(f"{len(speeds)} speed column(s) dropped (speeds are taken from the angles): "
                     + _short(speeds))
    if coupled:
        notes.append("coupled coordinate(s) dropped (driven by the knee angle in their model; this model "
                     f"has no patella): {', '.join(coupled)}")
    if welded:
        notes.append(f"column(s) ignored (joint welded in the model): {', '.join(welded)}")
    if states:
        notes.append(f"{len(states)} non-coordinate state column(s) dropped (muscle states): " + _short(states))
    flipped = [f"{m}" for m, s in zip(kept, signs) if s < 0]
    if flipped:
        notes.append(f"sign flipped to gait2392's convention (the model's axis points the other way): "
                     f"{', '.join(flipped)}")
    return _Columns(tuple(keep), tuple(kept), tuple(signs), tuple(notes), rajagopal, bool(coordinate_map))


def _short(names: list[str], n: int = 3) -> str:
    return ", ".join(names[:n]) + (f", ... ({len(names) - n} more)" if len(names) > n else "")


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


def _finish(path: Path, columns: _Columns, data: np.ndarray, in_degrees: bool, header_line: int,
            *, source: str, trial: str, notes: tuple[str, ...] = ()) -> ReferenceClip:
    if data.shape[0] < 2:
        raise DataFormatError(path, f"expected at least two samples, found {data.shape[0]}")
    time = data[:, 0]
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0])
        raise DataFormatError(path, f"time must increase: {time[k + 1]:g} s follows {time[k]:g} s",
                              line=header_line + k + 2, column=1)
    values = data[:, 1:][:, list(columns.keep)] * np.array(columns.signs)
    kept_names = columns.names
    notes = tuple(notes) + columns.notes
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
    notes += _knee_convention(values, kept_names, columns)
    rate = 1.0 / float(np.median(steps))
    info = ClipInfo(source=source, subject="", trial=trial, coordinate_names=tuple(kept_names),
                    units=tuple(units), sample_rate_hz=rate, notes=notes)
    return ReferenceClip(info=info, time=time, values=values)


def _knee_convention(values: np.ndarray, names: tuple[str, ...], columns: _Columns) -> tuple[str, ...]:
    """Flip knee angles written positive in flexion (Rajagopal family) to gait2392's negative
    flexion, in place; returns the note. A file mapped through a model keeps that model's signs."""
    knees = [j for j, n in enumerate(names) if n in ("knee_angle_r", "knee_angle_l")]
    if not knees or columns.mapped:
        return ()
    positive = all(float(values[:, j].max()) > 3 * _GAIT2392_KNEE_MAX
                   and float(values[:, j].min()) > -_GAIT2392_KNEE_MAX for j in knees)
    if not (columns.rajagopal or positive):
        return ()
    for j in knees:
        values[:, j] = -values[:, j]
    why = ("a Rajagopal-family file" if columns.rajagopal
           else f"the knee stays above gait2392's range (max {math.degrees(_GAIT2392_KNEE_MAX):.0f} deg)")
    return (f"knee angle positive in flexion ({why}): sign flipped to gait2392's negative flexion",)


def storage_header(path: Path, lines: list[str], *, trailing_tabs: bool = False):
    """(header keys lower-cased -> values, index of the ``endheader`` line, column names, separator:
    a tab or None for whitespace) of an OpenSim Storage file's ``lines``; the first column must be
    time. ``trailing_tabs``: drop empty names after the last (some exporters end every line with a tab)."""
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
    while trailing_tabs and names and not names[-1]:
        names.pop()
    if names[0].lower() != "time":
        raise DataFormatError(path, f"first column must be 'time', found {names[0]!r}", line=end + 2, column=1)
    return header, end, names, sep


def read_storage(path: str | Path, *, coordinate_map: dict[str, tuple[str, float]] | None = None) -> ReferenceClip:
    """Read an OpenSim Storage file (``.mot``/``.sto``, header version 1 or 2, tabs or spaces).

    ``inDegrees=yes|no`` is honoured; ``nRows``/``nColumns`` are checked against the body (a
    ``nRows`` one off is a warning note, as OpenSim reads such files). ``coordinate_map``: the
    columns of a file written for a model with its own coordinate names (``model.osim``).
    """
    path = Path(path)
    lines = _read_text(path)
    header, end, names, sep = storage_header(path, lines)
    columns = _plan_columns(path, names[1:], end + 2, coordinate_map)
    data = _parse_rows(path, lines[end + 2:], end + 3, len(names), sep)
    degrees = header.get("indegrees", "no").lower()
    if degrees not in ("yes", "no"):
        raise DataFormatError(path, f"inDegrees must be yes or no, found {degrees!r}")
    notes = []
    for key, actual in (("nrows", data.shape[0]), ("ncolumns", len(names))):
        if key in header:
            try:
                declared = int(header[key])
            except ValueError:
                raise DataFormatError(path, f"{key} must be an integer, found {header[key]!r}") from None
            if key == "nrows" and abs(declared - actual) == 1:
                # OpenSim's own tools write and read such files (its tutorial's crouch1.mot).
                notes.append(f"warning: header declares nRows={declared} but the body has {actual} rows; "
                             f"read {actual}")
            elif declared != actual:
                raise DataFormatError(path, f"header declares {key}={declared} but the body has {actual} "
                                      "(truncated file?)")
    return _finish(path, columns, data, degrees == "yes", end + 1, source=str(path), trial=path.stem,
                   notes=tuple(notes))


def read_csv(path: str | Path, *, coordinate_map: dict[str, tuple[str, float]] | None = None) -> ReferenceClip:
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
    columns = _plan_columns(path, names[1:], start + 1, coordinate_map)
    data = _parse_rows(path, lines[start + 1:], start + 2, len(names), ",")
    return _finish(path, columns, data, in_degrees, start, source=str(path), trial=path.stem)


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
    clip = _finish(path, _plan_columns(path, cols[1:], 0), data, True, 0, source=f"falisse2019:{path.name}",
                   trial="IK-average")
    info = clip.info
    object.__setattr__(info, "stride_time_s", float(data[-1, 0] - data[0, 0]))
    object.__setattr__(info, "subject", "subject1")
    return clip


def read_any(path: str | Path, *, coordinate_map: dict[str, tuple[str, float]] | None = None) -> list[ReferenceClip]:
    """Read a file by its extension (``.mot``, ``.sto``, ``.csv``, ``.mat``)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".mot", ".sto"):
        return [read_storage(path, coordinate_map=coordinate_map)]
    if ext == ".csv":
        return [read_csv(path, coordinate_map=coordinate_map)]
    if ext == ".mat":
        return read_falisse_mat(path)
    raise DataFormatError(path, f"unknown extension {ext!r}; expected .mot, .sto, .csv or .mat")
