"""Coordinate names (gait2392 / OpenSim conventions) and their mapping to the model's joints.

Angles are radians inside the package and degrees at the edges (files, plots, reports).
Translations are metres.
"""

from __future__ import annotations

PELVIS = (
    "pelvis_tilt",
    "pelvis_list",
    "pelvis_rotation",
    "pelvis_tx",
    "pelvis_ty",
    "pelvis_tz",
)
LEG = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle", "subtalar_angle")
LUMBAR = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")
ARM = ("arm_flex", "arm_add", "arm_rot", "elbow_flex")

#: The 29 degrees of freedom of the model, in qpos order of the actuated joints after the root.
COORDINATES: tuple[str, ...] = (
    PELVIS
    + tuple(f"{c}_r" for c in LEG)
    + tuple(f"{c}_l" for c in LEG)
    + LUMBAR
    + tuple(f"{c}_r" for c in ARM)
    + tuple(f"{c}_l" for c in ARM)
)
#: Coordinates driven by a servo-motor (every non-root DOF): 23.
ACTUATED: tuple[str, ...] = COORDINATES[6:]
TRANSLATIONS = frozenset({"pelvis_tx", "pelvis_ty", "pelvis_tz"})
ANGLES = frozenset(COORDINATES) - TRANSLATIONS

#: Right-only column names as in Falisse et al. ExperimentalData.mat (legs and arms unsuffixed).
UNSUFFIXED = LEG + ARM

#: gait2392 coordinates a file may carry that this model does not have (welded joints); accepted
#: by the readers and dropped with a note.
IGNORED = frozenset(
    {
        "mtp_angle_r", "mtp_angle_l", "pro_sup_r", "pro_sup_l",
        "wrist_flex_r", "wrist_flex_l", "wrist_dev_r", "wrist_dev_l",
    }
)

#: Coordinates of other model families that another coordinate drives through a constraint
#: (Rajagopal 2015 and the models derived from it: the patella's ``knee_angle_*_beta``). Accepted
#: by the readers and dropped with a note: the model has no patella.
COUPLED = frozenset({"knee_angle_r_beta", "knee_angle_l_beta"})

#: Coordinates a file may lack because its model has no arms or no lumbar joint (gait2392 as used in
#: OpenSim's gait tutorial, gait2354, leg-only models); filled from the built-in library's mean cycle.
FILLABLE = frozenset(LUMBAR) | frozenset(f"{c}_{s}" for c in ARM for s in "rl")

#: Every coordinate name a reader accepts.
KNOWN = frozenset(COORDINATES) | frozenset(UNSUFFIXED) | IGNORED | COUPLED


def index(name: str) -> int:
    """Position of a model coordinate in COORDINATES."""
    return COORDINATES.index(name)


def side_swapped(name: str) -> str:
    """The same coordinate on the other side (``hip_flexion_r`` -> ``hip_flexion_l``)."""
    if name.endswith("_r"):
        return name[:-2] + "_l"
    if name.endswith("_l"):
        return name[:-2] + "_r"
    return name


#: Coordinates of the pelvis and trunk whose sign flips when the gait is mirrored left-right
#: (rotation about the forward or vertical axis, or a lateral translation). gait2392 left-leg and
#: left-arm joint axes are already mirrored, so leg and arm angles keep their sign.
MIRROR_SIGN_FLIP = frozenset(
    {"pelvis_list", "pelvis_rotation", "pelvis_tz", "lumbar_bending", "lumbar_rotation"}
)
