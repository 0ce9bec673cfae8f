"""A one-joint toy through the same plumbing as the gait policy: a pendulum whose PD servo tracks
a moving target it cannot see; the policy must learn the correction (= the target) from the phase.

Used by the tests to show that PPO training actually learns: a zero correction scores about 0.37
per step, a perfect one about 1.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np

PENDULUM = """<mujoco><option timestep="0.01"/><worldbody><body><joint name="hinge" type="hinge" axis="0 1 0"
damping="0.1"/><geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.05" mass="1"/></body></worldbody>
<actuator><position joint="hinge" kp="20" kv="2"/></actuator></mujoco>"""


class ToyTrackingEnv(gym.Env):
    """Observation: angle, speed, sin/cos of phase. Action: servo target in [-1, 1] rad."""

    def __init__(self, curves=None, cfg=None):
        self.model = mujoco.MjModel.from_xml_string(PENDULUM)
        self.data = mujoco.MjData(self.model)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float64)
        self.t = 0

    def _target(self, t: int) -> float:
        return 0.6 * math.sin(2 * math.pi * t / 40)

    def _obs(self):
        ph = 2 * math.pi * self.t / 40
        return np.array([self.data.qpos[0], 0.1 * self.data.qvel[0], math.sin(ph), math.cos(ph)])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.t = int(self.np_random.integers(40))
        self.data.qpos[0] = self._target(self.t)
        return self._obs(), {}

    def step(self, action):
        self.data.ctrl[0] = float(np.clip(action[0], -1, 1))
        for _ in range(5):
            mujoco.mj_step(self.model, self.data)
        self.t += 1
        err = self.data.qpos[0] - self._target(self.t)
        reward = math.exp(-10 * err * err)
        return self._obs(), reward, False, self.t % 200 == 0, {}
