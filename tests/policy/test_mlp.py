"""The compiled single-observation MLP path against the numpy (batched) path."""

import numpy as np
import pytest

from gaitpredict.policy.mlp import NumpyPolicy, shipped_policy


@pytest.fixture(scope="module")
def policy():
    return shipped_policy()


def test_compiled_path_matches_numpy(policy):
    rng = np.random.default_rng(0)
    obs = policy.obs_mean + policy.obs_std * rng.normal(size=(300, policy.obs_mean.shape[0]))
    obs[:20] *= 50.0  # far outside the normalisation: clipped at +-10, saturated tanh
    batched = policy(obs)
    single = np.array([policy(o) for o in obs])
    assert single.shape == batched.shape and single.dtype == np.float64
    np.testing.assert_allclose(single, batched, rtol=0, atol=2e-5)


def test_compiled_path_any_layer_sizes():
    rng = np.random.default_rng(1)
    sizes = (7, 33, 5, 70, 3)  # partial register blocks, a narrow and a wide layer
    p = NumpyPolicy(rng.normal(size=7), rng.uniform(0.5, 2, 7),
                    tuple(rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32) for a, b in zip(sizes, sizes[1:])),
                    tuple(rng.normal(size=b).astype(np.float32) for b in sizes[1:]), {})
    x = rng.normal(size=(50, 7))
    np.testing.assert_allclose(np.array([p(o) for o in x]), p(x), rtol=0, atol=2e-6)


def test_non_finite_observation_gives_non_finite_action(policy):
    obs = policy.obs_mean.copy()
    obs[3] = np.nan
    assert not np.isfinite(policy(obs)).all()  # the simulator turns this into "diverged"


def test_wrong_observation_size_is_a_clear_error(policy):
    with pytest.raises(ValueError, match="obs: expected 85 values"):
        policy(np.zeros(84))
