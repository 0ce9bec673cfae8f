"""OpenSim export: kinematics as Storage ``.mot`` (gait2392 names, degrees, OpenSim signs) and CSV.

The model's coordinates already follow gait2392's names and sign conventions (e.g. knee_angle
negative in flexion), so export is a change of units only: angles to degrees, translations in m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.rundir import write_text


def storage_table(coordinates: np.ndarray) -> np.ndarray:
    """Coordinates (n x 29, rad / m) as written: angles in degrees, translations in metres."""
    out = np.array(coordinates, dtype=float, copy=True)
    for j, name in enumerate(C.COORDINATES):
        if name not in C.TRANSLATIONS:
            out[:, j] = np.degrees(out[:, j])
    return out


def write_mot(path: str | Path, time_s: np.ndarray, coordinates: np.ndarray, *, name: str = "gaitpredict") -> Path:
    """Write an OpenSim Storage file (version 1 header, tab separated, inDegrees=yes).

    Values are written with 17 significant digits, so reading the file back gives the same
    numbers bit for bit."""
    path = Path(path)
    table = storage_table(coordinates)
    lines = [name, "version=1", f"nRows={len(time_s)}", f"nColumns={len(C.COORDINATES) + 1}", "inDegrees=yes",
             "endheader", "\t".join(("time",) + C.COORDINATES)]
    for t, row in zip(time_s, table):
        lines.append("\t".join(repr(float(v)) for v in (t, *row)))
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, "\n".join(lines) + "\n")


def write_csv(path: str | Path, time_s: np.ndarray, coordinates: np.ndarray) -> Path:
    """Write the documented CSV format (``# units=deg`` then ``time,<coordinates>``)."""
    path = Path(path)
    table = storage_table(coordinates)
    lines = ["# units=deg", ",".join(("time",) + C.COORDINATES)]
    for t, row in zip(time_s, table):
        lines.append(",".join(repr(float(v)) for v in (t, *row)))
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, "\n".join(lines) + "\n")
