"""The observation kernel against a numpy formula of its own (rotation matrices), on states of a real run."""

import copy
import math

import mujoco
import numpy as np
import pytest

from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim.simulator import Simulator


def observation_numpy(d: mujoco.MjData, ref_q, phase, ref_pelvis):
    R9 = np.empty(9)
    mujoco.mju_quat2Mat(R9, d.qpos[3:7])
    yaw = math.atan2(-R9[6], R9[0])  # forward axis: first column
    c, s = math.cos(yaw), math.sin(yaw)
    H = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # world -> heading frame
    R = d.xmat[1].reshape(3, 3)
    q = d.qpos[7:]
    up = H @ R[:, 1]
    o = np.concatenate([q, 0.1 * d.qvel[6:], ref_q - q, [d.qpos[1]], up, H @ d.qvel[0:3], 0.2 * (R @ d.qvel[3:6]),
                        [math.sin(2 * math.pi * phase), math.cos(2 * math.pi * phase)]])
    tail = np.zeros(4) if ref_pelvis is None else np.concatenate([ref_pelvis[0:3] - up, [ref_pelvis[3] - d.qpos[1]]])
    return np.concatenate([o, tail])


@pytest.mark.parametrize("start_phase", [0.0, 0.6])
def test_observation_matches_numpy(library, start_phase):
    """Against an MjData stepped alongside by mj_step with the same servo targets (each correction
    ramped over its interval from the last one): the same states to the bit, and the observation of
    each from the numpy formula."""
    sim, policy = Simulator(), shipped_policy()
    sim.start(library[2], start_phase=start_phase, max_seconds=5.0)
    d = copy.deepcopy(sim.data)  # the start state, as the run's reset left it
    mujoco.mj_forward(sim.model, d)
    checked, held = 0, np.zeros(23)
    while not sim.exhausted and checked < 150:
        i = sim.steps
        o = sim.observe()
        expected = observation_numpy(d, sim.targets[i], float(sim.phases[i]) % 1.0, sim.ref_pelvis[i // 16])
        np.testing.assert_allclose(o, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sim.observation(sim.targets[i], 0.25)[81:], 0.0)  # no reference pelvis
        correction = 0.5 * np.clip(policy(o), -1, 1)
        sim.advance(correction)
        for k in range(16):
            d.ctrl[:] = sim.targets[i + k] + correction + (15 - k) / 16 * (held - correction)
            mujoco.mj_step(sim.model, d)
        held = correction
        np.testing.assert_array_equal(sim.qpos_log[sim.steps - 1], d.qpos)
        checked += 1
    assert checked == 150 and not sim.failure  # a walk, so the states are varied (turns, swings)


def test_observation_rejects_bad_buffers():
    sim = Simulator()
    with pytest.raises(ValueError, match="ref_q: expected 23 values"):
        sim.observation(np.zeros(22), 0.0)
    with pytest.raises(TypeError, match="out: expected a C-contiguous writable array"):
        sim.observation(np.zeros(23), 0.0, out=np.zeros(170)[::2])


def test_observation_rows_rejects_mismatched_rows():
    from gaitpredict import kernels

    state, xmat = np.zeros((4, 267)), np.zeros((4, 21, 9))
    args = (np.zeros((4, 23)), np.zeros(4), np.zeros((4, 4)), np.zeros((4, 85)))
    kernels.observation_rows(state, 1, 31, xmat, *args)  # well formed
    with pytest.raises(ValueError, match="do not match"):
        kernels.observation_rows(np.zeros((4, 40)), 1, 31, xmat, *args)  # qvel beyond the row
    with pytest.raises(ValueError, match="do not match"):
        kernels.observation_rows(state, 1, 31, xmat[:3], *args)
    with pytest.raises(ValueError, match="ref_q: expected 92 values"):
        kernels.observation_rows(state, 1, 31, xmat, np.zeros((3, 23)), *args[1:])
