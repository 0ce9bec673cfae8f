"""Training checkpoints: nothing in a file runs code, a killed run resumes bit for bit, a broken
update stops with the last good checkpoint kept, and resumes check their problem."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from gaitpredict.cli import main
from gaitpredict.errors import GaitError
from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.policy.ppo import PPOConfig, Trainer

TOY = ["--set", "task=toy", "--set", "n_workers=2", "--set", "envs_per_worker=4", "--set", "rollout_steps=64",
       "--set", "minibatch=128", "--set", "hidden=16,16"]


class _Crafted:
    """Unpickling this runs a shell command: what a hostile checkpoint would carry."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _crafted_checkpoint(path: Path, marker: Path) -> str:
    torch.save({"format": "gaitpredict-ppo-2", "actor": _Crafted(marker)}, path)
    return str(path)


def _ok(argv, capsys) -> None:
    assert main(argv) == 0
    capsys.readouterr()  # the progress bar


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    return err


def test_crafted_init_from_is_refused_without_running(tmp_path, capsys):
    marker = tmp_path / "ran"
    evil = _crafted_checkpoint(tmp_path / "evil.pt", marker)
    assert main(["train", "--run-dir", str(tmp_path / "run"), *TOY, "--set", f"init_from={evil}"]) == 2
    assert "refused by the weights-only loader" in _one_line_error(capsys)
    assert not marker.exists()


def test_crafted_checkpoint_in_a_run_is_refused_on_resume(tmp_path, capsys):
    run = tmp_path / "run"
    _ok(["train", "--run-dir", str(run), *TOY, "--steps", "512"], capsys)
    marker = tmp_path / "ran"
    _crafted_checkpoint(run / "checkpoint.pt", marker)
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--steps", "1024"]) == 2
    assert "checkpoint.pt: not a gaitpredict checkpoint" in _one_line_error(capsys)
    assert not marker.exists()
    (run / "checkpoint.pt").write_bytes(b"PK\x03\x04 truncated")
    assert main(["train", "--resume", str(run), "--steps", "1024"]) == 2
    assert "checkpoint.pt" in _one_line_error(capsys)


def test_an_earlier_versions_checkpoint_can_start_a_run_but_not_run_code(tmp_path):
    """Earlier checkpoints held numpy arrays: init_from admits exactly those (torch's allow-list),
    so the documented fine-tune chains still start from them; code is still refused."""
    cfg = PPOConfig(task="toy", total_steps=256, n_workers=1, envs_per_worker=4, rollout_steps=64, minibatch=128,
                    hidden=(8,))
    base = Trainer(cfg, tmp_path / "base", progress=False)
    old = {"actor": base.actor.state_dict(), "critic": base.critic.state_dict(), "log_std": base.log_std.data,
           "norm": (np.full(4, 0.5), np.full(4, 2.0), 123.0), "steps": 5, "iteration": 1, "wall_s": 1.0,
           "rng": np.random.default_rng(1).bit_generator.state, "torch_rng": torch.get_rng_state()}
    torch.save(old, tmp_path / "old.pt")
    warm = Trainer(cfg, tmp_path / "warm", progress=False)
    warm.load_networks(tmp_path / "old.pt")
    assert warm.norm.count == 123.0 and np.array_equal(warm.norm.var, np.full(4, 2.0))
    marker = tmp_path / "ran"
    torch.save({"norm": (np.zeros(4), _Crafted(marker))}, tmp_path / "evil.pt")
    with pytest.raises(GaitError, match="refused by the weights-only loader"):
        warm.load_networks(tmp_path / "evil.pt")
    assert not marker.exists()


def test_checkpoint_holds_only_tensors_and_plain_containers(tmp_path):
    cfg = PPOConfig(task="toy", total_steps=512, n_workers=1, envs_per_worker=4, rollout_steps=64, minibatch=128,
                    hidden=(8,))
    Trainer(cfg, tmp_path / "run", progress=False).train()
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert state["iteration"] == 2 and json.loads(state["rng"])["bit_generator"] == "PCG64"


def test_resume_changing_the_problem_is_refused_and_writes_nothing(tmp_path, capsys):
    run = tmp_path / "run"
    _ok(["train", "--run-dir", str(run), *TOY, "--steps", "512"], capsys)
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert main(["train", "--resume", str(run), "--set", "learning_rate=0.1"]) == 2
    assert "only total_steps" in _one_line_error(capsys)
    info = json.loads((run / "run.json").read_text())
    info["config"]["gamma"] = 0.5
    (run / "run.json").write_text(json.dumps(info))
    before["run.json"] = (run / "run.json").read_bytes()
    assert main(["train", "--resume", str(run), "--steps", "1024"]) == 2
    assert "no longer matches the problem" in _one_line_error(capsys)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    (run / "run.json").write_text("{not json")
    assert main(["train", "--resume", str(run)]) == 2
    assert "run.json: not valid JSON" in _one_line_error(capsys)


def test_resume_set_changes_the_stopping_rule_and_is_recorded(tmp_path, capsys):
    run = tmp_path / "run"
    _ok(["train", "--run-dir", str(run), *TOY, "--steps", "512"], capsys)
    _ok(["train", "--resume", str(run), "--set", "total_steps=1024"], capsys)
    assert json.loads((run / "run.json").read_text())["config"]["total_steps"] == 1024
    assert NumpyPolicy.load(run / "policy.npz").meta["samples"] == 1024
    rows = (run / "metrics.csv").read_text().splitlines()[1:]
    assert [r.split(",")[1] for r in rows] == ["1", "2"]  # 512 samples an iteration


def test_a_non_finite_update_stops_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    cfg = PPOConfig(task="toy", total_steps=2048, n_workers=1, envs_per_worker=4, rollout_steps=64, minibatch=128,
                    hidden=(8,))
    calls = []
    original = Trainer._values

    def poisoned(self, batch):
        calls.append(1)
        val, last, rew = original(self, batch)
        return (val * np.nan, last, rew) if len(calls) == 3 else (val, last, rew)

    monkeypatch.setattr(Trainer, "_values", poisoned)
    run = tmp_path / "run"
    with pytest.raises(GaitError, match=r"iteration 3: non-finite loss .* last good checkpoint .* is kept"):
        Trainer(cfg, run, progress=False).train()
    assert torch.load(run / "checkpoint.pt", weights_only=True)["iteration"] == 2
    policy = NumpyPolicy.load(run / "policy.npz")
    assert policy.meta["iteration"] == 2
    assert len((run / "metrics.csv").read_text().splitlines()) == 1 + 2


def test_steps_zero_is_an_error(tmp_path, capsys):
    assert main(["train", "--run-dir", str(tmp_path / "r"), "--steps", "0"]) == 2
    assert "argument --steps: expected an integer >= 1, found 0" in _one_line_error(capsys)
    assert not (tmp_path / "r").exists()


def test_kill_and_resume_reproduces_an_unbroken_run(tmp_path):
    """A real training killed with SIGKILL mid-run and resumed ends bit for bit where an unbroken
    run ends, having lost at most one iteration, with one metrics row per iteration."""
    steps = ["--steps", "10240", "--set", "anneal_steps=10240"]

    def launch(*argv):
        return subprocess.Popen([sys.executable, "-m", "gaitpredict.cli", "train", *argv], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, env=os.environ | {"PYTHONUNBUFFERED": "1"})

    killed = tmp_path / "killed"
    p = launch("--run-dir", str(killed), *TOY, *steps)
    deadline = time.time() + 120
    metrics = killed / "metrics.csv"
    while time.time() < deadline:
        if metrics.is_file() and len(metrics.read_text().splitlines()) >= 1 + 8:
            break
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()
    rows_before = len(metrics.read_text().splitlines()) - 1
    saved = torch.load(killed / "checkpoint.pt", weights_only=True)["iteration"]
    assert 8 <= rows_before < 20 and saved >= rows_before - 1  # at most one iteration lost
    assert launch("--resume", str(killed)).wait() == 0
    whole = tmp_path / "whole"
    assert launch("--run-dir", str(whole), *TOY, *steps).wait() == 0
    a, b = (NumpyPolicy.load(d / "policy.npz") for d in (killed, whole))
    for x, y in zip((*a.weights, *a.biases, a.obs_mean, a.obs_std), (*b.weights, *b.biases, b.obs_mean, b.obs_std)):
        np.testing.assert_array_equal(x, y)
    ra, rb = ([r.split(",")[:2] + r.split(",")[4:12] for r in (d / "metrics.csv").read_text().splitlines()]
              for d in (killed, whole))
    assert ra == rb and [r[1] for r in ra[1:]] == [str(i) for i in range(1, 21)]


def test_a_run_killed_before_its_first_checkpoint_starts_again_with_a_note(tmp_path, capsys):
    cfg = PPOConfig(task="toy", total_steps=512, n_workers=1, envs_per_worker=4, rollout_steps=64, minibatch=128,
                    hidden=(8,))
    run = tmp_path / "run"
    Trainer(cfg, run, progress=False).write_run_info()
    (run / "metrics.csv").write_text("steps,iteration\n256,1\n")  # a row written, its checkpoint not
    assert main(["train", "--resume", str(run)]) == 0
    assert "has no checkpoint yet (stopped in its first iteration): training from the start" in capsys.readouterr().err
    rows = (run / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("steps,iteration,wall_s") and [r.split(",")[1] for r in rows[1:]] == ["1", "2"]
