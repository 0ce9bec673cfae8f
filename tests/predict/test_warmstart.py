"""Warm start: the first candidate is the source's best, the per-parameter scales carry over between
spaces of other bounds, and a killed warm-started search resumes to the numbers of an unbroken one."""

import numpy as np
import pytest

from gaitpredict.errors import GaitError
from gaitpredict.parallel.executors import SerialExecutor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict import warmstart
from gaitpredict.predict.run import PredictConfig, PredictionRun
from tests.conftest import write_zero_policy


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory):
    return write_zero_policy(tmp_path_factory.mktemp("policy") / "zero.npz")


def _cfg(policy, generations):
    scen = E.ScenarioConfig(policy=policy, objective=O.ObjectiveConfig(cycles=2, scored_cycles=2))
    return PredictConfig(scenario=scen, popsize=6, max_generations=generations, max_minutes=0.0, target_objective=-1.0)


def test_the_first_candidate_is_the_warm_start_itself():
    x0 = np.linspace(0.1, 0.9, 5)
    es = warmstart.WarmStart(x0, 0.05, np.full(5, 2.0)).strategy({"seed": 3, "bounds": [0.0, 1.0], "verbose": -9})
    xs = es.ask()
    assert np.array_equal(xs[0], x0)
    spread = np.std(np.array(xs[1:]) - x0, axis=0)
    assert 0.02 < spread.mean() < 0.3  # sigma0 x stds = 0.1 per parameter, from 5 samples


def test_from_run_keeps_the_physical_values_across_other_bounds(tmp_path):
    es = warmstart.WarmStart(np.full(3, 0.5), 0.2, np.ones(3)).strategy({"seed": 1, "verbose": -9})
    warmstart.save_final(tmp_path, es, np.array([0.0, 0.5, 1.0]), ["a", "b", "c"], np.full(3, -10.0), np.full(3, 10.0))
    ws = warmstart.from_run(tmp_path, ["a", "b", "c"], np.full(3, -20.0), np.full(3, 20.0), sigma_max=0.15)
    assert np.allclose(-20 + ws.x0 * 40, [-10.0, 0.0, 10.0])  # the same angles in the wider space
    assert np.allclose(ws.stds, 0.5 * es.stds / es.sigma)  # a step of the old space is half one of the new
    assert ws.sigma0 == 0.15 and ws.source == tmp_path.name  # the source's 0.2, capped by the new run's sigma0
    with pytest.raises(GaitError, match="another modification space"):
        warmstart.from_run(tmp_path, ["a", "b", "d"], np.zeros(3), np.ones(3), sigma_max=0.15)
    with pytest.raises(GaitError, match="has not finished a search"):
        warmstart.from_run(tmp_path / "nothing", ["a"], np.zeros(1), np.ones(1), sigma_max=0.15)


def test_a_killed_warm_started_search_resumes_to_the_same_numbers(tmp_path, zero_policy):
    space = _cfg(zero_policy, 1).scenario.space
    n = space.size
    ws = warmstart.WarmStart(np.random.default_rng(0).uniform(0.3, 0.7, n), 0.05, np.ones(n), "source")
    whole = PredictionRun(_cfg(zero_policy, 3), tmp_path / "whole")
    st_whole = whole.search(SerialExecutor(), progress=False, warm_start=ws)
    assert whole.evaluate(SerialExecutor(), [ws.x0])[0]["objective"] == st_whole.history[0][3][0]  # x0 came first
    part = PredictionRun(_cfg(zero_policy, 2), tmp_path / "part")
    part.search(SerialExecutor(), progress=False, warm_start=ws)
    again = PredictionRun(_cfg(zero_policy, 3), tmp_path / "part")  # a new process: the warm start is read back
    assert again.warm is not None and np.array_equal(again.warm.x0, ws.x0)
    st = again.search(SerialExecutor(), resume=True, progress=False)
    assert [h[3] for h in st.history] == [h[3] for h in st_whole.history]
    assert st.best_objective == st_whole.best_objective and np.array_equal(st.best_x, st_whole.best_x)
    cold = PredictionRun(_cfg(zero_policy, 1), tmp_path / "cold").search(SerialExecutor(), progress=False)
    assert cold.history[0][3] != st_whole.history[0][3]  # the warm start did change the search
