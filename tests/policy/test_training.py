import gymnasium as gym
import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.errors import GaitError
from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.policy.ppo import PPOConfig, Trainer
from gaitpredict.policy.toy import ToyTrackingEnv


def test_env_registered_and_steps(library):
    from gaitpredict.policy.env import register

    register()
    env = gym.make("gaitpredict/Imitation-v0", curves=library[:2])
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape and info["clip"] in (0, 1)
    obs, r, term, trunc, info = env.step(np.zeros(23))
    assert set(info["terms"]) == {"pose", "vel", "end", "com", "torque", "contact", "grf_excess", "flight", "bounce",
                                  "total"}
    assert 0.0 < r <= 1.1 and not trunc


def test_grf_shape_term_rewards_the_measured_loading_and_is_off_by_default():
    from gaitpredict.policy import reward as R

    stance = R.StancePhases(0.03)
    phases = np.array([0.02, 0.25, 0.55, 0.9])
    ref = stance.grf_at(phases)
    assert ref[1, 0] > 0.6 and ref[1, 1] < 0.05  # mid-stance right, left in swing
    np.testing.assert_allclose(stance.grf_at(phases + 0.5)[:, 1], ref[:, 0])  # left = right half a cycle later
    on_curve = np.repeat(ref[:, None, :], 16, axis=1)
    impact = on_curve.copy()
    impact[:, :4, :] += 1.5  # a landing spike over the interval's first steps
    before, st = np.ones((4, 2), bool), stance.at(phases)
    cfg = R.RewardConfig(w_grf_shape=0.1)
    a = R.contact_terms(on_curve, 0.03, st, before, cfg, ref)
    b = R.contact_terms(impact, 0.03, st, before, cfg, ref)
    np.testing.assert_allclose(a["grf_shape"], 1.0)
    np.testing.assert_allclose(b["grf_shape"], np.exp(-4.0 * 2 * 4 * 1.5**2 / 32))
    off = R.contact_terms(impact, 0.03, st, before, R.RewardConfig(), ref)
    assert "grf_shape" not in off
    np.testing.assert_allclose(b["total"] - off["total"], 0.1 * b["grf_shape"])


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


def test_variation_is_random_and_never_pairs_a_stop_with_its_joints_reference(library):
    from gaitpredict.policy.env import EnvConfig, draw_variation

    cfg = EnvConfig(variation_share=1.0)
    rng = np.random.default_rng(3)
    drawn = {"offsets": set(), "stops": set(), "weak": set()}
    for _ in range(400):
        curves, condition, what = draw_variation(library[0], cfg, rng)
        assert len(what["offsets"]) + len(what["stops"]) + len(what["weak"]) >= cfg.min_varied
        assert not set(what["stops"]) & set(what["offsets"])  # no device with the reference that suits it
        changed = [n for j, n in enumerate(curves.coordinate_names)
                   if not np.array_equal(curves.values[j], library[0].values[j])]
        assert sorted(changed) == sorted(what["offsets"])
        for name, lo, hi, _ in condition.stops:  # one side of the range cut, inside the reference's range
            ref = library[0].targets(np.linspace(0, 1, 64))[:, 6 + C.ACTUATED.index(name)]
            assert (np.isinf(lo) != np.isinf(hi)) and (ref.min() < lo < ref.max() or ref.min() < hi < ref.max())
        for k in drawn:
            drawn[k] |= set(what[k])
    # over many episodes every joint of both sides meets each kind of variation
    assert drawn["stops"] == set(C.ACTUATED) and drawn["weak"] == set(C.ACTUATED)
    assert drawn["offsets"] >= set(C.ACTUATED)


def test_held_stops_clip_their_joints_reference_into_the_stop(library):
    from gaitpredict.policy.env import EnvConfig, draw_variation

    cfg = EnvConfig(variation_share=1.0, stop_count=(1, 2), stop_held=1.0)
    rng = np.random.default_rng(5)
    phases = np.linspace(0, 1, 200)
    for _ in range(100):
        curves, condition, what = draw_variation(library[0], cfg, rng)
        assert what["held"] == what["stops"]
        changed = {n for j, n in enumerate(curves.coordinate_names)
                   if not np.array_equal(curves.values[j], library[0].values[j])}
        assert changed == set(what["offsets"]) | set(what["held"])
        for name, lo, hi, _ in condition.stops:  # the reference crossed the stop; the held curve never does
            j = 6 + C.ACTUATED.index(name)
            q, q0 = curves.targets(phases)[:, j], library[0].targets(phases)[:, j]
            assert q0.min() < lo or q0.max() > hi
            assert lo - 1e-6 <= q.min() and q.max() <= hi + 1e-6
    # with no held share the draws are those of the plain variation, one for one
    a = draw_variation(library[0], EnvConfig(variation_share=1.0), np.random.default_rng(9))
    b = draw_variation(library[0], EnvConfig(variation_share=1.0, stop_held=0.0), np.random.default_rng(9))
    np.testing.assert_array_equal(a[0].values, b[0].values)
    assert a[1] == b[1] and a[2]["held"] == []


def test_freed_held_stops_clip_the_reference_and_leave_the_body_free(library):
    from gaitpredict.policy.env import EnvConfig, draw_variation

    cfg = EnvConfig(variation_share=1.0, stop_count=(1, 2), stop_held=1.0, held_free=1.0)
    rng = np.random.default_rng(5)
    phases = np.linspace(0, 1, 200)
    for _ in range(50):
        curves, condition, what = draw_variation(library[0], cfg, rng)
        assert condition.stops == () and what["stops"] == [] and what["freed"] == what["held"] != []
        for name in what["held"]:  # clipped: the reference no longer spans the joint's own range
            j = 6 + C.ACTUATED.index(name)
            q, q0 = curves.targets(phases)[:, j], library[0].targets(phases)[:, j]
            assert np.ptp(q) < np.ptp(q0) - 1e-3
    # half freed: both kinds occur, and a freed joint never also has its stop
    seen = {"freed": 0, "stops": 0}
    for _ in range(100):
        _, condition, what = draw_variation(library[0], EnvConfig(variation_share=1.0, stop_count=(1, 2), stop_held=1.0,
                                                                  held_free=0.5), rng)
        assert not set(what["freed"]) & {s[0] for s in condition.stops}
        seen["freed"] += len(what["freed"])
        seen["stops"] += len(what["stops"])
    assert seen["freed"] > 20 and seen["stops"] > 20
    # with no freed share the draws are those of the held variation, one for one
    a = draw_variation(library[0], EnvConfig(variation_share=1.0, stop_held=0.5), np.random.default_rng(9))
    b = draw_variation(library[0], EnvConfig(variation_share=1.0, stop_held=0.5, held_free=0.0), np.random.default_rng(9))
    np.testing.assert_array_equal(a[0].values, b[0].values)
    assert a[1] == b[1] and a[2]["freed"] == []


def test_varied_episode_applies_its_condition_and_a_plain_one_clears_it(library):
    from gaitpredict.policy.env import EnvConfig, ImitationEnv

    env = ImitationEnv(library[:1], EnvConfig(variation_share=1.0))
    base = env.sim.model.jnt_range.copy(), env.sim.model.actuator_forcerange.copy()
    for seed in range(20):
        env.reset(seed=seed)
        if env.variation["stops"] or env.variation["weak"]:
            break
    m = env.sim.model
    assert not (np.array_equal(m.jnt_range, base[0]) and np.array_equal(m.actuator_forcerange, base[1]))
    plain = ImitationEnv(library[:1], EnvConfig(variation_share=0.0), sim=env.sim)
    plain.reset(seed=1)
    assert plain.variation is None
    np.testing.assert_array_equal(m.jnt_range, base[0])
    np.testing.assert_array_equal(m.actuator_forcerange, base[1])


def test_shipped_policy_never_rehearsed_a_prediction_scenario():
    """The training record of every stage of the shipped policy holds no scenario-specific
    setting (no braced or stiff-knee episodes, no brace in every episode)."""
    import json

    from gaitpredict.policy.mlp import SHIPPED
    from gaitpredict.policy.ship import scenario_specific_settings

    record = json.loads(SHIPPED.with_name("training.json").read_text())
    assert record["stages"], "the training record lists no stage"
    for stage in record["stages"]:
        assert scenario_specific_settings(stage["config"]) == [], stage["run"]
        assert "stiff_knee" not in stage["command"] and "knee_brace" not in stage["command"]


def test_scenario_specific_settings_are_named():
    from gaitpredict.policy.ship import scenario_specific_settings

    assert scenario_specific_settings({"env": {"stiff_knee_share": 0.6, "sim": {"knee_brace_deg": None}}}) == [
        "env.stiff_knee_share"]
    assert scenario_specific_settings({"env": {"sim": {"knee_brace_deg": 20.0}}}) == ["env.sim.knee_brace_deg"]
    assert scenario_specific_settings({"env": {"variation_share": 0.5, "sim": {"knee_brace_deg": None}}}) == []
    stop = {"coordinate": "knee_angle_r", "min_deg": -20.0}
    assert scenario_specific_settings({"env": {"sim": {"condition": {"stops": [stop], "sole": {"left_cm": 0.0}}}}}) == [
        "env.sim.condition.stops"]
    assert scenario_specific_settings({"env": {"sim": {"condition": {"stops": [], "speed_m_s": None}}}}) == []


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
