"""OpenSim export: kinematics as Storage ``.mot`` (gait2392 names, degrees, OpenSim signs) and CSV;
ground reaction forces as an external-loads ``.mot`` with its ``ExternalLoads`` ``.xml``.

The model's coordinates already follow gait2392's names and sign conventions (e.g. knee_angle
negative in flexion), so export is a change of units only: angles to degrees, translations in m.
The simulation's world is OpenSim's ground frame (x forward, y up, z right), so forces, centres of
pressure and torques are written as simulated, in N, m and N m, in the column names of OpenSim's
gait examples: ``ground_force_vx/vy/vz``, ``ground_force_px/py/pz`` for the right foot, the same
prefixed ``1_`` for the left, then ``ground_torque_x/y/z`` and ``1_ground_torque_x/y/z``.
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


def _write_storage(path: str | Path, name: str, columns: tuple[str, ...], time_s: np.ndarray, table: np.ndarray,
                   in_degrees: bool) -> Path:
    """An OpenSim Storage file (version 1 header, tab separated), values with 17 significant
    digits (reading back gives the same numbers bit for bit), written whole or not at all."""
    path = Path(path)
    lines = [name, "version=1", f"nRows={len(time_s)}", f"nColumns={len(columns) + 1}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(("time",) + columns)]
    for t, row in zip(time_s, table):
        lines.append("\t".join(repr(float(v)) for v in (t, *row)))
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, "\n".join(lines) + "\n")


def write_mot(path: str | Path, time_s: np.ndarray, coordinates: np.ndarray, *, name: str = "gaitpredict") -> Path:
    """Write the kinematics as an OpenSim Storage file (inDegrees=yes)."""
    return _write_storage(path, name, C.COORDINATES, time_s, storage_table(coordinates), True)


GRF_COLUMNS = tuple(f"{p}ground_force_{k}" for p in ("", "1_") for k in ("vx", "vy", "vz", "px", "py", "pz")) + tuple(
    f"{p}ground_torque_{k}" for p in ("", "1_") for k in "xyz")


def grf_table(rollout) -> np.ndarray:
    """(nstep x 18) in ``GRF_COLUMNS`` order from a rollout's ground reactions."""
    if rollout.grf_n.shape[0] != rollout.steps:
        from gaitpredict.errors import GaitError

        raise GaitError("this rollout holds vertical forces only (saved by an older version): simulate it again")
    f, p, t = rollout.grf_n, rollout.cop_m, rollout.grf_torque_nm
    return np.concatenate([f[:, 0], p[:, 0], f[:, 1], p[:, 1], t[:, 0], t[:, 1]], axis=1) + 0.0  # no -0.0


def write_grf_mot(path: str | Path, rollout, *, name: str = "gaitpredict ground reaction forces") -> Path:
    """Write the rollout's ground reactions as an OpenSim external-loads Storage file."""
    return _write_storage(path, name, GRF_COLUMNS, rollout.time_s, grf_table(rollout), False)


def write_external_loads(path: str | Path, grf_file: str) -> Path:
    """Write the ``ExternalLoads`` .xml that applies ``grf_file``'s two force sets to calcn_r and
    calcn_l (forces and points in ground), as OpenSim's inverse dynamics and CMC read it."""
    forces = "".join(
        f"""
      <ExternalForce name="{side}_foot">
        <applied_to_body>calcn_{side}</applied_to_body>
        <force_expressed_in_body>ground</force_expressed_in_body>
        <point_expressed_in_body>ground</point_expressed_in_body>
        <force_identifier>{prefix}ground_force_v</force_identifier>
        <point_identifier>{prefix}ground_force_p</point_identifier>
        <torque_identifier>{prefix}ground_torque_</torque_identifier>
        <data_source_name>Unassigned</data_source_name>
      </ExternalForce>""" for side, prefix in (("r", ""), ("l", "1_")))
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="40000">
  <ExternalLoads name="gaitpredict_grf">
    <objects>{forces}
    </objects>
    <groups/>
    <datafile>{grf_file}</datafile>
  </ExternalLoads>
</OpenSimDocument>
"""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, text)


def write_opensim(out_dir: str | Path, rollout, *, stem: str = "simulation") -> dict[str, Path]:
    """Kinematics ``STEM.mot``, ground reactions ``STEM_grf.mot`` and ``STEM_grf.xml`` in ``out_dir``."""
    out = Path(out_dir)
    kin = write_mot(out / f"{stem}.mot", rollout.time_s, rollout.coordinates(), name=f"gaitpredict {stem}")
    grf = write_grf_mot(out / f"{stem}_grf.mot", rollout)
    xml = write_external_loads(out / f"{stem}_grf.xml", grf.name)
    return {"kinematics": kin, "grf": grf, "external_loads": xml}


def write_csv(path: str | Path, time_s: np.ndarray, coordinates: np.ndarray) -> Path:
    """Write the documented CSV format (``# units=deg`` then ``time,<coordinates>``)."""
    path = Path(path)
    table = storage_table(coordinates)
    lines = ["# units=deg", ",".join(("time",) + C.COORDINATES)]
    for t, row in zip(time_s, table):
        lines.append(",".join(repr(float(v)) for v in (t, *row)))
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, "\n".join(lines) + "\n")
