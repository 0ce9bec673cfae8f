import gymnasium as gym
import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.errors import GaitError
from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.policy.ppo import PPOConfig, Trainer
from gaitpredict.policy.toy import ToyTrackingEnv


def test_env_registered_and_steps(library):
    env = gym.make("gaitpredict/Imitation-v0", curves=library[:2])
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape and info["clip"] in (0, 1)
    obs, r, term, trunc, info = env.step(np.zeros(23))
    assert set(info["terms"]) == {"pose", "vel", "end", "com", "torque", "total"}
    assert 0.0 < r <= 1.0 and not trunc


def test_env_reference_state_initialisation_is_on_reference(library):
    from gaitpredict.policy.env import ImitationEnv

    env = ImitationEnv(library[:1])
    env.reset(seed=0, options={"phase": 0.3, "clip": 0})
    ref = env.refs[0].at(0.3)
    np.testing.assert_allclose(env.sim.data.qpos[7:], ref.joints[0], atol=1e-3)


def _toy_return(policy, seed=3):
    e = ToyTrackingEnv()
    o, _ = e.reset(seed=seed)
    total = 0.0
    for _ in range(200):
        o, r, *_ = e.step(policy(o))
        total += r
    return total / 200


def test_ppo_learns_toy_and_resumes(tmp_path):
    cfg = PPOConfig(task="toy", total_steps=30_720, n_workers=1, envs_per_worker=8, rollout_steps=128, minibatch=256,
                    hidden=(32, 32), log_std_init=-0.7, log_std_final=-1.5, learning_rate=1e-3, gamma=0.9,
                    checkpoint_every_s=0.0)
    run = tmp_path / "toy"
    Trainer(cfg, run, progress=False).train()
    half = NumpyPolicy.load(run / "policy.npz")
    assert half.meta["samples"] == 30_720
    # resume continues from the checkpoint to the larger budget
    from dataclasses import replace

    Trainer(replace(cfg, total_steps=61_440), run, progress=False).train(resume=True)
    policy = NumpyPolicy.load(run / "policy.npz")
    assert policy.meta["samples"] == 61_440
    zero = _toy_return(lambda o: np.zeros(1))
    learned = _toy_return(policy)
    assert zero < 0.45 and learned > 0.9
    lines = (run / "metrics.csv").read_text().splitlines()
    assert lines[0].startswith("steps,iteration") and len(lines) == 1 + 60


def test_policy_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    p = NumpyPolicy(rng.normal(size=5), rng.uniform(1, 2, 5), (rng.normal(size=(5, 4)), rng.normal(size=(4, 2))),
                    (rng.normal(size=4), rng.normal(size=2)), {"a": 1})
    p.save(tmp_path / "p.npz")
    q = NumpyPolicy.load(tmp_path / "p.npz")
    x = rng.normal(size=5)
    np.testing.assert_allclose(q(x), p(x), rtol=1e-5, atol=1e-5)  # weights stored as float32
    assert q.meta == {"a": 1}


@pytest.mark.slow
def test_shipped_policy_walks_the_training_cycles():
    from gaitpredict.policy.evaluation import evaluate_policy
    from gaitpredict.policy.mlp import shipped_policy

    table = evaluate_policy(shipped_policy(), cycles=15)
    failed = [r for r in table["rows"] if r["set"] == "train" and not r["success"]]
    assert not failed, failed


def test_stiff_knee_episodes_brace_the_knee_and_clip_the_reference(library):
    from gaitpredict.policy.env import EnvConfig, ImitationEnv

    env = ImitationEnv(library[:1], EnvConfig(stiff_knee_share=1.0, stiff_knee_peak_deg=(20.0, 20.0),
                                              stiff_knee_margin_deg=(5.0, 5.0)))
    env.reset(seed=1)
    knee = C.ACTUATED.index("knee_angle_r")
    assert np.degrees(-env.sim.model.jnt_range[env.sim._knee, 0]) == pytest.approx(20.0)
    assert np.degrees(-env.reference.table[:, knee].min()) <= 25.0 + 1e-6  # reference clipped at 20 + 5
    plain = ImitationEnv(library[:1])
    plain.reset(seed=1)
    assert np.degrees(-plain.sim.model.jnt_range[plain.sim._knee, 0]) == pytest.approx(120.0, abs=0.01)


def test_training_can_start_from_a_policy(tmp_path):
    cfg = PPOConfig(task="toy", total_steps=1024, n_workers=1, envs_per_worker=8, rollout_steps=128, minibatch=256,
                    hidden=(16, 16), checkpoint_every_s=1e9)
    Trainer(cfg, tmp_path / "a", progress=False).train()
    first = NumpyPolicy.load(tmp_path / "a" / "policy.npz")
    from dataclasses import replace

    warm = Trainer(replace(cfg, init_from=str(tmp_path / "a" / "policy.npz")), tmp_path / "b", progress=False)
    warm.load_networks(tmp_path / "a" / "policy.npz")
    again = warm.export()
    for w0, w1 in zip(first.weights, again.weights):
        np.testing.assert_allclose(w0, w1, atol=1e-7)
    np.testing.assert_allclose(again.obs_std, first.obs_std, rtol=1e-9)
    with pytest.raises(GaitError, match="do not match"):
        Trainer(replace(cfg, hidden=(8,)), tmp_path / "c", progress=False).load_networks(tmp_path / "a" / "policy.npz")


def test_fine_tune_chain_is_recorded_with_its_commands(tmp_path):
    from dataclasses import replace

    from gaitpredict.policy.ship import stages

    cfg = PPOConfig(task="toy", total_steps=1024, n_workers=1, envs_per_worker=8, rollout_steps=128, minibatch=256,
                    hidden=(16, 16), checkpoint_every_s=1e9)
    Trainer(cfg, tmp_path / "base", progress=False).train()
    tune = replace(cfg, init_from=str(tmp_path / "base" / "checkpoint.pt"), learning_rate=1e-4)
    Trainer(tune, tmp_path / "tune", progress=False).train()
    chain = stages(tmp_path / "tune")
    assert [s["run"] for s in chain] == ["base", "tune"]
    assert "--set learning_rate=0.0001" in chain[1]["command"] and "--set init_from=" in chain[1]["command"]
    assert "init_from" not in chain[0]["command"] and chain[0]["samples"] == 1024


def test_training_is_reproducible_with_several_workers(tmp_path):
    """Two workers finish their steps in whatever order the machine makes; the same seed still
    gives the same policy."""
    cfg = PPOConfig(task="toy", total_steps=4096, n_workers=2, envs_per_worker=8, rollout_steps=128, minibatch=256,
                    hidden=(16, 16), checkpoint_every_s=1e9)
    a = Trainer(cfg, tmp_path / "a", progress=False).train()
    b = Trainer(cfg, tmp_path / "b", progress=False).train()
    for wa, wb in zip(a.weights + a.biases + (a.obs_mean, a.obs_std), b.weights + b.biases + (b.obs_mean, b.obs_std)):
        np.testing.assert_array_equal(wa, wb)
    rows = [(tmp_path / r / "metrics.csv").read_text().splitlines() for r in "ab"]
    assert [x.split(",")[4] for x in rows[0]] == [x.split(",")[4] for x in rows[1]]  # episode returns logged alike
