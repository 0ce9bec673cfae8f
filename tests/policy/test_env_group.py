"""Environments of one simulator group step in one MuJoCo call with the results of stepping each
on its own."""

from dataclasses import replace

import numpy as np
import pytest

from gaitpredict.policy.collect import make_envs
from gaitpredict.policy.env import EnvConfig, ImitationEnv, step_envs
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim.group import SimulatorGroup
from gaitpredict.sim.simulator import Simulator


def test_group_steps_like_separate_environments(library):
    cfg = replace(EnvConfig(), variation_share=0.5)  # varied episodes edit their model (stops, torques, masses)
    grouped = make_envs("imitation", "1-8", cfg, 4)
    alone = [ImitationEnv(e.curves, cfg) for e in grouped]
    policy, rng = shipped_policy(), np.random.default_rng(1)
    obs = [np.stack([e.reset(seed=i)[0] for i, e in enumerate(envs)]) for envs in (grouped, alone)]
    np.testing.assert_array_equal(obs[0], obs[1])
    ended = 0
    for t in range(120):
        actions = policy(obs[0]) + 0.5 * rng.standard_normal((4, 23))
        if t == 30:
            actions[2] = np.nan  # diverges: that environment sits out the group's MuJoCo call
        g = step_envs(grouped, actions)
        s = [alone[i].step(actions[i]) for i in range(4)]
        np.testing.assert_array_equal(g[0], np.stack([x[0] for x in s]))
        np.testing.assert_array_equal(g[1], [x[1] for x in s])
        np.testing.assert_array_equal(g[2], [x[2] for x in s])
        assert g[5] == [x[4]["failure"] for x in s]
        obs = [g[0], g[0].copy()]
        for i in np.flatnonzero(g[2] | g[3]):
            ended += 1
            obs[0][i] = grouped[i].reset()[0]
            obs[1][i] = alone[i].reset()[0]
        np.testing.assert_array_equal(obs[0], obs[1])
    assert ended >= 2  # resets (and the diverged one) happened in the group


def test_group_needs_slot_order():
    group = SimulatorGroup(Simulator().cfg, 2)
    with pytest.raises(ValueError, match="row order"):
        group.advance(np.zeros((2, 23)), group.members[::-1])
    with pytest.raises(ValueError, match="row order"):  # a member of another group
        group.advance(np.zeros((1, 23)), SimulatorGroup(Simulator().cfg, 2).members[1:])
    with pytest.raises(ValueError, match="row order"):  # lone simulators are no group
        SimulatorGroup.of([Simulator(), Simulator()])
