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
    coordinates = curves.targets(np.concatenate([phase, phase - h, phase + h]))  # one call: row by row
    qpos, qa, qb = np.split(skeleton.qpos_from_coordinates(coordinates), 3)
    return qpos, skeleton.qvel_from_qpos(model, qa, qb, 2 * _FD_S)


def pelvis_up_heading(euler_zxy: np.ndarray) -> np.ndarray:
    """Pelvis up-axis (n x 3) in the pelvis heading frame, from (tilt, list, rotation) (n x 3), rad.

    Closed form of R = Rz(tilt) Rx(list) Ry(rotation) (intrinsic ZXY, as the pelvis quaternion):
    up = R e_y, heading yaw from the forward axis R e_x (as ``simulator.heading_yaw``)."""
    e = np.atleast_2d(euler_zxy)
    ct, st = np.cos(e[:, 0]), np.sin(e[:, 0])
    cl, sl = np.cos(e[:, 1]), np.sin(e[:, 1])
    cr, sr = np.cos(e[:, 2]), np.sin(e[:, 2])
    up_x, up_y, up_z = -st * cl, ct * cl, sl
    yaw = np.arctan2(cl * sr, ct * cr - st * sl * sr)
    c, s = np.cos(yaw), np.sin(yaw)
    # world -> heading: rotate by -yaw about y
    return np.stack([c * up_x - s * up_z, up_y, s * up_x + c * up_z], axis=1)
