"""Subjects: names, the resolver, and ``subject add`` end to end on small files written here (a
treadmill trial and its GRF made from the built-in C0-1 cycle, on subject1's own .osim)."""

import json
import os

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

    seen = {}

    class FakeTrainer:
        def __init__(self, cfg, run_dir):
            seen["cfg"], seen["run_dir"] = cfg, run_dir

        def train(self, resume=False):
            return None

    monkeypatch.setattr(ppo, "Trainer", FakeTrainer)
    assert main(["train", "--subject", "walker", "--init", "shipped", "--run-dir", str(tmp_path / "ft")]) == 0
    cfg = seen["cfg"]
    assert cfg.env.sim.model.subject == "walker" and cfg.clips == "1-2"  # every cycle of the subject
    assert cfg.init_from == "shipped" and cfg.learning_rate == 1e-4 and cfg.env.variation_share == 0.5
    assert main(["train", "--subject", "walker", "--init", "shipped", "--set", "learning_rate=0.0003",
                 "--run-dir", str(tmp_path / "ft2")]) == 0
    assert seen["cfg"].learning_rate == 3e-4  # --set wins over the fine-tuning defaults
    assert main(["train", "--run-dir", str(tmp_path / "c0")]) == 0
    assert seen["cfg"].env.sim.model.subject == "built-in" and seen["cfg"].clips == "1-8" and seen["cfg"].init_from == ""
    capsys.readouterr()
    assert main(["evaluate-policy", "shipped", "--subject", "walker", "--cycles", "1", "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert [r["cycle"] for r in table["rows"]] == ["C0-1", "C0-2"]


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
