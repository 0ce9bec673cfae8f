"""Imitation reward (DeepMimic form, Peng et al. 2018) as pure functions returning every term.

r = w_pose r_pose + w_vel r_vel + w_end r_end + w_com r_com - w_torque * (sum |tau| / sum limits)
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gaitpredict.config import NON_NEGATIVE, POSITIVE, checked
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.sim import reference
from gaitpredict.sim.simulator import heading_yaw

END_EFFECTORS = ("calcn_r", "calcn_l", "hand_r", "hand_l")
#: Phase samples of the cached reference features table.
FEATURE_SAMPLES = 256


@checked(w_pose=NON_NEGATIVE, w_vel=NON_NEGATIVE, w_end=NON_NEGATIVE, w_com=NON_NEGATIVE, w_torque=NON_NEGATIVE,
         scale_pose=POSITIVE, scale_vel=POSITIVE, scale_end=POSITIVE, scale_com=POSITIVE)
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
    """State features compared by the reward, for a batch of E poses."""

    joints: np.ndarray  # (E x 23) rad
    joint_vel: np.ndarray  # (E x 23) rad/s
    pelvis_up: np.ndarray  # (E x 3) pelvis y-axis, world
    end_effectors: np.ndarray  # (E x 4 x 3) m, relative to the pelvis, heading frame
    com: np.ndarray  # (E x 4) COM height (m) and COM velocity in the heading frame (m/s)

    def rows(self) -> np.ndarray:
        """The features flattened, (E x ROW)."""
        e = self.joints.shape[0]
        return np.concatenate([self.joints, self.joint_vel, self.pelvis_up, self.end_effectors.reshape(e, 12),
                               self.com], axis=1)

    @staticmethod
    def from_rows(r: np.ndarray) -> Features:
        return Features(r[:, 0:23], r[:, 23:46], r[:, 46:49], r[:, 49:61].reshape(-1, 4, 3), r[:, 61:65])


def end_effector_ids(model: mujoco.MjModel) -> np.ndarray:
    """Body ids of ``END_EFFECTORS``."""
    return np.array([model.body(n).id for n in END_EFFECTORS])


def _to_heading(c: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World vectors (E x ... x 3) in the heading frame (rotation by -yaw about y; c, s: (E,))."""
    c = c.reshape((-1,) + (1,) * (v.ndim - 2))
    s = s.reshape(c.shape)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([c * x - s * z, y, s * x + c * z], axis=-1)


def features(qpos: np.ndarray, qvel: np.ndarray, xpos: np.ndarray, xmat: np.ndarray, com: np.ndarray,
             ee_ids: np.ndarray) -> Features:
    """Features of E states from their MjData arrays, (E x ...) each: qpos, qvel, body positions,
    orientations and subtree centres of mass."""
    up = xmat[:, 1, 1::3]  # pelvis y-axis: column 1 of the row-major matrix
    yaw = heading_yaw(qpos)
    c, s = np.cos(yaw), np.sin(yaw)
    ee = _to_heading(c, s, xpos[:, ee_ids] - xpos[:, 1:2])
    com_v = _to_heading(c, s, qvel[:, 0:3])
    return Features(qpos[:, 7:], qvel[:, 6:], up, ee, np.concatenate([com[:, 1, 1:2], com_v], axis=1))


def terms(sim: Features, ref: Features, torque_sum: np.ndarray, torque_norm: float,
          cfg: RewardConfig) -> dict[str, np.ndarray]:
    """Every reward term by name, and the total, (E,) each."""
    up_err = 1.0 - np.einsum("ij,ij->i", sim.pelvis_up, ref.pelvis_up)  # ~ angle^2 / 2
    pose_err = np.sum((ref.joints - sim.joints) ** 2, axis=1) + 2.0 * up_err
    vel_err = np.sum((ref.joint_vel - sim.joint_vel) ** 2, axis=1)
    end_err = np.sum((ref.end_effectors - sim.end_effectors) ** 2, axis=(1, 2))
    dc = ref.com - sim.com
    com_err = dc[:, 0] ** 2 + 0.1 * np.sum(dc[:, 1:] ** 2, axis=1)
    t = {
        "pose": np.exp(-cfg.scale_pose * pose_err),
        "vel": np.exp(-cfg.scale_vel * vel_err),
        "end": np.exp(-cfg.scale_end * end_err),
        "com": np.exp(-cfg.scale_com * com_err),
        "torque": np.asarray(torque_sum, dtype=float) / torque_norm,
    }
    t["total"] = (cfg.w_pose * t["pose"] + cfg.w_vel * t["vel"] + cfg.w_end * t["end"] + cfg.w_com * t["com"]
                  - cfg.w_torque * t["torque"])
    return t


class ReferenceFeatures:
    """Reference features of a CurveSet tabulated over one cycle, interpolated at any phase."""

    def __init__(self, model: mujoco.MjModel, curves: CurveSet):
        data = mujoco.MjData(model)
        grid = np.arange(FEATURE_SAMPLES + 1) / FEATURE_SAMPLES
        qpos, qvel = reference.reference_qpos_qvel(model, curves, grid)
        rows = []
        ids = end_effector_ids(model)
        for k in range(grid.shape[0]):
            data.qpos[:], data.qvel[:] = qpos[k], qvel[k]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            rows.append(features(data.qpos[None], data.qvel[None], data.xpos[None], data.xmat[None],
                                 data.subtree_com[None], ids).rows()[0])
        self.table = np.array(rows)

    def at(self, phase: float) -> Features:
        return Features.from_rows(reference_rows([self], np.array([phase])))


def reference_rows(refs: list[ReferenceFeatures], phases: np.ndarray) -> np.ndarray:
    """Feature rows (E x 65, as ``Features.rows``) of E references, each interpolated at its phase."""
    s = (phases % 1.0) * FEATURE_SAMPLES
    i = np.minimum(s.astype(np.intp), FEATURE_SAMPLES - 1)
    t = (s - i)[:, None]
    pairs = np.stack([r.table[k:k + 2] for r, k in zip(refs, i.tolist())])
    return (1 - t) * pairs[:, 0] + t * pairs[:, 1]


def torque_norm(model: mujoco.MjModel) -> float:
    """Sum of the servos' torque limits (N m): the torque term's normaliser."""
    return float(np.sum(model.actuator_forcerange[:, 1]))

