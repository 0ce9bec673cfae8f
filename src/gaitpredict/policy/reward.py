"""Imitation reward (DeepMimic form, Peng et al. 2018) as pure functions returning every term.

r = w_pose r_pose + w_vel r_vel + w_end r_end + w_com r_com - w_torque * (sum |tau| / sum limits)
    + w_contact r_contact - w_grf excess - w_flight flight - w_bounce bounce + w_grf_shape r_grf_shape

and four terms that human walking needs and kinematics alone do not give (``contact_terms``):
``r_contact``, the share of feet whose contact state at the end of the control interval matches the
measured stance phases (right foot on the ground where the measured vertical GRF of the C0 cycles
exceeds the contact threshold, the left half a cycle later); ``excess``, by how many body weights
the interval's largest vertical GRF of either foot exceeds ``grf_limit_bw`` (at most 1); ``flight``,
1 when both feet were off the ground at any physics step of the interval; ``bounce``, the contact
changes of each foot in the interval (from its state at the end of the previous one) beyond one,
summed over the feet: a foot that touches down once per stride changes at most once an interval;
``r_grf_shape = exp(-scale_grf_shape * mean (g - g_ref)^2)``, the vertical GRF of both feet (BW)
at every physics step of the interval against the measured mean curve at the interval's end
phase (the right foot's curve, the left's half a cycle later): a heel that lands softly and loads
over the first tenth of the cycle as people's do, instead of a landing impact.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gaitpredict.config import NON_NEGATIVE, POSITIVE, checked
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.sim import reference
from gaitpredict.sim.rollout import heading_yaw

END_EFFECTORS = ("calcn_r", "calcn_l", "hand_r", "hand_l")
#: Phase samples of the cached reference features table.
FEATURE_SAMPLES = 256


@checked(w_pose=NON_NEGATIVE, w_vel=NON_NEGATIVE, w_end=NON_NEGATIVE, w_com=NON_NEGATIVE, w_torque=NON_NEGATIVE,
         scale_pose=POSITIVE, scale_vel=POSITIVE, scale_end=POSITIVE, scale_com=POSITIVE, w_contact=NON_NEGATIVE,
         w_grf=NON_NEGATIVE, w_flight=NON_NEGATIVE, w_bounce=NON_NEGATIVE, grf_limit_bw=POSITIVE,
         w_grf_shape=NON_NEGATIVE, scale_grf_shape=POSITIVE)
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
    w_contact: float = 0.1
    w_grf: float = 0.2
    w_flight: float = 0.2
    w_bounce: float = 0.1
    grf_limit_bw: float = 1.2
    w_grf_shape: float = 0.0
    scale_grf_shape: float = 4.0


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


class StancePhases:
    """Where each foot of the measured C0 walks is on the ground, by phase (``SAMPLES`` bins)."""

    SAMPLES = 200

    def __init__(self, threshold_bw: float, subject: str = "built-in"):
        from gaitpredict.sim import realism

        # a subject without measured GRF takes the C0 cycles' stance phases
        g = realism.measured_grf_bw(subject)
        g = realism.measured_grf_bw() if g is None else g
        x = np.linspace(0.0, 1.0, g.shape[0])
        right = np.interp((np.arange(self.SAMPLES) + 0.5) / self.SAMPLES, x, g)
        self.grf = np.stack([right, np.roll(right, self.SAMPLES // 2)], axis=1)
        self.table = self.grf > threshold_bw

    def _bins(self, phases: np.ndarray) -> np.ndarray:
        return ((np.asarray(phases) % 1.0) * self.SAMPLES).astype(np.intp) % self.SAMPLES

    def at(self, phases: np.ndarray) -> np.ndarray:
        """(E x 2) booleans: right and left foot in stance at each phase."""
        return self.table[self._bins(phases)]

    def grf_at(self, phases: np.ndarray) -> np.ndarray:
        """(E x 2) the measured mean vertical GRF (BW) of the right and left foot at each phase."""
        return self.grf[self._bins(phases)]


def contact_terms(grf_bw: np.ndarray, threshold_bw: float, stance: np.ndarray, before: np.ndarray,
                  cfg: RewardConfig, grf_ref_bw: np.ndarray) -> dict[str, np.ndarray]:
    """The contact terms (module docstring) from each environment's vertical GRF of both feet at
    every physics step of the interval, (E x steps x 2) in body weights, the measured stance state
    at its end, (E x 2), each foot's contact state at the end of the previous interval, (E x 2), and
    the measured vertical GRF at its end, (E x 2)."""
    on = grf_bw > threshold_bw
    changes = np.sum(np.diff(np.concatenate([before[:, None, :], on], axis=1), axis=1) != 0, axis=1)
    t = {"contact": np.mean(on[:, -1, :] == stance, axis=1),
         "grf_excess": np.clip(grf_bw.max(axis=(1, 2)) - cfg.grf_limit_bw, 0.0, 1.0),
         "flight": np.any(~on[:, :, 0] & ~on[:, :, 1], axis=1).astype(float),
         "bounce": np.maximum(changes - 1, 0).sum(axis=1).astype(float)}
    t["total"] = (cfg.w_contact * t["contact"] - cfg.w_grf * t["grf_excess"] - cfg.w_flight * t["flight"]
                  - cfg.w_bounce * t["bounce"])
    if cfg.w_grf_shape > 0:
        t["grf_shape"] = np.exp(-cfg.scale_grf_shape * np.mean((grf_bw - grf_ref_bw[:, None, :]) ** 2, axis=(1, 2)))
        t["total"] = t["total"] + cfg.w_grf_shape * t["grf_shape"]
    return t


class ReferenceFeatures:
    """Reference features of a CurveSet tabulated over one cycle, interpolated at any phase."""

    def __init__(self, model: mujoco.MjModel, curves: CurveSet):
        data = mujoco.MjData(model)
        grid = np.arange(FEATURE_SAMPLES + 1) / FEATURE_SAMPLES
        qpos, qvel = reference.reference_qpos_qvel(model, curves, grid)
        ids = end_effector_ids(model)
        n = grid.shape[0]
        xpos, xmat, com = np.empty((n, model.nbody, 3)), np.empty((n, model.nbody, 9)), np.empty((n, model.nbody, 3))
        for k in range(n):
            data.qpos[:], data.qvel[:] = qpos[k], qvel[k]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            xpos[k], xmat[k], com[k] = data.xpos, data.xmat, data.subtree_com
        self.table = features(qpos, qvel, xpos, xmat, com, ids).rows()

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

