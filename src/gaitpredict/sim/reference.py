"""Reference states from a ``CurveSet``: model coordinates, MuJoCo qpos/qvel, joint targets."""

from __future__ import annotations

import mujoco
import numpy as np

from gaitpredict.curves.curveset import CurveSet
from gaitpredict.model import skeleton

#: Half-width (s) of the central difference used for reference velocities of the free joint.
_FD_S = 1e-4


def reference_qpos_qvel(model: mujoco.MjModel, curves: CurveSet, phase: np.ndarray):
    """Reference qpos (n x nq) and qvel (n x nv) at unwrapped ``phase`` (n,).

    Velocities are central differences (MuJoCo's ``mj_differentiatePos``) of the same curves the
    servos track, so the initial state matches the targets."""
    phase = np.atleast_1d(np.asarray(phase, dtype=float))
    h = _FD_S / curves.stride_time_s
    qpos = skeleton.qpos_from_coordinates(curves.targets(phase))
    qa = skeleton.qpos_from_coordinates(curves.targets(phase - h))
    qb = skeleton.qpos_from_coordinates(curves.targets(phase + h))
    return qpos, skeleton.qvel_from_qpos(model, qa, qb, 2 * _FD_S)


def pelvis_up_heading(euler_zxy: np.ndarray) -> np.ndarray:
    """Pelvis up-axis (n x 3) in the pelvis heading frame, from (tilt, list, rotation) (n x 3), rad."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("ZXY", euler_zxy).as_matrix()
    yaw = np.arctan2(-R[:, 2, 0], R[:, 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    up = R[:, :, 1]
    # world -> heading: rotate by -yaw about y (as simulator.heading_matrix)
    return np.stack([c * up[:, 0] - s * up[:, 2], up[:, 1], s * up[:, 0] + c * up[:, 2]], axis=1)
