"""Scenario files: the built-ins, the reader and writer, one source of truth for a device's angle,
and one test per kind of bad file."""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from gaitpredict.errors import GaitError
from gaitpredict.predict.run import PredictConfig
from gaitpredict.scenarios import files
from gaitpredict.scenarios.schema import Scenario, compile_scenario
from gaitpredict.sim.condition import STOP_MARGIN_DEG

DOCS = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"
BUILTIN = ("knee_brace", "stiff_knee_paper", "afo_right", "knee_brace_bilateral", "hip_flexion_limit_right",
           "leg_length_left_2cm", "plantarflexor_weakness_right", "added_mass_right_shank_2kg")


def test_the_built_in_scenarios_are_shipped():
    assert set(files.builtin_names()) == set(BUILTIN)


@pytest.mark.parametrize("name", BUILTIN)
def test_each_built_in_compiles_and_survives_a_round_trip(name):
    scenario, text = files.load(name)
    assert scenario.name == name and len(scenario.description) > 200  # the reasoning is written down
    again = files.parse(files.dump(scenario), "dumped")
    assert again == scenario
    cfg = compile_scenario(scenario)
    assert cfg.scenario.name == name and cfg.scenario.space.size >= 40
    assert cfg.scenario.objective.terms[0].name == "failure"


def test_the_default_scenario_is_the_default_prediction():
    """knee_brace compiles to exactly the config the prediction ran on before scenarios were files."""
    assert compile_scenario(files.load("knee_brace")[0]) == PredictConfig()


def test_a_brace_angle_in_the_file_sets_the_device_and_the_scored_target(tmp_path):
    from gaitpredict.predict.evaluate import Context

    text = files.source_of("knee_brace")[1].replace("min_deg = -20.0", "min_deg = -30.0")
    path = tmp_path / "brace30.toml"
    path.write_text(text)
    cfg = compile_scenario(files.load(str(path))[0]).scenario
    assert cfg.sim.condition.limits_deg() == {"knee_angle_r": (-30.0, np.inf)}
    knee = [t for t in cfg.objective.terms if t.name == "constraint"]
    assert [dict(t.params)["limit"] for t in knee] == [-30.0]
    ctx = Context(cfg)  # and the simulated knee stops there, engaging the stop's margin before it
    j = ctx.sim.model.joint("knee_angle_r").id
    assert ctx.sim.model.jnt_range[j, 0] == pytest.approx(np.radians(-30.0 + STOP_MARGIN_DEG))
    # the same through --set
    cfg = compile_scenario(files.load("knee_brace", ["condition.stops.0.min_deg=-25"])[0]).scenario
    assert [dict(t.params)["limit"] for t in cfg.objective.constraints] == [-25.0]


def test_the_heading_feedback_reaches_the_simulated_controller():
    from gaitpredict.predict.evaluate import Context

    assert compile_scenario(files.load("knee_brace")[0]).scenario.sim.steer_gain == 0.0
    cfg = compile_scenario(files.load("knee_brace", ["steer_gain=0.4"])[0]).scenario
    assert cfg.sim.steer_gain == 0.4 and Context(cfg).sim.cfg.steer_gain == 0.4
    with pytest.raises(GaitError, match=r"steer_gain: expected a value in \[0.0, 5.0\]"):
        files.load("knee_brace", ["steer_gain=-0.4"])


def test_the_files_own_constraint_overrides_the_devices():
    scenario = files.load("knee_brace")[0]
    from gaitpredict.scenarios.schema import Constraint

    own = dataclasses.replace(scenario, objective=dataclasses.replace(
        scenario.objective, constraints=(Constraint("knee_angle_r", "minimum", at_least=-22.0, tolerance=1.0),)))
    cons = compile_scenario(own).scenario.objective.constraints
    assert [dict(t.params)["limit"] for t in cons] == [-22.0]
    none = dataclasses.replace(scenario, objective=dataclasses.replace(scenario.objective, device_constraints=False))
    assert compile_scenario(none).scenario.objective.constraints == ()


def test_a_lock_sets_a_constraint_either_side_within_its_tolerance():
    cons = compile_scenario(files.load("afo_right")[0]).scenario.objective.constraints
    assert [(dict(t.params)["measure"], dict(t.params)["limit"], dict(t.params)["tolerance"]) for t in cons] == [
        ("minimum", 0.0, 1.0), ("peak", 0.0, 1.0)]


def _write(tmp_path, text: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return str(path)


_MINIMAL = '''name = "x"
title = "x"
[search]
coordinates = [{ name = "pelvis_list", low = -5.0, high = 5.0 }]
'''


@pytest.mark.parametrize("text,match", [
    ("name = [", r"not valid TOML"),
    ("cylces = 12\n" + _MINIMAL, r"cylces: unknown key \(did you mean 'cycles'\?\)"),
    (_MINIMAL.replace("[search]", "[serach]"), r"serach: unknown key \(did you mean 'search'\?\)"),
    (_MINIMAL + "[[condition.stops]]\ncoordinate = 'knee_angel_r'\nmin_deg = -20\n",
     r"condition.stops\[0\].coordinate: expected an actuated coordinate.*did you mean 'knee_angle_r'"),
    (_MINIMAL.replace("pelvis_list", "pelvis_lst"), r"search.coordinates\[0\].name: expected a coordinate of the model.*"
     r"did you mean 'pelvis_list'"),
    (_MINIMAL + "[[condition.added_masses]]\nsegment = 'shank_r'\nkg = 2\n",
     r"condition.added_masses\[0\].segment: expected a segment of the model"),
    (_MINIMAL + "[[condition.torque_limits]]\ncoordinate = 'ankle_angle_r'\nfraction = 30\n",
     r"condition.torque_limits\[0\].fraction: expected a value in \[0.0, 1.0\], found 30.0 \(a fraction"),
    (_MINIMAL + "[condition.sole]\nleft_cm = 20\n", r"condition.sole.left_cm: expected a value in \[0.0, 10.0\]"),
    (_MINIMAL + "[[condition.stops]]\ncoordinate = 'knee_angle_r'\nmin_deg = -0.35\nmax_deg = -0.5\n",
     r"condition.stops\[0\]: JointStop knee_angle_r: expected min_deg < max_deg"),
    (_MINIMAL + "[[condition.stops]]\ncoordinate = 'knee_angle_r'\nmin_deg = -20\n"
     "[[condition.locks]]\ncoordinate = 'knee_angle_r'\nangle_deg = -40\n", r"excludes its lock at -40.0 deg"),
    (_MINIMAL + "[[condition.locks]]\ncoordinate = 'knee_angle_r'\nangle_deg = 150\n",
     r"outside the model's range of motion"),
    (_MINIMAL.replace('[{ name = "pelvis_list", low = -5.0, high = 5.0 }]', "[]"), r"an empty modification space"),
    (_MINIMAL.replace('low = -5.0, high = 5.0', "low = 5.0, high = -5.0"), r"expected low < high"),
    (_MINIMAL.replace('name = "x"\n', ""), r"name: missing \(required\)"),
    ('name = "x"\ntitle = "x"\n', r"search: missing \(required\)"),
    (_MINIMAL + "[[objective.constraints]]\ncoordinate = 'knee_angle_r'\nmeasure = 'peak'\n",
     r"expected exactly one of at_most and at_least"),
    (_MINIMAL + "[[objective.constraints]]\ncoordinate = 'knee_angle_r'\nmeasure = 'max'\nat_most = 1\n",
     r"objective.constraints\[0\].measure: expected one of peak, minimum, range"),
    (_MINIMAL + "[objective]\nfailure_weight = -3\n", r"objective.failure_weight: expected more than 0"),
    (_MINIMAL.replace("[search]", "[search]\nmax_minutes = nan"), r"search.max_minutes: expected a finite number"),
    (_MINIMAL.replace("[search]", "[search]\nrestarts = 'ipoop'"), r"search.restarts: .*did you mean 'ipop'"),
    ("cycles = 1000000000000\n" + _MINIMAL, r"cycles: expected a value in \[1, 100\]"),
    ('subject = "me"\n' + _MINIMAL, r"subject 'me': not in the data cache .*gaitpredict subject add me"),
    ('subject = "../me"\n' + _MINIMAL, r"subject: expected built-in or a subject name"),
    (_MINIMAL.replace('title = "x"', "title = 3"), r"title: expected a string, found 3"),
    (_MINIMAL + "[[condition.stops]]\ncoordinate = 'knee_angle_r'\nmin_deg = 'none'\n",
     r"condition.stops\[0\].min_deg: expected a number, found 'none'"),
    (_MINIMAL.replace('name = "x"', 'name = "../escape"'), r"name: expected a name of letters, digits"),
    (_MINIMAL.replace('name = "x"', 'name = "a/b"'), r"name: expected a name of letters, digits"),
    (_MINIMAL + "description = " + "[" * 3000 + "]" * 3000 + "\n", r"nested too deeply"),
    (_MINIMAL.replace("[search]", 'reference = "C0-12"\n[search]'), r"reference: reference 'C0-12': not a library"),
    (_MINIMAL.replace("[search]", 'policy = "nope.npz"\n[search]'), r"policy: "),
])
def test_a_bad_scenario_file_is_one_line_naming_file_and_key(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(GaitError, match=match) as exc:
        files.load(path)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(path)


def test_files_from_other_editors_and_odd_paths(tmp_path):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + _MINIMAL.encode())
    assert files.load(str(bom))[0].name == "x"  # a byte-order mark is not corruption
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(GaitError, match="a directory, not a scenario file"):
        files.load(str(tmp_path / "dir.toml"))
    with pytest.raises(GaitError, match="expected a built-in scenario name or a .toml file"):
        files.load("")


def test_written_files_read_back_whatever_their_text():
    scenario = dataclasses.replace(files.load("afo_right")[0], title='a "quoted"\u0007 bell\\', description="x\x01y\n\tz")
    assert files.parse(files.dump(scenario), "dumped") == scenario


def test_a_new_copy_keeps_the_source_text_and_takes_new_sections(tmp_path, capsys):
    from gaitpredict.cli import main

    out = tmp_path / "mine.toml"
    assert main(["scenarios", "new", "mine", "--from", "afo_right", "--out", str(out)]) == 0
    text = out.read_text()
    assert text == files.source_of("afo_right")[1].replace('name = "afo_right"', 'name = "mine"')
    out.write_text(text + '\n[[condition.stops]]\ncoordinate = "knee_angle_r"\nmin_deg = -30.0\n')
    assert files.load(str(out))[0].condition.stops[0].min_deg == -30.0
    assert main(["scenarios", "new", "mine2", "--out", str(tmp_path / "mine2.txt")]) == 2
    assert main(["scenarios", "new", "mine", "--out", str(out)]) == 2  # never over a file
    assert out.read_text().endswith("min_deg = -30.0\n")


def test_a_held_coordinate_outside_the_space_tracks_a_reference_within_its_device():
    from gaitpredict.predict.evaluate import held_reference, load_reference

    cfg = compile_scenario(files.load("afo_right", ["condition.locks.0.angle_deg=-10"])[0]).scenario
    ankle = held_reference(cfg).targets(np.linspace(0, 1, 200))[:, 6 + 4]  # ankle_angle_r
    assert np.degrees(ankle).max() <= -10.0 + 1e-9 and np.degrees(ankle).min() >= -10.0 - 1e-9
    free = load_reference(cfg.reference).targets(np.linspace(0, 1, 200))[:, 6 + 4]
    assert np.degrees(free).max() > 10.0  # the reference itself swings past it
    as_given = compile_scenario(files.load("afo_right", ["search.start=reference"])[0]).scenario
    np.testing.assert_array_equal(held_reference(as_given).values, load_reference(cfg.reference).values)


def test_an_unknown_scenario_name_suggests_the_closest():
    with pytest.raises(GaitError, match=r"did you mean 'knee_brace'"):
        files.load("knee_brase")
    with pytest.raises(GaitError, match=r"no such scenario file"):
        files.load("/nonexistent/x.toml")


def _docs_example() -> str:
    """The scenario file that docs/scenarios.md walks a new user through."""
    blocks = re.findall(r"```toml\n(.*?)```", DOCS.read_text(), re.S)
    assert blocks, "docs/scenarios.md has no TOML example"
    return blocks[0]


def test_every_key_of_the_schema_is_documented():
    text = DOCS.read_text()
    from gaitpredict.sim import condition

    for cls in (Scenario, condition.ConditionConfig, condition.JointStop, condition.JointLock, condition.TorqueLimit,
                condition.AddedMass, condition.Sole, *_sections()):
        for f in dataclasses.fields(cls):
            assert f"`{f.name}`" in text or f".{f.name}]" in text, f"docs/scenarios.md does not document {cls.__name__}.{f.name}"


def _sections():
    from gaitpredict.scenarios import schema

    return (schema.Objective, schema.Constraint, schema.Heading, schema.Speed, schema.GrfSymmetry, schema.Secondary,
            schema.Flight, schema.GrfPeak, schema.Search, schema.SearchCoordinate)


@pytest.mark.slow
@pytest.mark.parametrize("spec", [*BUILTIN, "docs-example"])
def test_each_scenario_runs_end_to_end_for_two_generations(tmp_path, spec, capsys):
    """Every built-in scenario, and the one written from the docs alone, through the CLI."""
    from gaitpredict.cli import main

    if spec == "docs-example":
        spec = _write(tmp_path, _docs_example())
    run = tmp_path / "run"
    assert main(["predict", "--scenario", spec, "--run-dir", str(run), "--set", "search.max_generations=2",
                 "--set", "search.popsize=4", "--no-robustness", "--no-report", "--executor", "serial"]) == 0
    out = capsys.readouterr().out
    assert "best objective" in out
    assert (run / "scenario.toml").read_text() == files.source_of(spec)[1]  # verbatim
    resolved = files.parse((run / "scenario_resolved.toml").read_text(), "resolved")
    assert resolved.search.max_generations == 2 and resolved.search.popsize == 4
    import json

    pred = json.loads((run / "prediction.json").read_text())
    # two generations, or fewer where the target is reached first (the reference walks)
    assert pred["generations"] == 2 or (pred["generations"] < 2 and pred["stop"] == "target objective reached")
    assert pred["reproduced"] and pred["scenario"] == resolved.name
    assert len(pred["constraints"]) == len(compile_scenario(resolved).scenario.objective.constraints)


def test_list_and_show_on_the_command_line(capsys):
    from gaitpredict.cli import main

    assert main(["scenarios", "list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in BUILTIN)
    assert main(["scenarios", "show", "leg_length_left_2cm", "--set", "condition.sole.left_cm=3"]) == 0
    shown = files.parse(capsys.readouterr().out, "shown")
    assert shown.condition.sole.left_cm == 3.0 and shown.name == "leg_length_left_2cm"
    assert main(["scenarios", "show", "leg_length_left_2cm", "--set", "condition.sole.left_cm=30"]) == 2
    assert "condition.sole.left_cm" in capsys.readouterr().err


def test_optional_terms_enter_the_objective_with_their_weights():
    s = files.load("added_mass_right_shank_2kg", ["objective.grf_peak.weight=2", "objective.flight.weight=3",
                                                  "objective.grf_symmetry.weight=0.5", "condition.speed_m_s=1.2"])[0]
    objective = compile_scenario(s).scenario.objective
    terms = {t.name: t for t in objective.terms}
    assert {k: terms[k].weight for k in ("grf_peak", "flight", "grf_symmetry", "speed")} == {
        "grf_peak": 2.0, "flight": 3.0, "grf_symmetry": 0.5, "speed": 10.0}
    # effort ranks the feasible gaits: a secondary term, not a penalty
    assert "effort" not in terms and [(t.name, t.weight) for t in objective.secondary] == [("effort", 0.001)]
    assert objective.ranks_feasible
    # the body weight the GRF peak is scored against includes the added 2 kg
    assert dict(terms["grf_peak"].params)["body_weight_n"] == pytest.approx((62.0 + 2.0) * 9.81, rel=0.02)
    assert dict(terms["speed"].params)["target_m_s"] == 1.2


@pytest.mark.parametrize("edit,match", [
    ("condition.locks.0.angle_deg=5", r"locks has no entries; --set edits entries that exist"),
    ("condition.stops.0=5", r"stops is a list of sections; set a key of one entry, e.g. stops.0.<key>"),
    ("condition.stops.3.min_deg=1", r"stops has entries 0..0, found '3'"),
    ("condition.stops.0.min_dg=1", r"did you mean 'min_deg'"),
])
def test_set_on_list_entries_says_what_it_can_edit(edit, match):
    with pytest.raises(GaitError, match=match):
        files.load("knee_brace", [edit])
