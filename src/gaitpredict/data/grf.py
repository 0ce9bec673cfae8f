"""Ground reaction forces of a trial: an OpenSim Storage file (``.mot``/``.sto``) as OpenSim's
tools write it for ``ExternalLoads``, and optionally the ``ExternalLoads`` ``.xml`` that says which
foot each force belongs to.

A force is a group of columns named by an identifier and a component: ``<id>vx <id>vy <id>vz``
(N, ground frame, y up) and ``<p-id>px ..`` (centre of pressure, m), as in OpenSim's gait tutorial
(``ground_force_vx``, ``1_ground_force_vx``). Which force is which foot, in order of precedence:

1. the ``.xml``: each ``ExternalForce``'s ``force_identifier`` and ``applied_to_body`` (``calcn_r``);
2. a side in the identifier: ``r_ground_force_v``, ``ground_force_l_v``, ``right_...``;
3. else, with two forces, the centre of pressure: the one further to +z (the right, in OpenSim's
   ground frame) while loaded is the right foot (a note says so).

Every malformed input is a one-line ``DataFormatError`` naming the file.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitpredict.data.readers import _parse_rows, _read_text, storage_header
from gaitpredict.errors import DataFormatError
from gaitpredict.model.osim_xml import xml_root

#: A foot is loaded while its vertical force exceeds this (N), as ``SimConfig.contact_threshold_n``.
CONTACT_N = 20.0
#: A heel strike needs the foot unloaded at least this long before (s), as ``SimConfig.min_swing_s``.
MIN_SWING_S = 0.15

_SIDE = re.compile(r"(?:^|_)(r|l|right|left)(?:_|$)", re.IGNORECASE)


@dataclass(frozen=True)
class GroundForces:
    """Both feet's ground reaction: ``time`` (n,) s; ``force_n`` (n x 2 x 3) N and ``cop_m``
    (n x 2 x 3) m, right foot first, OpenSim's ground frame (y up, z to the right)."""

    source: str
    time: np.ndarray
    force_n: np.ndarray
    cop_m: np.ndarray
    notes: tuple[str, ...] = ()

    def vertical_n(self, side: str) -> np.ndarray:
        """Vertical force (n,) N of the ``"r"`` or ``"l"`` foot."""
        return self.force_n[:, "rl".index(side), 1]

    def heel_strikes_s(self, side: str = "r", *, threshold_n: float = CONTACT_N,
                       min_swing_s: float = MIN_SWING_S) -> np.ndarray:
        """Times (s) where the foot's vertical force rises through ``threshold_n`` after at least
        ``min_swing_s`` below it (linearly interpolated between samples)."""
        f, t = self.vertical_n(side), self.time
        on = f > threshold_n
        out, last_off = [], None
        for i in range(1, len(t)):
            if not on[i - 1] and last_off is None:
                last_off = t[i - 1]
            if on[i] and not on[i - 1]:
                if last_off is not None and t[i - 1] - last_off >= min_swing_s - 1e-9:
                    a = (threshold_n - f[i - 1]) / (f[i] - f[i - 1])
                    out.append(float(t[i - 1] + a * (t[i] - t[i - 1])))
                last_off = None
        return np.array(out)


def _loads_sides(path: Path) -> dict[str, str]:
    """force identifier -> side, from an ExternalLoads .xml."""
    root = xml_root(path, "OpenSim ExternalLoads")
    out = {}
    for ef in root.iter("ExternalForce"):
        ident = (ef.findtext("force_identifier") or "").strip()
        body = (ef.findtext("applied_to_body") or ef.findtext("socket_body") or "").strip().rstrip("/").split("/")[-1]
        if not ident:
            raise DataFormatError(path, f"ExternalForce {ef.get('name', '?')}: expected a <force_identifier>")
        if not body.endswith(("_r", "_l")):
            raise DataFormatError(path, f"ExternalForce {ef.get('name', '?')}: applied to {body or 'nothing'!r}; "
                                  "expected a foot body of one side (calcn_r, calcn_l)")
        out[ident] = body[-1]
    if not out:
        raise DataFormatError(path, "no <ExternalForce> found; expected OpenSim ExternalLoads")
    return out


def read_grf(path: str | Path, *, loads: str | Path | None = None) -> GroundForces:
    """Read a ground reaction force Storage file (module docstring); ``loads``: its ExternalLoads .xml."""
    path = Path(path)
    lines = _read_text(path)
    _, end, names, sep = storage_header(path, lines, trailing_tabs=True)
    # force identifiers as ExternalLoads names them: "ground_force_v" for ground_force_vx/vy/vz
    ids = [n[:-1] for n in names if n.endswith("vx") and "force" in n.lower()]
    if not ids:
        raise DataFormatError(path, "no force columns (expected e.g. ground_force_vx, ground_force_vy, "
                              "ground_force_vz)", line=end + 2)
    data = _parse_rows(path, [s.rstrip("\t ") for s in lines[end + 2:]], end + 3, len(names), sep)
    if data.shape[0] < 2:
        raise DataFormatError(path, f"expected at least two samples, found {data.shape[0]}")
    time = data[:, 0]
    bad = np.flatnonzero(np.diff(time) <= 0)
    if bad.size:
        k = int(bad[0])
        raise DataFormatError(path, f"time must increase: {time[k + 1]:g} s follows {time[k]:g} s",
                              line=end + 4 + k, column=1)
    col = {n: j for j, n in enumerate(names)}

    def block(ident: str, kind: str) -> np.ndarray:
        cols = [f"{ident}{kind}{a}" for a in "xyz"]
        missing = [c for c in cols if c not in col]
        if missing:
            raise DataFormatError(path, f"force {ident}: missing column(s) {', '.join(missing)}", line=end + 2)
        return data[:, [col[c] for c in cols]]

    forces = {i: block(i, "") for i in ids}
    cops = {}
    for i in ids:
        p = i[:-1] + "p"  # ground_force_v -> ground_force_p
        cops[i] = block(p, "") if all(f"{p}{a}" in col for a in "xyz") else np.zeros_like(forces[i])
    notes: list[str] = []
    sides: dict[str, str] = {}
    if loads is not None:
        given = _loads_sides(Path(loads))
        for ident, side in given.items():
            key = ident if ident in forces else (ident[:-1] if ident[:-1] in forces else None)
            if key is None and ident.rstrip("v") + "v" in forces:
                key = ident.rstrip("v") + "v"
            if key is None:
                raise DataFormatError(loads, f"force_identifier {ident!r} has no columns in {path.name} "
                                      f"(forces there: {', '.join(forces)})")
            sides[key] = side
    else:
        for ident in ids:
            m = _SIDE.search(ident.removesuffix("v").rstrip("_"))
            if m:
                sides[ident] = m.group(1)[0].lower()
        if len(sides) != len(ids):
            sides = {}
            if len(ids) != 2:
                raise DataFormatError(path, f"{len(ids)} forces ({', '.join(ids)}) and no side in their names; "
                                      "expected two (one per foot) or an ExternalLoads .xml naming their bodies")
            mean_z = []
            for ident in ids:
                loaded = forces[ident][:, 1] > CONTACT_N
                mean_z.append(float(cops[ident][loaded, 2].mean()) if loaded.any() else 0.0)
            right = ids[int(np.argmax(mean_z))]
            sides = {i: ("r" if i == right else "l") for i in ids}
            notes.append(f"forces assigned to the feet by their centre of pressure: {right}* (further to +z) is the "
                         f"right foot, {next(i for i in ids if i != right)}* the left")
    for side in "rl":
        mine = [i for i in ids if sides.get(i) == side]
        if not mine:
            raise DataFormatError(loads or path, f"no force for the {'right' if side == 'r' else 'left'} foot "
                                  f"(forces: {', '.join(ids)})")
        if len(mine) > 1:
            notes.append(f"{'right' if side == 'r' else 'left'} foot: forces {', '.join(mine)} summed")
    force = np.stack([sum(forces[i] for i in ids if sides.get(i) == s) for s in "rl"], axis=1)
    cop = np.stack([next(cops[i] for i in ids if sides.get(i) == s) for s in "rl"], axis=1)
    if float(force[:, :, 1].max()) <= CONTACT_N:
        raise DataFormatError(path, f"vertical forces (the vy columns) never exceed {CONTACT_N:g} N; expected "
                              "newtons with y up")
    return GroundForces(source=str(path), time=time, force_n=force, cop_m=cop, notes=tuple(notes))
