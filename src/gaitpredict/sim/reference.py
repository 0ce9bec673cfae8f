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


def joint_targets(curves: CurveSet, phase: np.ndarray) -> np.ndarray:
    """SPD targets of the 23 actuated joints (n x 23), rad, at unwrapped ``phase`` (n,)."""
    return curves.targets(np.asarray(phase, dtype=float))[:, 6:]
