"""Subjects: names, the resolver, and ``subject add`` end to end on small files written here (a
treadmill trial and its GRF made from the built-in C0-1 cycle, on subject1's own .osim)."""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.cli import main
from gaitpredict.curves.fit import FitConfig
from gaitpredict.data import subject_build, subjects
from gaitpredict.errors import ConfigError, GaitError
from gaitpredict.model import skeleton
from tests.data.test_grf import write_loads

FAST_FIT = FitConfig(max_evaluations=30)
START = 0.25  # the trial starts a quarter of a cycle before the first right heel strike


def write_trial(path, curves, *, treadmill: bool, strides: float = 2.6, rate_hz: float = 100.0):
    """The cycle walked ``strides`` times as an IK .mot (degrees), from phase -START; on a treadmill
    the pelvis stays where it is (its progression removed)."""
    T = curves.stride_time_s
    t = np.arange(0.0, strides * T, 1.0 / rate_hz)
    phase = t / T - START
    q = curves.targets(phase)
    if treadmill:
        q[:, C.index("pelvis_tx")] -= curves.stride_length_m * (phase + START) - 0.6
    out = np.degrees(q)
    for n in C.TRANSLATIONS:
        out[:, C.index(n)] = q[:, C.index(n)]
    lines = ["Coordinates", "version=1", f"nRows={len(t)}", f"nColumns={len(C.COORDINATES) + 1}", "inDegrees=yes",
             "endheader", "\t".join(("time",) + C.COORDINATES)]
    lines += ["\t".join(f"{v:.8f}" for v in (ti, *row)) for ti, row in zip(t, out)]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_trial_grf(path, curves, *, strides: float = 2.6):
    """Both feet's GRF for ``write_trial``: 700 N in the first 60 % of each foot's cycle; the forces
    end after the second right heel strike (as in OpenSim's tutorial, they cover part of the trial)."""
    T = curves.stride_time_s
    t = np.arange(0.0, (START + 1.5) * T, 0.002)
    cols, data = ["time"], [t]
    for pre, shift, z in (("ground_force_", 0.0, 0.1), ("1_ground_force_", 0.5, -0.1)):
        f = np.where((t / T - START - shift) % 1.0 < 0.6, 700.0, 0.0)
        cols += [f"{pre}v{a}" for a in "xyz"] + [f"{pre}p{a}" for a in "xyz"]
        data += [0 * f, f, 0 * f, 0 * f, 0 * f, z + 0 * f]
    body = np.stack(data, axis=1)
    lines = [path.name, "version=1", f"nRows={len(t)}", f"nColumns={len(cols)}", "endheader", "\t".join(cols)]
    path.write_text("\n".join(lines + ["\t".join(f"{v:.6g}" for v in r) for r in body]) + "\n")
    return path


@pytest.fixture(scope="module")
def store(tmp_path_factory, falisse_cache):
    """A subjects directory with subject "walker" added from a treadmill trial and its GRF."""
    root = tmp_path_factory.mktemp("subjects")
    old = os.environ.get("GAITPREDICT_SUBJECTS")
    os.environ["GAITPREDICT_SUBJECTS"] = str(root)
    files = tmp_path_factory.mktemp("walker")
    c01 = subjects.library()[0]
    model = falisse_cache / "falisse2019" / "subject1.osim"
    trial = write_trial(files / "walk_ik.mot", c01, treadmill=True)
    grf = write_trial_grf(files / "walk_grf.mot", c01)
    loads = write_loads(files / "walk_grf.xml")
    record = subject_build.add("walker", model, [trial], grf=[grf], loads=loads, fit_cfg=FAST_FIT, workers=1)
    yield {"root": root, "record": record, "model": model, "trial": trial, "grf": grf, "files": files, "c01": c01}
    if old is None:
        os.environ.pop("GAITPREDICT_SUBJECTS", None)
    else:
        os.environ["GAITPREDICT_SUBJECTS"] = old


@pytest.mark.parametrize("name", ["../x", "a/b", "", ".hidden", "-x", "x" * 65, "naïve", "a b"])
def test_bad_names_are_refused_everywhere(name):
    assert not subjects.valid_name(name)
    with pytest.raises(GaitError, match="subject name"):
        subjects.check_name(name)
    with pytest.raises(ConfigError, match="subject"):
        skeleton.ModelConfig(subject=name)


def test_unknown_subject_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GAITPREDICT_SUBJECTS", str(tmp_path))
    assert main(["simulate", "--subject", "nobody", "--cycles", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "subject 'nobody': not in the data cache" in err and str(tmp_path / "nobody") in err
    assert main(["simulate", "--subject", "../etc", "--cycles", "1"]) == 2
    assert "expected built-in or a subject name" in capsys.readouterr().err


@pytest.mark.parametrize("record", ['{}', '{"name": "x", "cycles": [{"name": "C0-1"}]}',
                                    '{"name": "x", "cycles": [], "files": [{"role": "model"}]}',
                                    '{"name": "x", "cycles": [{"name": "C0-1", "stride_time_s": "1.1", "stride_length_m": 1}]}'])
def test_a_corrupted_subject_record_is_one_line(tmp_path, monkeypatch, capsys, record):
    monkeypatch.setenv("GAITPREDICT_SUBJECTS", str(tmp_path))
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "subject.json").write_text(record)
    for argv in (["subject", "show", "x"], ["subject", "list"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "subject.json: expected a subject record" in err


def test_figures_without_a_body_are_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GAITPREDICT_SUBJECTS", str(tmp_path))
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "subject.json").write_text('{"name": "x", "cycles": []}')
    fig = json.loads(skeleton.FIGURES.read_text())
    del fig["bodies"]["torso"]
    (tmp_path / "x" / "figures.json").write_text(json.dumps(fig))
    with pytest.raises(GaitError, match="figures.json: body torso: missing"):
        subjects.figures("x")
    fig["bodies"]["torso"] = {"mass": 1.0}
    (tmp_path / "x" / "figures.json").write_text(json.dumps(fig))
    with pytest.raises(GaitError, match="figures.json: body torso: missing, or without"):
        subjects.figures("x")


def test_loads_without_grf_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GAITPREDICT_SUBJECTS", str(tmp_path))
    argv = ["subject", "add", "x", "--model", "m.osim", "--trials", "t.mot", "--loads", "g.xml"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected --grf too" in err and not list(tmp_path.iterdir())


def test_add_cuts_at_the_grf_then_the_kinematics_and_undoes_the_treadmill(store):
    rec, c01 = store["record"], store["c01"]
    rows = rec["cycles"]
    assert [r["name"] for r in rows] == ["C0-1", "C0-2"]
    T = c01.stride_time_s
    # the first strike from the GRF (at START x T), the next from the GRF too, the last from the kinematics
    assert rows[0]["start_s"] == pytest.approx(START * T, abs=0.011)
    assert rows[0]["end_s"] == pytest.approx((START + 1) * T, abs=0.011)
    assert rows[1]["end_s"] == pytest.approx((START + 2) * T, abs=0.05)
    assert any("from the kinematics at" in n for n in rec["notes"])
    # the belt undone: stride lengths those of the cycle the trial was made from, not about 0
    for r in rows:
        assert r["stride_length_m"] == pytest.approx(c01.stride_length_m, rel=0.1)
    assert any("treadmill trial" in n for n in rec["notes"])
    # measured GRF only for the cycle the forces cover
    assert [r["measured_grf"] for r in rows] == [True, False]
    g = subjects.measured_grf_bw("walker")
    assert g.shape == (1, 100) and g.max() == pytest.approx(700.0 / (rec["total_mass_kg"] * 9.81), rel=1e-6)
    assert [f["role"] for f in rec["files"]] == ["model", "trial", "grf", "loads"]
    assert rec["files"][1]["sha256"] == subject_build._sha256(store["trial"])
    assert all(r["fit_worst_deg"] < 10 for r in rows)


def test_overground_trial_is_not_moved(store, tmp_path):
    c01 = store["c01"]
    trial = write_trial(tmp_path / "over_ik.mot", c01, treadmill=False)
    rec = subject_build.add("over", store["model"], [trial], fit_cfg=FAST_FIT, workers=1, root=tmp_path)
    assert not any("treadmill" in n for n in rec["notes"])
    assert len(rec["cycles"]) == 2  # cut at kinematic heel strikes
    for r in rec["cycles"]:
        assert r["stride_length_m"] == pytest.approx(c01.stride_length_m, rel=0.02)
        assert not r["measured_grf"]
    assert subjects.measured_grf_bw("over", root=tmp_path) is None


def test_resolver_gives_the_subject_everywhere(store):
    from gaitpredict.policy.collect import make_envs
    from gaitpredict.policy.env import EnvConfig
    from gaitpredict.predict.evaluate import load_reference
    from gaitpredict.sim.config import SimConfig
    from gaitpredict.sim.simulator import Simulator

    lib = subjects.library("walker")
    assert [c.name for c in lib] == ["C0-1", "C0-2"] and lib[0].stride_time_s != subjects.library()[0].stride_time_s
    cfg = skeleton.ModelConfig(subject="walker")
    m = skeleton.load_model(cfg)
    assert float(m.body_mass.sum()) == pytest.approx(store["record"]["total_mass_kg"], abs=1e-3)
    assert load_reference("C0-2", "walker").stride_time_s == lib[1].stride_time_s
    with pytest.raises(GaitError, match="of subject walker"):
        load_reference("C0-3", "walker")
    envs = make_envs("imitation", "1-2", EnvConfig(sim=SimConfig(model=cfg)), 1)
    assert [c.stride_time_s for c in envs[0].curves] == [c.stride_time_s for c in lib]
    r = Simulator(SimConfig(model=cfg)).run(lib[0], cycles=1)
    assert r.steps > 0


def test_scenario_subject_and_cli(store, capsys, tmp_path):
    from gaitpredict.scenarios import files as S
    from gaitpredict.scenarios.schema import compile_scenario

    scenario, _ = S.load(S.DEFAULT, ["subject=walker"])
    cfg = compile_scenario(scenario)
    assert cfg.scenario.sim.model.subject == "walker"
    from gaitpredict import config as config_util

    back = config_util.from_dict(type(cfg), json.loads(json.dumps(config_util.to_dict(cfg))))
    assert back.scenario.sim.model.subject == "walker"  # what resume and reports read
    assert main(["subject", "list"]) == 0
    out = capsys.readouterr().out
    assert "built-in" in out and "walker" in out
    assert main(["subject", "show", "walker", "--plot", str(tmp_path / "w.png")]) == 0
    out = capsys.readouterr().out
    assert "C0-2" in out and "fit_worst_deg" in out and "note: " in out and (tmp_path / "w.png").stat().st_size > 0
    assert main(["simulate", "--subject", "walker", "--cycle", "2", "--cycles", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["subject"] == "walker"
    assert main(["subject", "add", "walker", "--model", str(store["model"]), "--trials", str(store["trial"])]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["subject", "add", "w2", "--model", str(store["model"]), "--trials", str(store["trial"]),
                 "--grf", str(store["grf"]), str(store["grf"])]) == 2
    assert "2 GRF file(s) for 1 trial(s)" in capsys.readouterr().err
    assert not (store["root"] / "w2").exists()
    bad = store["files"] / "bad.osim"
    bad.write_text("<OpenSimDocument><Model>")
    assert main(["subject", "add", "w3", "--model", str(bad), "--trials", str(store["trial"])]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.osim:1: malformed XML" in err
    assert sorted(p.name for p in store["root"].iterdir()) == ["walker"]  # no half subject left behind


def test_train_and_evaluate_policy_take_the_subject(store, monkeypatch, tmp_path, capsys):
    from gaitpredict.policy import ppo

    root = copy_subject(store, tmp_path, monkeypatch)
    seen = {}

    class FakeTrainer:
        def __init__(self, cfg, run_dir):
            seen["cfg"], seen["run_dir"] = cfg, run_dir

        def train(self, resume=False):
            seen["policy"] = random_policy(samples=4096)
            return seen["policy"]

    monkeypatch.setattr(ppo, "Trainer", FakeTrainer)
    assert main(["train", "--subject", "walker", "--init", "shipped", "--run-dir", str(tmp_path / "ft")]) == 0
    assert f"stored as subject walker's own policy: {root / 'walker' / 'policy.npz'}" in capsys.readouterr().out
    np.testing.assert_array_equal(subjects_policy("walker").weights[0], seen["policy"].weights[0].astype(np.float32))
    cfg = seen["cfg"]
    assert cfg.env.sim.model.subject == "walker" and cfg.clips == "1-2"  # every cycle of the subject
    assert cfg.init_from == "shipped" and cfg.learning_rate == 1e-4 and cfg.env.variation_share == 0.5
    assert main(["train", "--subject", "walker", "--init", "shipped", "--set", "learning_rate=0.0003",
                 "--run-dir", str(tmp_path / "ft2")]) == 0
    assert seen["cfg"].learning_rate == 3e-4  # --set wins over the fine-tuning defaults
    capsys.readouterr()
    assert main(["train", "--run-dir", str(tmp_path / "c0")]) == 0
    assert seen["cfg"].env.sim.model.subject == "built-in" and seen["cfg"].clips == "1-8" and seen["cfg"].init_from == ""
    assert "stored as" not in capsys.readouterr().out  # the built-in subject's policy is the shipped one
    assert main(["evaluate-policy", "shipped", "--subject", "walker", "--cycles", "1", "--json"]) == 0
    out, err = capsys.readouterr()
    assert [r["cycle"] for r in json.loads(out)["rows"]] == ["C0-1", "C0-2"]
    assert err == f"note: the shipped policy, not subject walker's own ({root / 'walker' / 'policy.npz'}; policy " \
        "'subject' uses it)\n"


def copy_subject(store, tmp_path, monkeypatch) -> Path:
    """A subjects directory of its own holding a copy of "walker" (without a policy), made current."""
    root = tmp_path / "subjects"
    shutil.copytree(store["root"] / "walker", root / "walker")
    for f in (subjects.POLICY_FILE, subjects.POLICY_INFO):
        (root / "walker" / f).unlink(missing_ok=True)
    monkeypatch.setenv("GAITPREDICT_SUBJECTS", str(root))
    return root


def random_policy(*, seed: int = 0, n_obs: int | None = None, n_act: int | None = None, samples: int = 2048):
    """A policy as the trainer exports one (``Trainer.export``'s metadata), random weights of the
    simulator's sizes unless told otherwise."""
    from gaitpredict.policy.mlp import NumpyPolicy
    from gaitpredict.predict.evaluate import ACTION_SIZE, OBS_SIZE

    rng = np.random.default_rng(seed)
    n_obs, n_act = n_obs or OBS_SIZE, n_act or ACTION_SIZE
    sizes = (n_obs, 16, n_act)
    weights = tuple(rng.normal(0, 0.1, (a, b)) for a, b in zip(sizes[:-1], sizes[1:]))
    biases = tuple(rng.normal(0, 0.1, b) for b in sizes[1:])
    meta = {"trained_on": "1-2", "seed": seed, "samples": samples, "init_from": "shipped", "wall_s": 1.0,
            "iteration": 1, "hidden": [16], "git": "0123456789abcdef"}
    return NumpyPolicy(rng.normal(0, 1, n_obs), rng.uniform(0.5, 2.0, n_obs), weights, biases, meta)


def subjects_policy(name: str):
    from gaitpredict.predict.evaluate import load_policy

    return load_policy("subject", name)


@pytest.fixture
def own(store, tmp_path, monkeypatch):
    """A copy of "walker" with a policy of its own, stored as ``train --subject`` stores it."""
    root = copy_subject(store, tmp_path, monkeypatch)
    policy = random_policy(seed=5, samples=8192)
    path = subjects.store_policy("walker", policy, run_dir=tmp_path / "train-walker")
    return {"root": root, "policy": policy, "path": path, "run_dir": tmp_path / "train-walker"}


def test_the_subject_policy_is_stored_with_its_provenance(own, capsys):
    path = own["path"]
    assert path == own["root"] / "walker" / "policy.npz" and subjects.policy_file("walker") == path
    info = json.loads((path.parent / "policy.json").read_text())
    meta = own["policy"].meta
    assert info["run_dir"] == str(own["run_dir"].resolve()) and info["samples"] == meta["samples"]
    assert info["git"] == meta["git"] and info["init_from"] == meta["init_from"] and info["subject"] == "walker"
    assert info["sha256"] == subjects.file_sha256(path) and subjects.policy_info("walker")["matches"]
    back = subjects_policy("walker")
    for w, v in zip(back.weights, own["policy"].weights):
        np.testing.assert_array_equal(w, v.astype(np.float32))
    assert not list(path.parent.glob(".*"))  # no temporary file left beside it
    assert subjects.policy_file(subjects.BUILT_IN) is None
    with pytest.raises(GaitError, match="built-in subject's policy is the shipped one"):
        subjects.store_policy(subjects.BUILT_IN, own["policy"], run_dir=own["run_dir"])
    assert main(["subject", "show", "walker"]) == 0
    out = capsys.readouterr().out
    assert f"policy: own, {path} ({meta['samples']:,} samples from run {own['run_dir'].resolve()}" in out
    assert main(["subject", "list"]) == 0
    assert f"own ({meta['samples']:,} samples)" in capsys.readouterr().out
    # a provenance that no longer describes the file (a store cut off between its two files) is said
    (path.parent / "policy.json").write_text(json.dumps(info | {"sha256": "0" * 64}))
    assert main(["subject", "show", "walker"]) == 0
    assert "does not describe this file" in capsys.readouterr().out
    path.unlink()
    assert subjects.policy_info("walker") is None
    assert main(["subject", "show", "walker"]) == 0
    assert "policy: none of its own" in capsys.readouterr().out


def test_policy_resolution_rules_and_their_notes(own, tmp_path, capsys):
    from gaitpredict.predict.evaluate import resolve_policy

    path = str(own["path"])
    used, note = resolve_policy("subject", "walker")
    assert used == path and note.startswith(f"subject walker's own policy: {path} (8,192 samples from run ")
    used, note = resolve_policy("shipped", "walker")  # the word keeps its meaning, and says what it passes over
    assert used == "shipped" and path in note and "policy 'subject' uses it" in note
    assert resolve_policy(str(tmp_path / "p.npz"), "walker") == (str(tmp_path / "p.npz"), None)  # a path wins
    assert resolve_policy("subject", subjects.BUILT_IN) == ("shipped", None)
    assert resolve_policy("shipped", subjects.BUILT_IN) == ("shipped", None)
    other = tmp_path / "other.npz"
    random_policy(seed=9).save(other)
    assert main(["simulate", "--subject", "walker", "--cycles", "1", "--policy", "subject", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["policy"] == path and err == f"note: {resolve_policy('subject', 'walker')[1]}\n"
    assert main(["simulate", "--subject", "walker", "--cycles", "1", "--policy", str(other), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["policy"] == str(other) and err == ""
    assert main(["evaluate-policy", "--subject", "walker", "--cycles", "1", "--json"]) == 0  # the default: "subject"
    out, err = capsys.readouterr()
    assert json.loads(out)["samples"] == own["policy"].meta["samples"] and "subject walker's own policy" in err
    own["path"].unlink()
    used, note = resolve_policy("subject", "walker")
    assert used == "shipped" and "has no policy of its own" in note
    assert resolve_policy("shipped", "walker") == ("shipped", None)


def test_a_prediction_records_the_policy_file_it_uses(own, tmp_path, capsys):
    from gaitpredict import config as config_util
    from gaitpredict.predict import run as R
    from gaitpredict.predict.evaluate import ScenarioConfig
    from gaitpredict.rundir import problem_hash
    from gaitpredict.scenarios import files as S
    from gaitpredict.scenarios.schema import compile_scenario

    path = str(own["path"])
    scenario, _ = S.load(S.DEFAULT, ["subject=walker"])
    assert scenario.policy == "subject"  # the default
    cfg = compile_scenario(scenario)
    assert cfg.scenario.policy == path and cfg.scenario.policy_sha256 == subjects.file_sha256(own["path"])
    shipped = compile_scenario(S.load(S.DEFAULT, ["subject=walker", "policy=shipped"])[0])
    assert shipped.scenario.policy == "shipped" and shipped.scenario.policy_sha256 == ""
    assert R.problem_of(cfg) != R.problem_of(shipped)
    # runs recorded before the digest existed keep their hash
    before = config_util.to_dict(shipped)
    del before["scenario"]["policy_sha256"]
    assert ScenarioConfig().policy_sha256 == "" and problem_hash(before, free=R.RESUMABLE) == R.problem_of(shipped)
    run = tmp_path / "run"
    small = ["--set", "search.max_generations=1", "--set", "search.popsize=4", "--set", "cycles=2",
             "--set", "scored_cycles=2", "--no-robustness", "--no-report", "--executor", "serial"]
    assert main(["predict", "--subject", "walker", "--run-dir", str(run), *small]) == 0
    out, err = capsys.readouterr()
    assert "best objective" in out and f"note: subject walker's own policy: {path}" in err
    recorded = json.loads((run / "config.json").read_text())["scenario"]
    assert recorded["policy"] == path and recorded["policy_sha256"] == subjects.file_sha256(own["path"])
    assert json.loads((run / "run.json").read_text())["problem_sha256"] == R.problem_of(R.load_config(run))
    # the subject's policy trained again: the run does not resume on another policy
    subjects.store_policy("walker", random_policy(seed=6), run_dir=tmp_path / "again")
    assert main(["predict", "--resume", str(run), "--set", "max_generations=2", "--no-robustness", "--no-report",
                 "--executor", "serial"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: not the policy file this run was started with" in err


def _pickle_bomb(marker: Path) -> bytes:
    import pickle

    class Bomb:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    return pickle.dumps({"obs_mean": Bomb()})


@pytest.mark.parametrize("kind", ["corrupt", "truncated", "observations", "actions", "pickle", "object array"])
def test_a_bad_subject_policy_is_one_line_naming_it(own, tmp_path, capsys, kind):
    from gaitpredict.predict.evaluate import ACTION_SIZE, OBS_SIZE

    path = own["path"]
    marker = tmp_path / "unpickled"
    if kind == "corrupt":
        path.write_bytes(b"not a zip file at all")
    elif kind == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif kind == "observations":
        random_policy(n_obs=OBS_SIZE - 3).save(path)
    elif kind == "actions":
        random_policy(n_act=ACTION_SIZE + 1).save(path)
    elif kind == "pickle":
        path.write_bytes(_pickle_bomb(marker))
    else:
        arrays = random_policy().arrays() | {"obs_mean": np.array([object()], dtype=object)}
        with open(path, "wb") as f:
            np.savez(f, **arrays)
    for argv in (["simulate", "--subject", "walker", "--cycles", "1", "--policy", "subject"],
                 ["evaluate-policy", "--subject", "walker", "--cycles", "1"],
                 ["predict", "--subject", "walker", "--run-dir", str(tmp_path / "run"), "--no-robustness"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and "Traceback" not in err, err
    assert not marker.exists()  # never unpickled
    if "pickle" in kind or "object" in kind:
        assert "pickled (object) data, which is never loaded" in err
    assert not (tmp_path / "run" / "config.json").exists()
    assert main(["subject", "show", "walker"]) == 0
    assert f"policy: unusable: {path}" in capsys.readouterr().out


def test_training_stores_the_policy_only_at_the_end_of_its_budget(store, tmp_path, monkeypatch, capsys):
    """The toy task through ``train --subject``: a run cut off before its budget stores nothing;
    the ``--resume`` that finishes it stores its policy."""
    from gaitpredict.policy import ppo

    root = copy_subject(store, tmp_path, monkeypatch)
    run = tmp_path / "train"
    save = ppo.Trainer.save_checkpoint

    def cut_off(self, *a, **k):  # killed right after its first checkpoint
        save(self, *a, **k)
        if self.steps < self.cfg.total_steps:
            raise KeyboardInterrupt

    monkeypatch.setattr(ppo.Trainer, "save_checkpoint", cut_off)
    toy = ["--set", "task=toy", "--set", "n_workers=1", "--set", "envs_per_worker=8", "--set", "rollout_steps=128",
           "--set", "minibatch=256", "--set", "hidden=16,16", "--set", "checkpoint_every_s=0"]
    assert main(["train", "--subject", "walker", "--steps", "2048", "--run-dir", str(run), *toy]) == 130
    assert (run / "checkpoint.pt").is_file() and subjects.policy_file("walker") is None
    assert "stored as" not in capsys.readouterr().out
    monkeypatch.setattr(ppo.Trainer, "save_checkpoint", save)
    stored = root / "walker" / "policy.npz"
    assert main(["train", "--resume", str(run), "--steps", "1024"]) == 0  # stopped early on purpose: its budget now
    assert f"stored as subject walker's own policy: {stored}" in capsys.readouterr().out
    assert subjects.policy_info("walker")["samples"] == 1024
    assert main(["train", "--resume", str(run), "--steps", "2048"]) == 0
    assert f"stored as subject walker's own policy: {stored}" in capsys.readouterr().out
    info = subjects.policy_info("walker")
    assert info["matches"] and info["samples"] == 2048 and info["run_dir"] == str(run.resolve())
    assert info["init_from"] == "" and info["trained_on"] == "1-2"
    from gaitpredict.policy.mlp import NumpyPolicy

    ran, kept = NumpyPolicy.load(run / "policy.npz"), NumpyPolicy.load(stored)
    for w, v in zip(ran.weights, kept.weights):
        np.testing.assert_array_equal(w, v)
    np.testing.assert_array_equal(ran.obs_mean, kept.obs_mean)


def test_opensim_tutorial_subject(tmp_path, monkeypatch, capsys):
    """OpenSim's gait tutorial subject (the opensim-gait2392 dataset), through the command line."""
    from tests.model.test_osim import _cache_file

    files = {n: _cache_file("opensim-gait2392", n) for n in ("subject01_simbody.osim", "subject01_walk1_ik.mot",
                                                            "subject01_walk1_grf.mot", "subject01_walk1_grf.xml")}
    monkeypatch.setenv("GAITPREDICT_SUBJECTS", str(tmp_path))
    assert main(["subject", "add", "s01", "--model", str(files["subject01_simbody.osim"]),
                 "--trials", str(files["subject01_walk1_ik.mot"]), "--grf", str(files["subject01_walk1_grf.mot"]),
                 "--loads", str(files["subject01_walk1_grf.xml"]), "--fit-evaluations", "30", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "72.60 kg (72.60 kg in MuJoCo), 2 cycle(s)" in out
    rec = subjects.info("s01")
    assert [(c["start_s"], c["end_s"]) for c in rec["cycles"]] == [(0.6167, 1.85), (1.85, 3.05)]
    assert [c["measured_grf"] for c in rec["cycles"]] == [True, False]
    for c in rec["cycles"]:  # a treadmill trial: about 0.01 m before the belt is undone
        assert 1.3 < c["stride_length_m"] < 1.45 and 1.0 < c["speed_m_s"] < 1.25
    assert any("treadmill trial: the right heel moves at 1.12 m/s" in n for n in rec["notes"])
