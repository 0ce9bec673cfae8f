import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gaitpredict.parallel.executors import PoolExecutor, SerialExecutor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict.run import PredictConfig, PredictionRun
from gaitpredict.sim.rollout import Rollout
from tests.conftest import write_zero_policy


def _rollout(cycles=15, failure="", fail_t=0.0, knee_deg=(30.0,) * 15, steps=None, period=1.0):
    dt = 0.002
    per = int(period / dt)
    n = steps or per * len(knee_deg)
    qpos = np.zeros((n, 30))
    j = 7 + 3  # knee_angle_r
    strikes = []
    for k, peak in enumerate(knee_deg):
        a = k * per
        qpos[a:a + per // 2, j] = -np.deg2rad(peak)
        strikes.append((a + per) * dt)
    return Rollout(0.0, period, dt, cycles, failure, fail_t, {"r": strikes, "l": []}, qpos[:n], np.zeros((n, 2)), 0.0, n)


def test_failure_term_graded_by_time():
    assert O.failure(_rollout()) == 0.0
    early = O.failure(_rollout(cycles=1, failure="fall", fail_t=1.5, knee_deg=(30.0,), steps=750))
    late = O.failure(_rollout(cycles=10, failure="fall", fail_t=10.5, knee_deg=(30.0,) * 10))
    assert 0 < late < early <= 1.001


def test_knee_constraint_scores_the_last_ten_cycles():
    r = _rollout(knee_deg=(60.0,) * 5 + (25.0,) * 10)
    knee = dict(coordinate="knee_angle_r", measure="minimum", bound="at_least", limit=-20.0)
    assert O.constraint(r, **knee, last=10) == pytest.approx(5.0, abs=0.01)
    assert O.constraint(r, **knee, last=15) == pytest.approx((5 * 40 + 10 * 5) / 15, abs=0.01)
    assert O.constraint(r, **knee, tolerance=2.0) == pytest.approx(3.0, abs=0.01)
    assert O.constraint(_rollout(knee_deg=(18.0,) * 15), **knee) == 0.0
    total, terms = O.score(r, O.ObjectiveConfig())
    assert total == pytest.approx(1000 * terms["failure"] + terms["knee_angle_r minimum"] + 0.5 * terms["heading"])
    # the same knee as a peak of flexion: a range and an upper bound on another coordinate
    assert O.constraint(r, coordinate="knee_angle_r", measure="range", bound="at_most", limit=20.0) == \
        pytest.approx(5.0, abs=0.01)
    assert O.constraint(r, coordinate="knee_angle_l", measure="peak", bound="at_most", limit=0.0) == 0.0


def test_heading_term_penalises_turning_beyond_the_tolerance():
    r = _rollout()
    t = np.arange(r.steps) * r.dt_s
    for rate, expected in ((3.0, 2.0), (0.5, 0.0), (-4.0, 3.0)):  # deg per cycle (1 s cycles)
        yaw = np.radians(rate * t)
        r.qpos[:, 3], r.qpos[:, 5] = np.cos(yaw / 2), np.sin(yaw / 2)  # rotation about the vertical (y)
        assert O.heading(r, tolerance_deg_per_cycle=1.0) == pytest.approx(expected, abs=0.01)


def test_unknown_term_is_a_config_error():
    from gaitpredict.errors import ConfigError

    with pytest.raises(ConfigError, match="Term.name: expected a known term"):
        O.ObjectiveConfig(terms=(O.Term("knee_peek", 1.0),))


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory):
    return write_zero_policy(tmp_path_factory.mktemp("policy") / "zero.npz")


def _cfg(policy, **kw):
    scen = E.ScenarioConfig(policy=policy, objective=O.ObjectiveConfig(cycles=2, scored_cycles=2))
    return PredictConfig(scenario=scen, popsize=6, max_generations=kw.pop("max_generations", 3), **kw)


def test_backends_give_identical_results(zero_policy):
    cfg = _cfg(zero_policy)
    rng = np.random.default_rng(0)
    run = PredictionRun(cfg, "unused")
    tasks = [(run.to_physical(rng.uniform(0, 1, run.space.size)), 0.0) for _ in range(4)]
    setup = E.ContextSetup(cfg.scenario)
    serial = SerialExecutor().map(E.evaluate_task, tasks, setup=setup)
    pool = PoolExecutor(2)
    try:
        pooled = pool.map(E.evaluate_task, tasks, setup=setup)
        # another scenario rebuilds the workers' state; the first one's again gives the same results
        other = E.ContextSetup(E.ScenarioConfig(policy=zero_policy, objective=O.ObjectiveConfig(cycles=1, scored_cycles=1)))
        # (a walk of 2 cycles scored against 1: another failure term)
        assert [r["objective"] for r in pool.map(E.evaluate_task, tasks[:2], setup=other)] != [
            r["objective"] for r in pooled[:2]]
        assert pool.map(E.evaluate_task, tasks, setup=setup) == pooled
    finally:
        pool.close()
    assert serial == pooled


@pytest.mark.slow
def test_ray_backend_matches_serial(zero_policy):
    pytest.importorskip("ray")
    from gaitpredict.parallel.executors import RayExecutor

    cfg = _cfg(zero_policy)
    run = PredictionRun(cfg, "unused")
    tasks = [(run.to_physical(np.full(run.space.size, x)), 0.0) for x in (0.2, 0.5)]
    setup = E.ContextSetup(cfg.scenario)
    ray_ex = RayExecutor(workers=2)
    try:
        assert ray_ex.map(E.evaluate_task, tasks, setup=setup) == SerialExecutor().map(E.evaluate_task, tasks, setup=setup)
    finally:
        ray_ex.close()


def test_search_finishes_and_reproduces(tmp_path, zero_policy):
    cfg = _cfg(zero_policy, max_generations=2)
    run = PredictionRun(cfg, tmp_path / "run")
    st = run.search(SerialExecutor(), progress=False)
    pred = run.finish(st)
    assert pred["reproduced"] and pred["objective"] == pred["objective_reevaluated"]
    assert pred["parameters"] == 48 and st.generation == 2
    for f in ("prediction.mot", "best_rollout.npz", "generations.csv", "config.json", "state.npz"):
        assert (tmp_path / "run" / f).is_file()
    assert list((tmp_path / "run" / "cma").glob("restart0_*"))


def test_kill_and_resume_loses_at_most_one_generation(tmp_path, zero_policy):
    """A real run killed with SIGKILL, resumed from its directory, ends where an unbroken run ends."""
    def launch(run_dir, *extra):
        cmd = [sys.executable, "-m", "gaitpredict.cli", "predict", "--executor", "serial", "--no-report",
               "--no-robustness", *extra]
        if not extra:
            cmd += ["--run-dir", str(run_dir), "--set", f"policy={zero_policy}", "--set", "search.popsize=6",
                    "--set", "search.max_generations=8", "--set", "cycles=2", "--set", "scored_cycles=2"]
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=os.environ | {
            "PYTHONUNBUFFERED": "1"})

    killed = tmp_path / "killed"
    p = launch(killed)
    deadline = time.time() + 120
    while time.time() < deadline:
        csv = killed / "generations.csv"
        if csv.is_file() and len(csv.read_text().splitlines()) >= 4:  # header + 3 generations
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    done_before = len((killed / "generations.csv").read_text().splitlines()) - 1
    with np.load(killed / "state.npz", allow_pickle=False) as z:
        saved = json.loads(str(z["__meta__"]))["generation"]
    assert saved >= done_before - 1  # at most one generation lost
    assert launch(None, "--resume", str(killed)).wait() == 0
    whole = tmp_path / "whole"
    assert launch(whole).wait() == 0
    a = json.loads((killed / "prediction.json").read_text())
    b = json.loads((whole / "prediction.json").read_text())
    assert a["generations"] == b["generations"] == 8
    assert a["vector"] == b["vector"] and a["objective"] == b["objective"]
    rows = (killed / "generations.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [str(g) for g in range(1, 9)]


def test_a_run_records_its_policy_weights_and_resumes_on_no_others(tmp_path, monkeypatch, capsys):
    """The shipped policy's file digest is in run.json and prediction.json; once the shipped file is
    another (a newer version), resuming the run is refused with one line instead of mixing the two."""
    from gaitpredict.cli import main
    from gaitpredict.data.subjects import file_sha256
    from gaitpredict.policy import mlp

    shipped = tmp_path / "shipped.npz"
    write_zero_policy(shipped)
    monkeypatch.setattr(mlp, "SHIPPED", shipped)
    monkeypatch.setattr(E, "SHIPPED", shipped)
    run = tmp_path / "run"
    small = ["--set", "search.popsize=4", "--set", "cycles=2", "--set", "scored_cycles=2", "--no-robustness",
             "--no-report", "--executor", "serial"]
    assert main(["predict", "--run-dir", str(run), "--set", "search.max_generations=1", *small]) == 0
    digest = file_sha256(shipped)
    assert json.loads((run / "run.json").read_text())["policy_file_sha256"] == digest
    pred = json.loads((run / "prediction.json").read_text())
    assert pred["policy"] == "shipped" and pred["policy_file_sha256"] == digest
    capsys.readouterr()
    np.savez(shipped, **dict(np.load(shipped, allow_pickle=False)), extra=np.zeros(1))  # other bytes, same weights
    assert file_sha256(shipped) != digest
    resumed = ["predict", "--resume", str(run), "--set", "search.max_generations=2", "--no-robustness", "--no-report",
               "--executor", "serial"]
    for command in (resumed, ["robustness", str(run), "--n", "2", "--executor", "serial"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "started with policy 'shipped' of sha256" in err and "start a new run" in err
    assert json.loads((run / "prediction.json").read_text()) == pred  # nothing was changed
    assert not (run / "robustness.json").exists()
