"""Imitation reward (DeepMimic form, Peng et al. 2018) as pure functions returning every term.

r = w_pose r_pose + w_vel r_vel + w_end r_end + w_com r_com - w_torque * (sum |tau| / sum limits)
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gaitpredict.curves.curveset import CurveSet
from gaitpredict.sim import reference

END_EFFECTORS = ("calcn_r", "calcn_l", "hand_r", "hand_l")
#: Phase samples of the cached reference features table.
FEATURE_SAMPLES = 256


@dataclass(frozen=True)
class RewardConfig:
    """Weights and scales of the imitation reward (defaults: DeepMimic's)."""

    w_pose: float = 0.65
    w_vel: float = 0.1
    w_end: float = 0.15
    w_com: float = 0.1
    w_torque: float = 0.05
    scale_pose: float = 2.0
    scale_vel: float = 0.1
    scale_end: float = 40.0
    scale_com: float = 10.0


@dataclass(frozen=True)
class Features:
    """State features compared by the reward (one pose)."""

    joints: np.ndarray  # (23,) rad
    joint_vel: np.ndarray  # (23,) rad/s
    pelvis_up: np.ndarray  # (3,) pelvis y-axis, world
    end_effectors: np.ndarray  # (4 x 3) m, relative to the pelvis, heading frame
    com: np.ndarray  # (4,) COM height (m) and COM velocity in the heading frame (m/s)


def end_effector_ids(model: mujoco.MjModel) -> np.ndarray:
    """Body ids of ``END_EFFECTORS``."""
    return np.array([model.body(n).id for n in END_EFFECTORS])


def features(data: mujoco.MjData, heading: np.ndarray, ee_ids: np.ndarray) -> Features:
    """Features of the current state; ``data`` must have kinematics and COM computed."""
    ee = (data.xpos[ee_ids] - data.xpos[1]) @ heading.T
    com = data.subtree_com[1]
    com_v = heading @ data.qvel[0:3]
    return Features(data.qpos[7:].copy(), data.qvel[6:].copy(), data.xmat[1].reshape(3, 3)[:, 1].copy(), ee,
                    np.array([com[1], com_v[0], com_v[1], com_v[2]]))


def terms(sim: Features, ref: Features, torque_sum: float, torque_norm: float, cfg: RewardConfig) -> dict[str, float]:
    """Every reward term by name, and the total."""
    up_err = 1.0 - float(np.dot(sim.pelvis_up, ref.pelvis_up))  # ~ angle^2 / 2
    pose_err = float(np.sum((ref.joints - sim.joints) ** 2)) + 2.0 * up_err
    vel_err = float(np.sum((ref.joint_vel - sim.joint_vel) ** 2))
    end_err = float(np.sum((ref.end_effectors - sim.end_effectors) ** 2))
    dc = ref.com - sim.com
    com_err = float(dc[0] ** 2 + 0.1 * np.sum(dc[1:] ** 2))
    t = {
        "pose": float(np.exp(-cfg.scale_pose * pose_err)),
        "vel": float(np.exp(-cfg.scale_vel * vel_err)),
        "end": float(np.exp(-cfg.scale_end * end_err)),
        "com": float(np.exp(-cfg.scale_com * com_err)),
        "torque": torque_sum / torque_norm,
    }
    t["total"] = (cfg.w_pose * t["pose"] + cfg.w_vel * t["vel"] + cfg.w_end * t["end"] + cfg.w_com * t["com"]
                  - cfg.w_torque * t["torque"])
    return t


class ReferenceFeatures:
    """Reference features of a CurveSet tabulated over one cycle, interpolated at any phase."""

    def __init__(self, model: mujoco.MjModel, curves: CurveSet):
        from gaitpredict.sim.simulator import heading_matrix

        data = mujoco.MjData(model)
        grid = np.arange(FEATURE_SAMPLES + 1) / FEATURE_SAMPLES
        qpos, qvel = reference.reference_qpos_qvel(model, curves, grid)
        rows = []
        ids = end_effector_ids(model)
        for k in range(grid.shape[0]):
            data.qpos[:], data.qvel[:] = qpos[k], qvel[k]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            f = features(data, heading_matrix(data.qpos[3:7]), ids)
            rows.append(np.concatenate([f.joints, f.joint_vel, f.pelvis_up, f.end_effectors.ravel(), f.com]))
        self.table = np.array(rows)

    def at(self, phase: float) -> Features:
        s = (phase % 1.0) * FEATURE_SAMPLES
        i = min(int(s), FEATURE_SAMPLES - 1)
        t = s - i
        r = (1 - t) * self.table[i] + t * self.table[i + 1]
        return Features(r[0:23], r[23:46], r[46:49], r[49:61].reshape(4, 3), r[61:65])


def torque_norm(model: mujoco.MjModel) -> float:
    """Sum of the servos' torque limits (N m): the torque term's normaliser."""
    return float(np.sum(model.actuator_forcerange[:, 1]))

