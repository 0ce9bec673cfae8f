"""The skeleton's joints as ``model build`` recognises them in any model: by the bodies they
connect, each with its canonical coordinates (gait2392's names and axes, as in subject1.json)."""

from __future__ import annotations

import math

import numpy as np

_Z, _X, _Y = (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)

#: Joints of the skeleton by the bodies they connect (parent, child; side suffix removed): the
#: joint's name and its rotational coordinates with their canonical right-side axes (gait2392's,
#: as in subject1.json); the left side's axes are mirrored through the sagittal plane.
JOINTS: dict[tuple[str, str], tuple[str, tuple[tuple[str, tuple[float, float, float]], ...]]] = {
    ("ground", "pelvis"): ("pelvis", (("pelvis_tilt", _Z), ("pelvis_list", _X), ("pelvis_rotation", _Y))),
    ("pelvis", "femur"): ("hip", (("hip_flexion", _Z), ("hip_adduction", _X), ("hip_rotation", _Y))),
    ("femur", "tibia"): ("knee", (("knee_angle", _Z),)),
    ("tibia", "talus"): ("ankle", (("ankle_angle", (-0.10501355, -0.17402245, 0.97912632)),)),
    ("talus", "calcn"): ("subtalar", (("subtalar_angle", (0.78717961, 0.60474746, -0.12094949)),)),
    ("calcn", "toes"): ("mtp", (("mtp_angle", (-0.5809544, 0.0, 0.81393611)),)),
    ("pelvis", "torso"): ("lumbar", (("lumbar_extension", _Z), ("lumbar_bending", _X), ("lumbar_rotation", _Y))),
    ("torso", "humerus"): ("shoulder", (("arm_flex", _Z), ("arm_add", _X), ("arm_rot", _Y))),
    ("humerus", "ulna"): ("elbow", (("elbow_flex", (0.22604696, 0.022269, 0.97386183)),)),
    ("ulna", "radius"): ("radioulnar", (("pro_sup", (0.05639803, 0.99840646, 0.001952)),)),
    ("radius", "hand"): ("wrist", (("wrist_flex", _Z), ("wrist_dev", _X))),
}
#: The pelvis's translations (free joint), canonical axes.
PELVIS_TRANSLATIONS = (("pelvis_tx", _X), ("pelvis_ty", _Y), ("pelvis_tz", _Z))
#: Bodies the skeleton needs from every model; the arm bodies come all or none.
LEG_BODIES = ("pelvis",) + tuple(f"{b}_{s}" for s in "rl" for b in ("femur", "tibia", "talus", "calcn", "toes")) + ("torso",)
ARM_BODIES = tuple(f"{b}_{s}" for s in "rl" for b in ("humerus", "ulna", "radius", "hand"))
#: A matched axis must lie within this angle of its canonical axis (deg).
MAX_AXIS_ANGLE_DEG = 45.0
#: Knee flexion range of walking (rad, gait2392 sign), over which a frozen knee translation's error is measured.
WALKING_KNEE_RAD = (-math.radians(75.0), 0.0)
#: Range given to a coordinate the model lacks (rad).
DEFAULT_RANGE_RAD = (-math.pi / 2, math.pi / 2)
SUPPORTED_JOINTS = ("CustomJoint", "PinJoint", "UniversalJoint", "WeldJoint")


def _mirror(axis) -> tuple[float, float, float]:
    """A rotation axis mirrored through the sagittal (x-y) plane: an axial vector keeps z, flips x, y."""
    return (-axis[0], -axis[1], axis[2])


def side_of(body: str) -> str:
    """A body's side suffix (r, l) or ""."""
    return body[-1] if body.endswith(("_r", "_l")) else ""


def base_of(body: str) -> str:
    """A body's name without its side suffix."""
    return body[:-2] if side_of(body) else body


def canonical(joint: tuple[str, str], side: str) -> list[tuple[str, np.ndarray]]:
    """The canonical coordinates of a joint (parent, child bases) on a side: names and unit axes."""
    out = []
    for base, axis in JOINTS[joint][1]:
        a = np.array(_mirror(axis) if side == "l" else axis, dtype=float)
        out.append((f"{base}_{side}" if side else base, a / np.linalg.norm(a)))
    return out
