"""Gymnasium environment ``gaitpredict/Imitation-v0``: learn SPD target corrections that keep the
skeleton walking like the reference cycles.

Observation: ``Simulator.observation`` (joint angles, speeds, error to the targets, pelvis height,
orientation and velocities in the heading frame, phase as sin/cos). Action: the correction of
every actuated joint's target, in [-1, 1] (scaled by ``SimConfig.max_correction_rad``). Each
episode draws a training cycle and a start phase at random (reference state initialisation) and
ends early on a fall or a leg collision.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import mujoco
import numpy as np

from gaitpredict.curves.curveset import CurveSet
from gaitpredict.policy import reward as R
from gaitpredict.sim.simulator import SimConfig, Simulator, heading_matrix


@dataclass(frozen=True)
class EnvConfig:
    """Episode settings."""

    sim: SimConfig = field(default_factory=SimConfig)
    reward: R.RewardConfig = field(default_factory=R.RewardConfig)
    #: Longest episode (s); about 9 gait cycles.
    episode_s: float = 10.0


class ImitationEnv(gym.Env):
    """One simulator tracking a random training cycle per episode."""

    metadata = {"render_modes": []}

    def __init__(self, curves: list[CurveSet] | None = None, cfg: EnvConfig = EnvConfig()):
        if curves is None:
            from gaitpredict.curves.curveset import default_library, select

            curves = select(default_library(), "1-8")
        self.cfg = cfg
        self.curves = curves
        self.sim = Simulator(cfg.sim)
        self.refs = [R.ReferenceFeatures(self.sim.model, c) for c in curves]
        self.torque_norm = R.torque_norm(self.sim.model)
        self.ee_ids = R.end_effector_ids(self.sim.model)
        n = self.sim.obs_size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (23,), np.float64)
        self._obs = np.empty(n)
        self.clip_index = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.clip_index = int(rng.integers(len(self.curves))) if not options or "clip" not in options else options["clip"]
        phase = float(rng.random()) if not options or "phase" not in options else options["phase"]
        self.sim.start(self.curves[self.clip_index], start_phase=phase, max_seconds=self.cfg.episode_s)
        return self.sim.observe(self._obs).copy(), {"clip": self.clip_index}

    def step(self, action):
        sim = self.sim
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        failure = sim.advance(self.cfg.sim.max_correction_rad * a)
        d = sim.data
        # mj_step leaves kinematics of the previous substep; recompute for this state's features.
        mujoco.mj_kinematics(sim.model, d)
        mujoco.mj_comPos(sim.model, d)
        f = R.features(d, heading_matrix(d.qpos[3:7]), self.ee_ids)
        t = R.terms(f, self.refs[self.clip_index].at(sim.phase), sim.last_torque_sum, self.torque_norm,
                    self.cfg.reward)
        terminated = failure in ("fall", "leg_collision", "diverged", "stalled")
        truncated = not terminated and sim.exhausted
        reward = 0.0 if terminated else t["total"]
        return sim.observe(self._obs).copy(), reward, terminated, truncated, {"terms": t, "failure": failure}


def register() -> None:
    if "gaitpredict/Imitation-v0" not in gym.registry:
        gym.register(id="gaitpredict/Imitation-v0", entry_point="gaitpredict.policy.env:ImitationEnv")


register()
