"""The arithmetic of PPO: generalised advantages (episode ends, truncation bootstrap) and the
running observation statistics, against hand-worked examples and numpy."""

from types import SimpleNamespace

import numpy as np
import pytest

from gaitpredict.policy.collect import Rollouts
from gaitpredict.policy.networks import RunningNorm, gae
from gaitpredict.policy.ppo import Trainer


def test_gae_hand_worked_with_an_episode_end():
    gamma, lam = 0.9, 0.5  # gamma * lam = 0.45
    rew = np.array([[1.0, 1.0], [2.0, -1.0], [3.0, 2.0]])
    val = np.array([[0.5, 1.0], [1.0, 2.0], [1.5, 0.5]])
    last_val = np.array([2.0, 4.0])
    done = np.array([[False, False], [False, True], [False, False]])
    adv = gae(rew, val, last_val, done, gamma, lam)
    # environment 0, no episode end: TD errors
    #   t2: 3 + 0.9 * 2.0 - 1.5 = 3.3;  t1: 2 + 0.9 * 1.5 - 1.0 = 2.35;  t0: 1 + 0.9 * 1.0 - 0.5 = 1.4
    #   A2 = 3.3;  A1 = 2.35 + 0.45 * 3.3 = 3.835;  A0 = 1.4 + 0.45 * 3.835 = 3.12575
    # environment 1, its episode ends at t1 (t2 starts a new one, bootstrapped by last_val):
    #   t2: 2 + 0.9 * 4 - 0.5 = 5.1;  t1: -1 - 2 = -3 (no next value, nothing carried back from t2)
    #   t0: 1 + 0.9 * 2 - 1 = 1.8, A0 = 1.8 + 0.45 * (-3) = 0.45
    expected = np.array([[3.12575, 0.45], [3.835, -3.0], [3.3, 5.1]])
    np.testing.assert_allclose(adv, expected, rtol=1e-12)
    assert adv.shape == rew.shape


def test_gae_limits_are_td_error_and_discounted_return():
    rng = np.random.default_rng(0)
    T, n, gamma = 7, 3, 0.95
    rew, val, last_val = rng.normal(size=(T, n)), rng.normal(size=(T, n)), rng.normal(size=n)
    done = np.zeros((T, n), bool)
    done[2, 1] = done[5, 2] = True
    nxt = np.concatenate([val[1:], last_val[None]]) * ~done
    # lambda 0: one-step TD errors
    np.testing.assert_allclose(gae(rew, val, last_val, done, gamma, 0.0), rew + gamma * nxt - val, atol=1e-12)
    # lambda 1: advantage + value is the discounted return to the episode's end (or the bootstrap)
    ret = np.zeros((T, n))
    for i in range(n):
        for t in range(T):
            g, k = 0.0, t
            while True:
                g += gamma ** (k - t) * rew[k, i]
                if done[k, i]:
                    break
                if k == T - 1:
                    g += gamma ** (T - t) * last_val[i]
                    break
                k += 1
            ret[t, i] = g
    np.testing.assert_allclose(gae(rew, val, last_val, done, gamma, 1.0) + val, ret, atol=1e-12)


def test_truncated_episode_is_bootstrapped_with_its_last_state():
    torch = pytest.importorskip("torch")
    gamma, lam = 0.9, 0.5
    T, n = 3, 2
    batch = Rollouts(T, n, 2, 1)
    batch.obs[:] = np.arange(T * n * 2, dtype=np.float32).reshape(T, n, 2) / 10  # value: the sum
    batch.last_obs[:] = [[1.0, 1.0], [0.5, 0.0]]
    batch.rew[:] = [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]
    batch.done[1, 0] = True  # environment 0's episode is cut off by the time limit at t1
    batch.truncated = [(1, 0)]
    batch.truncated_obs = [np.array([3.0, 2.0], np.float32)]  # the state it was cut off in: value 5
    fake = SimpleNamespace(torch=torch, cfg=SimpleNamespace(gamma=gamma), critic=lambda x: x.sum(1, keepdim=True))
    val, last_val, rew = Trainer._values(fake, batch)
    np.testing.assert_allclose(val, batch.obs.sum(-1), rtol=1e-6)
    np.testing.assert_allclose(last_val, [2.0, 0.5], rtol=1e-6)
    expected_rew = batch.rew.copy()
    expected_rew[1, 0] += gamma * 5.0  # only the truncated step, by gamma x V(cut-off state)
    np.testing.assert_allclose(rew, expected_rew, rtol=1e-6)
    adv = gae(rew, val, last_val, batch.done, gamma, lam)
    # environment 0, values V(t) = obs sums 0.1, 0.9, 1.7 (rows of 2 from 0.0, 0.4, 0.8 by 0.1):
    #   t1: 1 + 0.9 * 5 - 0.9 = 4.6 (bootstrapped by the cut-off state, not by t2's new episode)
    #   t0: 1 + 0.9 * 0.9 - 0.1 = 1.71, A0 = 1.71 + 0.45 * 4.6 = 3.78
    assert adv[1, 0] == pytest.approx(4.6, abs=1e-6)
    assert adv[0, 0] == pytest.approx(3.78, abs=1e-6)
    # t2 (new episode) ends the batch: 1 + 0.9 * last_val 2.0 - 1.7 = 1.1
    assert adv[2, 0] == pytest.approx(1.1, abs=1e-6)


def test_running_norm_matches_numpy_over_several_updates():
    rng = np.random.default_rng(5)
    norm = RunningNorm(3)
    seen = []
    for size in (50, 1, 7, 200, 3):
        x = rng.normal([3.0, -1.0, 0.0], [2.0, 0.1, 5.0], size=(size, 3))
        norm.update(x)
        seen.append(x)
        allx = np.concatenate(seen)
        w = 1e-4  # the prior: a pseudo-sample of weight 1e-4, mean 0, variance 1
        assert norm.count == pytest.approx(len(allx) + w, rel=1e-12)
        mean = allx.sum(0) / (len(allx) + w)
        var = (((allx - mean) ** 2).sum(0) + w * (1.0 + mean**2)) / (len(allx) + w)
        np.testing.assert_allclose(norm.mean, mean, rtol=1e-10)
        np.testing.assert_allclose(norm.var, var, rtol=1e-9)
        # ... which is numpy's statistics of the observations, up to the prior's weight
        np.testing.assert_allclose(norm.mean, allx.mean(0), atol=1e-4 * 10 / len(allx))
        np.testing.assert_allclose(norm.var, allx.var(0), rtol=1e-6, atol=1e-4 * 10 / len(allx))
    np.testing.assert_allclose(norm.std, np.sqrt(norm.var) + 1e-6, rtol=1e-15)
    # the same observations in one batch give the same statistics (Chan's update is exact)
    once = RunningNorm(3)
    once.update(np.concatenate(seen))
    np.testing.assert_allclose(once.mean, norm.mean, rtol=1e-12)
    np.testing.assert_allclose(once.var, norm.var, rtol=1e-10)


def test_running_norm_starts_neutral():
    norm = RunningNorm(4)
    np.testing.assert_array_equal(norm.mean, np.zeros(4))
    np.testing.assert_allclose(norm.std, np.ones(4), atol=1e-5)  # an untrained policy sees raw observations


def _update_problem(seed: int = 0):
    """A tiny actor and critic, a batch (T x n) whose advantages favour actions above the mean."""
    import torch

    from gaitpredict.policy.networks import torch_mlp

    torch.manual_seed(seed)
    actor, critic = torch_mlp(torch, (3, 8, 2), 0.01), torch_mlp(torch, (3, 8, 1), 1.0)
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=1e-2)
    rng = np.random.default_rng(seed)
    T, n = 16, 4
    obs = rng.normal(size=(T, n, 3)).astype(np.float32)
    act = rng.normal(size=(T, n, 2))
    batch = SimpleNamespace(obs=obs, act=act, logp=-0.5 * ((act / 0.5) ** 2).sum(-1))
    adv = act.sum(-1)  # reward the actions with a large sum
    ret = adv + 1.0
    cfg = SimpleNamespace(epochs=3, minibatch=16, clip=0.2, value_coef=0.5, max_grad_norm=1.0)
    return torch, actor, critic, opt, batch, adv, ret, cfg


def test_the_ppo_update_moves_the_actor_toward_the_advantaged_actions_and_is_deterministic():
    from gaitpredict.policy.networks import ppo_update

    torch, actor, critic, opt, batch, adv, ret, cfg = _update_problem()
    x = torch.as_tensor(batch.obs.reshape(-1, 3))
    before = actor(x).sum(-1).mean().item()
    losses = ppo_update(torch, actor, critic, opt, batch, adv, ret, 0.5, cfg, np.random.default_rng(1))
    assert set(losses) == {"policy", "value", "approx_kl", "clipfrac"} and all(np.isfinite(list(losses.values())))
    assert actor(x).sum(-1).mean().item() > before + 1e-3  # the mean action moved toward larger sums
    again = _update_problem()
    losses2 = ppo_update(again[0], *again[1:5], again[5], again[6], 0.5, again[7], np.random.default_rng(1))
    assert losses == losses2  # the same inputs, the same update (a pure function of them)
    for p, q in zip(actor.parameters(), again[1].parameters()):
        assert torch.equal(p, q)


def test_a_non_finite_batch_stops_the_update_before_a_step():
    from gaitpredict.policy.networks import ppo_update

    torch, actor, critic, opt, batch, adv, ret, cfg = _update_problem()
    ret = np.full_like(ret, np.nan)  # every minibatch's value loss is NaN: the first one stops it
    saved = [p.detach().clone() for p in actor.parameters()]
    with pytest.raises(FloatingPointError, match="non-finite loss"):
        ppo_update(torch, actor, critic, opt, batch, adv, ret, 0.5, cfg, np.random.default_rng(1))
    assert all(torch.equal(p, q) for p, q in zip(actor.parameters(), saved))
