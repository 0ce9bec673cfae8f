"""A coupled knee (the Rajagopal family's walker knee) as a pin joint, and the pin's error.

Rajagopal et al. (2016) and the models built on it (Lai-Arnold 2017, Uhlrich 2022) move the tibia
on the femur with one coordinate: knee flexion turns it about the joint frame's first axis, and
splines or polynomials of the same coordinate add a small ab/adduction, an axial rotation and a
translation of the knee centre. The skeleton's knee is a hinge about the flexion axis; ``fit``
chooses its centre: the least-squares fit of the pin's paths of two tibia points, the tibia's
origin (the knee) and the ankle centre (where the foot hangs), to the model's over the walking
range (0-75 deg of flexion, every 0.5 deg). The alternative, the model's joint centre frozen at
the coordinate's default (0 deg, what ``osim`` does with gait2392's knee), is measured beside it
and is worse on the real model (docs/subjects.md). The error is measured over the walking range
and over the coordinate's whole range: per point the largest and RMS distance (mm) between the
pin's position and the model's, in the femur's frame, and the largest angle (deg) between the
tibia's orientations (the coupled rotations a hinge cannot make).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from gaitpredict.model import osim_xml as X
from gaitpredict.model.joints import WALKING_KNEE_RAD

#: Spacing of the knee angles at which the paths are fitted and compared (deg).
GRID_STEP_DEG = 0.5


@dataclass(frozen=True)
class CoupledKnee:
    """A femur-tibia joint whose transform is a function of its one flexion coordinate."""

    joint: str
    child: str
    coordinate: str
    #: unit flexion axis in the femur frame; the tibia turns ``slope * q`` about it (rad)
    axis: np.ndarray
    slope: float
    default: float
    range: tuple[float, float]
    coupled: tuple[str, ...]  # "rotation" or "translation" per transform axis coupled to the flexion
    rot: tuple
    trans: tuple
    frames: tuple

    def pose(self, q: float) -> tuple[np.ndarray, np.ndarray]:
        """The tibia's orientation (3 x 3) and origin (m) in the femur frame at flexion ``q`` (rad)."""
        return X.joint_pose(self.rot, self.trans, {self.coordinate: q}, self.frames)


def read(rd: X.Reader, what: str, jname: str, child: str, coords: dict, rot, trans, frames) -> CoupledKnee | None:
    """The coupled knee of a femur-tibia CustomJoint, or None for a knee ``osim`` reads itself (a
    gait2392 knee: a hinge with translations frozen at the default angle). A knee is coupled when
    a rotation is a function of its coordinate or its frame is offset from the tibia's origin."""
    _, po, ct, _ = frames
    coupled_rot = [r for r in rot if r[2] == "spline"]
    if not coupled_rot and all(abs(v) <= 1e-12 for v in ct):
        return None
    flex = [r for r in rot if r[2] == "linear"]
    if len(flex) != 1:
        rd.fail(f"{what}: a coupled knee needs one rotation linear in its flexion coordinate, found {len(flex)}")
    name, axis, _, _, slope = flex[0]
    if abs(abs(slope) - 1.0) > 1e-9:
        rd.fail(f"{what}: coordinate {name} turns at {slope:g} times its value; expected 1 or -1")
    for other, _, kind, _, _ in list(rot) + list(trans):
        if kind != "constant" and other != name:
            rd.fail(f"{what}: a function of {other} in a knee flexed by {name}; expected functions of {name} only")
    if any(t[2] == "linear" for t in trans):
        rd.fail(f"{what}: a translation linear in {name} is not supported in a knee; expected a spline or polynomial")
    coupled = tuple(["rotation"] * len(coupled_rot) + ["translation"] * sum(t[2] == "spline" for t in trans))
    lo, hi = coords[name]["range"]
    return CoupledKnee(joint=jname, child=child, coordinate=name, axis=X.rotation(po) @ axis, slope=slope,
                       default=coords[name]["default"], range=(lo, hi), coupled=coupled, rot=tuple(rot),
                       trans=tuple(trans), frames=frames)


def frozen_note(jname: str, frozen, coords, sign: float) -> str:
    """gait2392's knee: the pin approximation of a coordinate-driven translation, frozen at the
    default, and how far the joint centre moves over walking (``sign``: the coordinate's against
    gait2392's, whose knee is negative in flexion); ``frozen``: (coordinate, axis, f) per translation."""
    name = frozen[0][0]
    q0 = coords[name]["default"]
    lo, hi = coords[name]["range"]
    walk = sorted(sign * v for v in WALKING_KNEE_RAD)
    qs = np.linspace(max(lo, walk[0]), min(hi, walk[1]), 151)
    moved = max(float(np.linalg.norm(sum(axis * (f(q) - f(q0)) for _, axis, f in frozen))) for q in qs)
    return (f"joint {jname}: its translation (a spline of {name}) is frozen at {name} = {math.degrees(q0):.0f} deg, "
            f"a pin joint; over {math.degrees(qs[0]):.0f}..{math.degrees(qs[-1]):.0f} deg the model's joint "
            f"centre moves by up to {1000 * moved:.1f} mm")


def grid(lo: float, hi: float) -> np.ndarray:
    """Knee angles (rad) from ``lo`` to ``hi`` every ``GRID_STEP_DEG``."""
    n = max(2, int(round(math.degrees(hi - lo) / GRID_STEP_DEG)) + 1)
    return np.linspace(lo, hi, n)


def _turn(knee: CoupledKnee, q: float) -> np.ndarray:
    return Rotation.from_rotvec(knee.axis * knee.slope * q).as_matrix()


def fit(knee: CoupledKnee, points: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pin that best reproduces the paths of tibia ``points`` ((k x 3), m, tibia frame) over
    ``angles`` (rad), least squares: (centre in the femur frame, the tibia origin's offset from the
    centre in the pin's tibia frame), m. The pin places a tibia point e at c + R(q) (d + e), R(q)
    the turn about the flexion axis; the offset is kept perpendicular to the axis (along it, only
    c + d is defined)."""
    basis = np.linalg.svd(np.eye(3) - np.outer(knee.axis, knee.axis))[0][:, :2]
    rows, rhs = [], []
    for q in angles:
        R_ex, o_ex = knee.pose(q)
        Rq = _turn(knee, q)
        for e in points:
            rows.append(np.hstack([np.eye(3), Rq @ basis]))
            rhs.append(o_ex + R_ex @ e - Rq @ e)
    x = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    return x[:3], basis @ x[3:]


def frozen(knee: CoupledKnee) -> tuple[np.ndarray, np.ndarray]:
    """The pin through the model's joint centre at the coordinate's default (centre, offset; ``fit``'s terms)."""
    q0 = knee.default
    t0 = sum((axis * f(q0 if name else 0.0) for name, axis, _, f, _ in knee.trans), np.zeros(3))
    centre = np.asarray(knee.frames[0], dtype=float) + X.rotation(knee.frames[1]) @ t0
    return centre, _turn(knee, q0).T @ (knee.pose(q0)[1] - centre)


def errors(knee: CoupledKnee, centre: np.ndarray, offset: np.ndarray, points: dict[str, np.ndarray],
           angles: np.ndarray) -> dict:
    """Pin against model over ``angles`` (rad): per named tibia point (m, tibia frame) its largest
    and RMS distance (mm), and the largest angle between the tibia's orientations (deg)."""
    out: dict = {}
    worst = 0.0
    dist = {k: [] for k in points}
    for q in angles:
        R_ex, o_ex = knee.pose(q)
        Rq = _turn(knee, q)
        for k, e in points.items():
            dist[k].append(float(np.linalg.norm(o_ex + R_ex @ e - (centre + Rq @ (offset + e)))))
        worst = max(worst, float(Rotation.from_matrix(Rq.T @ R_ex).magnitude()))
    for k, d in dist.items():
        out[f"{k}_max_mm"] = 1000 * max(d)
        out[f"{k}_rms_mm"] = 1000 * math.sqrt(float(np.mean(np.square(d))))
    out["rotation_max_deg"] = math.degrees(worst)
    return out


def apply(knee: CoupledKnee, bodies: dict, ankle_body: str, sign: float) -> tuple[dict, str]:
    """Make ``bodies[knee.child]`` the fitted pin: its joint at the centre, its centre of mass and
    the ankle's location moved by the offset (the tibia frame's origin is now the joint centre).
    ``sign``: the coordinate's against gait2392's knee (negative in flexion). Returns the pin's
    record (centre, offset, errors of the fit and of the frozen alternative) and its note."""
    tibia = bodies[knee.child]
    ankle = np.array(bodies[ankle_body]["location_in_parent"], dtype=float)
    walk = sorted(sign * v for v in WALKING_KNEE_RAD)
    lo, hi = max(knee.range[0], walk[0]), min(knee.range[1], walk[1])
    walking, whole = grid(lo, hi), grid(*knee.range)
    points = {"tibia_origin": np.zeros(3), "ankle_centre": ankle}
    centre, offset = fit(knee, np.array(list(points.values())), walking)
    ref = frozen(knee)
    rec = {"coordinate": knee.coordinate, "coupled": list(knee.coupled),
           "walking_range_deg": [math.degrees(lo), math.degrees(hi)],
           "model_range_deg": [math.degrees(v) for v in knee.range],
           "centre_in_femur_m": centre.tolist(), "tibia_origin_from_centre_m": offset.tolist(),
           "walking": errors(knee, centre, offset, points, walking), "model_range": errors(knee, centre, offset, points, whole),
           "frozen_at_default": {"walking": errors(knee, *ref, points, walking),
                                 "model_range": errors(knee, *ref, points, whole)}}
    tibia["location_in_parent"] = [float(v) for v in centre]
    tibia["mass_center"] = [float(v) for v in np.asarray(tibia["mass_center"]) + offset]
    bodies[ankle_body]["location_in_parent"] = [float(v) for v in ankle + offset]
    w, m, f = rec["walking"], rec["model_range"], rec["frozen_at_default"]["walking"]
    span = f"{rec['walking_range_deg'][0]:.0f}..{rec['walking_range_deg'][1]:.0f} deg"
    nr, nt = knee.coupled.count("rotation"), knee.coupled.count("translation")
    note = (f"joint {knee.joint}: the coupled knee ({nr} rotation(s) and {nt} translation(s) that are functions of "
            f"{knee.coordinate}) is a pin about its flexion axis, centre fitted to the tibia origin's and ankle "
            f"centre's paths over {span}; pin against model over {span}: tibia origin up to {w['tibia_origin_max_mm']:.1f} mm "
            f"(RMS {w['tibia_origin_rms_mm']:.1f}), ankle centre up to {w['ankle_centre_max_mm']:.1f} mm "
            f"(RMS {w['ankle_centre_rms_mm']:.1f}), tibia orientation up to {w['rotation_max_deg']:.1f} deg; over the "
            f"model's {rec['model_range_deg'][0]:.0f}..{rec['model_range_deg'][1]:.0f} deg: ankle centre up to "
            f"{m['ankle_centre_max_mm']:.1f} mm; the joint frozen at {math.degrees(knee.default):.0f} deg instead: ankle "
            f"centre up to {f['ankle_centre_max_mm']:.1f} mm over {span}")
    return rec, note
