"""The hostile-input reproductions of issue 18, one test each: a one-line error naming the file or
field, a non-zero exit and nothing lost, or a documented behaviour; never a traceback."""

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitpredict.cli import main
from gaitpredict.policy.mlp import NumpyPolicy
from tests.conftest import write_zero_policy


def _error(argv, capsys, message: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert message in err, err
    return err


SILENT_NONSENSE_AND_TRACEBACKS = [
    (["train", "--set", "log_std_init=nan"], "PPOConfig.log_std_init: expected a finite number, found nan"),
    (["train", "--set", "gamma=inf"], "PPOConfig.gamma: expected a finite number, found inf"),
    (["train", "--set", "max_grad_norm=nan"], "PPOConfig.max_grad_norm: expected a finite number"),
    (["train", "--set", "total_steps=-5"], "PPOConfig.total_steps: expected at least 1, found -5"),
    (["train", "--set", "epochs=-1"], "PPOConfig.epochs: expected at least 1, found -1"),
    (["train", "--steps", "0"], "argument --steps: expected an integer >= 1, found 0"),
    (["train", "--set", "n_workers=0"], "PPOConfig.n_workers: expected at least 1, found 0"),
    (["train", "--set", "minibatch=0"], "PPOConfig.minibatch: expected at least 1, found 0"),
    (["train", "--set", "hidden=-5"], "PPOConfig.hidden: expected at least 1, found (-5,)"),
    (["simulate", "--set", "max_correction_rad=nan"], "SimConfig.max_correction_rad: expected a finite number"),
    (["simulate", "--phase", "nan"], "argument --phase: expected a number in [0.0, 1.0), found nan"),
    (["simulate", "--set", "model.friction=nan"], "ModelConfig.friction: expected a finite number, found nan"),
    (["simulate", "--set", "model.timestep_s=0"], "ModelConfig.timestep_s: expected a value in (0.0, 0.05]"),
    (["simulate", "--cycles", "0"], "argument --cycles: expected an integer >= 1, found 0"),
    (["predict", "--set", "search.robust_phases=-2"], "Search.robust_phases: expected at least 1, found -2"),
    (["predict", "--set", "search.sigma0=-1"], "Search.sigma0: expected a value in (0.0, 1.0], found -1.0"),
    (["predict", "--set", "cycles=-1"], "Scenario.cycles: expected a value in [1, 100], found -1"),
    (["predict", "--set", "search.restarts=foo"], "Search.restarts: expected one of none, ipop, bipop, found 'foo'"),
    (["predict", "--set", "search.max_generations=0"], "Search.max_generations: expected at least 1, found 0"),
    (["predict", "--set", "search.max_minutes=-1"], "Search.max_minutes: expected at least 0, found -1.0"),
    (["predict", "--set", "search.target_objective=nan"], "Search.target_objective: expected a finite number"),
    (["predict", "--set", "search.sigma0=0"], "Search.sigma0: expected a value in (0.0, 1.0], found 0.0"),
    (["predict", "--set", "search.popsize=1"], "Search.popsize: expected 0 or at least 2, found 1"),
    (["predict", "--set", "search.seed=-1"], "Search.seed: expected at least 0, found -1"),
    (["robustness", "RUN", "--n", "-1"], "argument --n: expected an integer >= 1, found -1"),
    (["robustness", "RUN", "--jitter", "nan"], "argument --jitter: expected a number in [0.0, 0.5], found nan"),
]


@pytest.mark.parametrize("argv,message", SILENT_NONSENSE_AND_TRACEBACKS, ids=[" ".join(a) for a, _ in
                                                                              SILENT_NONSENSE_AND_TRACEBACKS])
def test_bad_value_is_one_line(argv, message, tmp_path, capsys):
    argv = [str(tmp_path / "run") if a == "RUN" else a for a in argv]
    if argv[0] in ("train", "predict"):
        argv += ["--run-dir", str(tmp_path / "run")]
    _error(argv, capsys, message)
    assert not (tmp_path / "run").exists()  # nothing written


def test_the_process_exits_non_zero_with_one_line_and_no_traceback(tmp_path):
    p = subprocess.run([sys.executable, "-m", "gaitpredict.cli", "simulate", "--set", "model.timestep_s=0"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr


def test_a_nan_policy_is_refused(tmp_path, capsys):
    n = 85
    NumpyPolicy(np.zeros(n), np.ones(n), (np.full((n, 4), np.nan), np.zeros((4, 23))), (np.zeros(4), np.zeros(23)),
                {}).save(tmp_path / "nan.npz")
    _error(["predict", "--run-dir", str(tmp_path / "run"), "--set", f"policy={tmp_path / 'nan.npz'}"], capsys,
           "nan.npz: policy holds NaN or infinite numbers")
    assert not (tmp_path / "run").exists()


def test_a_policy_with_wrong_shapes_is_refused(tmp_path, capsys):
    np.savez(tmp_path / "bad.npz", __kind__=np.array("Policy"), __meta__=np.array("{}"), obs_mean=np.zeros(85),
             obs_std=np.ones(85), w0=np.zeros((10, 4)), b0=np.zeros(4), w1=np.zeros((4, 23)), b1=np.zeros(23))
    _error(["simulate", "--policy", str(tmp_path / "bad.npz")], capsys, "bad.npz: policy layers do not chain")


def test_a_policy_of_another_size_is_refused(tmp_path, capsys):
    from gaitpredict.predict import evaluate as E
    from gaitpredict.sim.simulator import Simulator

    assert Simulator().obs_size == E.OBS_SIZE
    NumpyPolicy(np.zeros(10), np.ones(10), (np.zeros((10, 23)),), (np.zeros(23),), {}).save(tmp_path / "small.npz")
    _error(["simulate", "--policy", str(tmp_path / "small.npz")], capsys, "a policy of 10 observations and 23 actions")


def test_workers_above_the_cores_are_capped_with_a_note(capsys):
    from gaitpredict.parallel.executors import make_executor

    ex = make_executor("pool", workers=1000)
    try:
        assert ex.workers == os.cpu_count()
    finally:
        ex.close()
    assert f"1000 workers asked for, {os.cpu_count()} cores here" in capsys.readouterr().err


# -- runs: a small finished prediction ---------------------------------------------------------

@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    from gaitpredict.parallel.executors import SerialExecutor
    from gaitpredict.predict import evaluate as E
    from gaitpredict.predict import objective as O
    from gaitpredict.predict.run import PredictConfig, PredictionRun

    root = tmp_path_factory.mktemp("hostile")
    policy = write_zero_policy(root / "zero.npz")
    scen = E.ScenarioConfig(policy=policy, objective=O.ObjectiveConfig(cycles=2, scored_cycles=2))
    run = PredictionRun(PredictConfig(scenario=scen, popsize=4, max_generations=1), root / "run")
    run.finish(run.search(SerialExecutor(), progress=False))
    return root / "run"


@pytest.fixture
def run(finished_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(finished_run, copy)
    return copy


def _files(d):
    return {p.relative_to(d): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_a_crafted_pickle_in_a_run_is_never_loaded(run, tmp_path, capsys):
    marker = tmp_path / "ran"

    class Crafted:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    np.savez(run / "state.npz", __kind__=np.array("SearchState"), __meta__=np.array([Crafted()], dtype=object))
    (run / "state.pkl").write_bytes(pickle.dumps(Crafted()))
    _error(["predict", "--resume", str(run), "--executor", "serial"], capsys, "state.npz: damaged or not a search state")
    assert not marker.exists()
    (run / "state.npz").unlink()
    _error(["predict", "--resume", str(run), "--executor", "serial"], capsys, "state.pkl, from an older version, is not read")
    assert not marker.exists()


def test_resume_with_a_truncated_state_is_one_line(run, capsys):
    data = (run / "state.npz").read_bytes()
    (run / "state.npz").write_bytes(data[: len(data) // 2])
    _error(["predict", "--resume", str(run), "--executor", "serial"], capsys, "state.npz: damaged or not a search state")


def test_resume_with_an_invalid_config_is_one_line(run, capsys):
    (run / "config.json").write_text('{"seed": ')
    _error(["predict", "--resume", str(run)], capsys, "config.json: not valid JSON")
    (run / "config.json").write_text('{"seed": "one"}')
    _error(["predict", "--resume", str(run)], capsys, "config.json: seed: expected an integer, found 'one'")


def test_resume_with_a_changed_problem_is_refused_and_writes_nothing(run, capsys):
    cfg = json.loads((run / "config.json").read_text())
    cfg["scenario"]["reference"] = "C0-2"
    (run / "config.json").write_text(json.dumps(cfg))
    before = _files(run)
    _error(["predict", "--resume", str(run), "--executor", "serial"], capsys,
           "config.json: does not describe the problem this run was started on")
    assert _files(run) == before


def test_resume_may_extend_the_stopping_rules(run, capsys):
    assert main(["predict", "--resume", str(run), "--executor", "serial", "--no-robustness", "--no-report",
                 "--set", "search.max_generations=2"]) == 0
    assert json.loads((run / "prediction.json").read_text())["generations"] == 2
    assert json.loads((run / "config.json").read_text())["max_generations"] == 2


def test_report_on_a_truncated_rollout_is_one_line(run, capsys):
    data = (run / "best_rollout.npz").read_bytes()
    (run / "best_rollout.npz").write_bytes(data[:100])
    _error(["report", str(run), "--no-video"], capsys, "best_rollout.npz")


def test_a_read_only_run_directory_fails_before_any_simulation(run, capsys, monkeypatch):
    from gaitpredict import rundir
    from gaitpredict.predict import evaluate as E

    real = rundir.tempfile.mkstemp

    def refuse(*args, dir=None, **kw):  # what a read-only directory does (even to root)
        if str(dir) == str(run):
            raise PermissionError(13, "Permission denied")
        return real(*args, dir=dir, **kw)

    monkeypatch.setattr(rundir.tempfile, "mkstemp", refuse)
    monkeypatch.setattr(E, "evaluate_task", lambda ctx, task: pytest.fail("simulated before checking the directory"))
    _error(["robustness", str(run), "--executor", "serial", "--n", "3"], capsys,
           "run directory is not writable (Permission denied)")
    _error(["report", str(run), "--no-video"], capsys, "run directory is not writable")


def test_ray_unreachable_address_fails_fast(capsys, run):
    pytest.importorskip("ray")
    import time

    t = time.perf_counter()
    _error(["robustness", str(run), "--executor", "ray", "--address", "127.0.0.1:1"], capsys,
           "ray: no cluster answers at 127.0.0.1:1")
    assert time.perf_counter() - t < 15


def test_ray_auto_without_a_cluster_is_one_line(capsys, run, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    _error(["robustness", str(run), "--executor", "ray", "--address", "auto"], capsys, "ray: cannot join the cluster")


def _damaged_npz_files(tmp_path):
    """A text file, an empty file, a cut-off archive and an archive holding an object array."""
    good = tmp_path / "good.npz"
    np.savez(good, a=np.arange(10.0))
    files = {"text": b"time\tknee\n0\t1\n", "empty": b"", "cut": good.read_bytes()[:60]}
    out = []
    for name, data in files.items():
        p = tmp_path / f"{name}.npz"
        p.write_bytes(data)
        out.append(p)
    obj = tmp_path / "object.npz"
    np.savez(obj, x0=np.array([{"a": 1}], dtype=object), grf=np.array([None], dtype=object))
    return out + [obj]


def test_damaged_npz_files_are_one_line_and_never_suggest_unpickling(tmp_path, monkeypatch):
    from gaitpredict.curves.curveset import CurveSet
    from gaitpredict.data import subjects
    from gaitpredict.errors import GaitError
    from gaitpredict.predict import warmstart
    from gaitpredict.sim.rollout import Rollout

    def in_run_dir(p):  # the warm start and the measured GRF are read from a fixed name in a folder
        d = tmp_path / f"dir-{p.stem}"
        d.mkdir(exist_ok=True)
        shutil.copyfile(p, d / warmstart.WARM_FILE)
        return d

    monkeypatch.setattr(subjects, "measured_grf_file", lambda name, root=None: Path(name))
    loaders = [CurveSet.load, Rollout.load, NumpyPolicy.load, lambda p: warmstart.load(in_run_dir(p)),
               lambda p: subjects.measured_grf_bw(str(p))]
    for path in _damaged_npz_files(tmp_path):
        for load in loaders:
            with pytest.raises(GaitError) as e:
                load(path)
            msg = str(e.value)
            assert "\n" not in msg and "allow_pickle" not in msg and path.stem in msg, msg
