"""The secondary criterion: feasible candidates rank before infeasible ones and among themselves by
the criterion; ``preserve`` measures the walk against the person's reference; the search goes on
after the first feasible candidate and says why it stopped."""

import json

import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.parallel.executors import SerialExecutor
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.predict import objective as O
from gaitpredict.predict.compensation import reference_cycle
from gaitpredict.predict.run import PredictionRun
from gaitpredict.scenarios import files
from gaitpredict.scenarios.schema import compile_scenario
from gaitpredict.sim.simulator import Simulator


def test_every_feasible_candidate_ranks_before_every_infeasible_one():
    feasible = [O.fitness(0.0, s, True) for s in (0.0, 0.5, 3.0, 40.0, 1e6)]
    infeasible = [O.fitness(o, 0.1, True) for o in (1e-9, 0.3, 1000.0)]
    assert max(feasible) < min(infeasible)
    assert feasible == sorted(feasible)  # ranked by the secondary value among themselves
    for s in (0.5, 3.0, 40.0):
        assert O.secondary_of(O.fitness(0.0, s, True)) == pytest.approx(s, rel=1e-12)
    assert O.secondary_of(O.fitness(0.2, 1.0, True)) is None
    assert O.fitness(0.0, 5.0, False) == 0.0 and O.fitness(0.7, 5.0, False) == 0.7  # no criterion: the objective


@pytest.fixture(scope="module")
def walk(library):
    r = Simulator().run(library[0], cycles=4, policy=shipped_policy())
    assert r.success
    return r, reference_cycle(library[0])


def test_preserve_measures_the_unconstrained_angles_against_the_reference(walk):
    r, ref = walk
    base = O.preserve(r, reference=ref, last=3)
    assert 0.0 < base < 10.0  # deg: the shipped policy walks near its reference
    j = C.index("hip_adduction_l")
    moved = ref.copy()
    moved[:, j] += np.radians(5.0)
    assert O.preserve(r, reference=moved, last=3) > base + 0.1  # one of 26 angles 5 deg off
    assert O.preserve(r, reference=moved, exclude=("hip_adduction_l",), last=3) == pytest.approx(
        O.preserve(r, reference=ref, exclude=("hip_adduction_l",), last=3), abs=1e-12)
    t = C.index("pelvis_ty")  # translations are not angles: never counted
    shifted = ref.copy()
    shifted[:, t] += 0.05
    assert O.preserve(r, reference=shifted, last=3) == pytest.approx(base, abs=1e-12)


def test_preserve_sd_weighs_each_deviation_by_the_person_s_own_variation(walk, library):
    from gaitpredict.predict.compensation import cycle_variation

    r, ref = walk
    sd = cycle_variation(library)
    assert sd.shape == (len(C.COORDINATES),) and (sd > 0).all()
    assert not cycle_variation(library[:1]).any()  # one cycle: no variation
    flat = np.full(len(C.COORDINATES), np.radians(2.0))  # the same 2 deg for every angle: preserve / 2
    assert O.preserve_sd(r, reference=ref, variation=flat, last=3) == pytest.approx(O.preserve(r, reference=ref, last=3) / 2)
    base = O.preserve_sd(r, reference=ref, variation=sd, last=3)
    cost = {}
    for name in ("lumbar_bending", "hip_rotation_l"):  # the person's variation: about 0.4 and 5 deg
        moved = ref.copy()
        moved[:, C.index(name)] += np.radians(2.0)
        cost[name] = O.preserve_sd(r, reference=moved, variation=sd, last=3) - base
    assert cost["lumbar_bending"] > 5 * abs(cost["hip_rotation_l"])
    tiny = sd.copy()
    tiny[C.index("lumbar_bending")] = 0.0  # held still by the person: divided by the floor, not by 0
    assert np.isfinite(O.preserve_sd(r, reference=ref, variation=tiny, last=3))


def test_preserve_is_a_secondary_term_only():
    from gaitpredict.errors import ConfigError

    for name in ("preserve", "preserve_sd"):
        with pytest.raises(ConfigError, match="secondary term"):
            O.ObjectiveConfig(terms=(O.Term("failure", 1000.0), O.Term(name, 1.0)))
    with pytest.raises(ConfigError, match="objective.secondary"):
        O.ObjectiveConfig(secondary=(O.Term("heading", 1.0),))


def test_change_is_the_rms_move_from_the_start_in_display_units():
    from gaitpredict.predict import evaluate as E

    scenario = compile_scenario(files.load("knee_brace")[0]).scenario
    ctx = E.Context(scenario)
    start = E.start_vector(scenario)
    assert np.array_equal(ctx.moved(start), np.zeros_like(start))  # the start is no change
    labels = scenario.space.labels()
    vec = start.copy()
    vec[labels.index("lumbar_bending[2]")] -= 4.0  # deg: a move either way counts
    vec[labels.index("pelvis_ty[0]")] += 0.03  # m: 3 cm
    moved = ctx.moved(vec)
    assert O.change(None, moved=moved) == pytest.approx(np.sqrt((4.0 ** 2 + 3.0 ** 2) / len(vec)), rel=1e-12)
    assert O.change(None, moved=None) == 0.0
    cfg = O.ObjectiveConfig(secondary=(O.Term("change", 2.0),))
    total, terms = O.secondary(None, cfg, reference=None, moved=moved)
    assert total == pytest.approx(2.0 * terms["change"], rel=1e-12)


def _secondary_run(tmp_path, name, *edits):
    # an ankle-foot orthosis over 3 cycles, not asked to walk straight: its start already walks
    scenario = files.load("afo_right", ["cycles=3", "scored_cycles=2", "objective.heading.weight=0", "search.popsize=4",
                                        "search.max_minutes=0", *edits])[0]
    return PredictionRun(compile_scenario(scenario), tmp_path / name)


def test_the_search_goes_on_after_the_first_feasible_candidate_and_says_why_it_stopped(tmp_path):
    # converged: no improvement of at least half the criterion in 3 generations (a rule that any
    # policy's search meets well within the budget)
    run = _secondary_run(tmp_path, "ranked", "objective.secondary.preserve=1", "search.max_generations=20",
                         "search.patience=3", "search.min_improvement=0.5")
    st = run.search(SerialExecutor(), progress=False)
    pred = run.finish(st)
    assert pred["reproduced"] and pred["objective"] == 0.0 and pred["fitness"] < 0.0
    assert pred["secondary"] == pytest.approx(O.secondary_of(pred["fitness"]), rel=1e-12)
    assert pred["secondary"] == pred["secondary_reevaluated"] == pred["secondary_terms"]["preserve"]
    assert pred["stop"].startswith("converged") and st.generation - st.improved_at == 3
    rows = (tmp_path / "ranked" / "generations.csv").read_text().splitlines()
    assert rows[0].endswith(",best_secondary") and len(rows) == st.generation + 1
    # the first feasible candidate: without the criterion the search stops there
    plain = _secondary_run(tmp_path, "plain", "search.max_generations=12")
    first = plain.finish(plain.search(SerialExecutor(), progress=False))
    assert first["stop"] == "target objective reached" and first["secondary"] is None
    assert first["generations"] < pred["generations"]
    saved = json.loads((tmp_path / "ranked" / "prediction.json").read_text())
    assert saved["secondary_weights"] == {"preserve": 1.0}


def test_a_search_ranked_by_preserve_sd_records_it(tmp_path):
    run = _secondary_run(tmp_path, "sd", "objective.secondary.preserve_sd=1", "search.max_generations=4")
    pred = run.finish(run.search(SerialExecutor(), progress=False))
    assert pred["objective"] == 0.0 and set(pred["secondary_terms"]) == {"preserve_sd"}
    assert 0.0 < pred["secondary"] == pred["secondary_reevaluated"] == pred["secondary_terms"]["preserve_sd"]


def test_a_resumed_ranked_search_ends_where_an_unbroken_one_ends(tmp_path):
    edits = ("objective.secondary.preserve=1", "search.patience=50")
    whole = _secondary_run(tmp_path, "whole", *edits, "search.max_generations=5")
    a = whole.search(SerialExecutor(), progress=False)
    part = _secondary_run(tmp_path, "part", *edits, "search.max_generations=3")
    part.search(SerialExecutor(), progress=False)
    longer = _secondary_run(tmp_path, "part", *edits, "search.max_generations=5")
    b = longer.search(SerialExecutor(), resume=True, progress=False)
    assert (b.generation, b.best_objective, b.improved_at) == (a.generation, a.best_objective, a.improved_at)
    assert np.array_equal(a.best_x, b.best_x) and a.stop == b.stop == "generation budget (5)"


# -- several seeds, one answer ------------------------------------------------------------------------

def test_agreed_compensations_need_every_seed_on_one_side():
    from gaitpredict.predict.seeds import agreed_compensations

    def rows(mean_change, range_change, unit="deg"):
        return [{"coordinate": "pelvis_list", "unit": unit, "mean_change": mean_change, "range_change": range_change}]

    agreed = agreed_compensations([rows(2.0, 0.5), rows(3.5, -0.4), rows(1.2, 2.0)])
    assert [a["text"] for a in agreed] == ["pelvis_list mean +1.2..+3.5 deg in all 3"]
    assert agreed_compensations([rows(2.0, 0.0), rows(-2.0, 0.0)]) == []  # opposite signs: no agreement
    hiking = agreed_compensations([rows(0.04, 0.0, "m"), rows(0.06, 0.0, "m")])  # metres, reported in cm
    assert hiking[0]["text"] == "pelvis_list mean +4.0..+6.0 cm in all 2"


def test_seeds_run_independent_searches_and_their_consensus(tmp_path, capsys):
    from gaitpredict.cli import main

    run = tmp_path / "multi"
    argv = ["predict", "--scenario", "afo_right", "--seeds", "3", "--run-dir", str(run), "--set", "cycles=3",
            "--set", "scored_cycles=2", "--set", "objective.heading.weight=0", "--set", "search.popsize=4",
            "--set", "search.max_generations=2", "--set", "search.seed=7", "--no-robustness", "--no-report",
            "--executor", "serial"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "note: --seeds sets objective.secondary.preserve_sd=1 objective.secondary.change=0.1 " \
           "objective.heading.tolerance_deg_per_cycle=2" in captured.err
    config = json.loads((run / "seed-7" / "config.json").read_text())
    assert {t["name"]: t["weight"] for t in config["scenario"]["objective"]["secondary"]} == \
        {"preserve_sd": 1.0, "change": 0.1}
    assert config["sigma0"] == 0.06 and config["patience"] == 80 and config["max_generations"] == 2
    listing = json.loads((run / "seeds.json").read_text())
    assert listing == {"seeds": [7, 8, 9], "dirs": ["seed-7", "seed-8", "seed-9"]}
    preds = [json.loads((run / d / "prediction.json").read_text()) for d in listing["dirs"]]
    vectors = [tuple(p["vector"]) for p in preds]
    assert len(set(vectors)) == 3  # independent searches
    c = json.loads((run / "consensus.json").read_text())
    assert [s["seed"] for s in c["seeds"]] == [7, 8, 9] and c["walked"] == 3
    best = min(c["seeds"], key=lambda s: (s["fitness"], s["preserve_deg"]))
    assert c["prediction_seed"] == best["seed"]
    rows = {r["coordinate"]: r for r in c["coordinates"]}
    assert len(rows) == 28 and all(r["spread"] >= 0 and r["change"] >= 0 for r in rows.values())
    assert rows["ankle_angle_r"]["spread"] > 0  # three different searches, three different walks
    assert (run / "consensus.png").stat().st_size > 10_000 and "consensus of 3 seeds" in out
    # a finished multi-seed run resumes to the same consensus without searching again
    assert main(["predict", "--resume", str(run), "--no-robustness", "--no-report"]) == 0
    again = capsys.readouterr().out
    assert again.count(": finished") == 3 and json.loads((run / "consensus.json").read_text()) == c
    assert main(["predict", "--scenario", "afo_right", "--seeds", "1", "--run-dir", str(tmp_path / "x")]) == 2
    # the same seeds' first feasible candidates (re-simulated): the answer of the search without a criterion
    from gaitpredict.predict.seeds import consensus

    first = consensus(run, choice="first_feasible")
    assert (run / "consensus_first_feasible.json").is_file() and first["choice"] == "first_feasible"
    assert all(f["generations"] <= s["generations"] and f["objective"] == 0.0 for f, s in zip(first["seeds"], c["seeds"]))


def test_each_seed_s_mean_cycle_can_be_that_of_several_walks_around_its_own(tmp_path, capsys):
    """``consensus(walks=N)`` averages each seed's scored cycles over walks from jittered start
    phases; the middle walk (phase offset 0) is the search's own, and the others change the spread.
    The consensus reports each seed's robustness."""
    from gaitpredict.cli import main
    from gaitpredict.errors import GaitError
    from gaitpredict.predict.evaluate import Context
    from gaitpredict.predict.run import load_config
    from gaitpredict.predict.seeds import consensus, mean_scored_cycle, scored_cycle_task
    from gaitpredict.sim.rollout import Rollout

    run = tmp_path / "multi"
    assert main(["predict", "--scenario", "afo_right", "--seeds", "2", "--run-dir", str(run), "--set", "cycles=3",
                 "--set", "scored_cycles=2", "--set", "objective.heading.weight=0", "--set", "search.popsize=4",
                 "--set", "search.max_generations=1", "--robustness-n", "3", "--no-report", "--executor", "serial"]) == 0
    one = json.loads((run / "consensus.json").read_text())
    assert one["walks"] == 1 and all(s["walks_walked"] == 1 for s in one["seeds"])
    robust = [json.loads((run / s["dir"] / "robustness.json").read_text()) for s in one["seeds"]]
    assert [s["robustness"] for s in one["seeds"]] == [{k: r[k] for k in ("n", "walked", "constraints_held")} for r in robust]
    assert all(s["robustness"]["n"] == 3 for s in one["seeds"])
    out = capsys.readouterr().out
    assert "jittered start phases that walk every cycle and hold every constraint: seed 1 " in out
    several = consensus(run, walks=3)
    assert several["walks"] == 3 and all(0 <= s["walks_walked"] <= 3 for s in several["seeds"])
    seed = run / several["seeds"][0]["dir"]
    ctx = Context(load_config(seed).scenario)
    vector = json.loads((seed / "prediction.json").read_text())["vector"]
    own = mean_scored_cycle(Rollout.load(seed / "best_rollout.npz"), 2)
    assert np.array_equal(np.array(scored_cycle_task(ctx, (vector, 0.0))), own)
    spread = {r["coordinate"]: r["spread"] for r in one["coordinates"]}
    assert any(abs(r["spread"] - spread[r["coordinate"]]) > 1e-6 for r in several["coordinates"])
    (run / one["seeds"][0]["dir"] / "robustness.json").write_text('{"n": "many"}')
    with pytest.raises(GaitError, match="robustness.json: not a robustness record"):
        consensus(run)


def test_the_first_feasible_candidate_of_a_ranked_search_is_the_plain_search_s_answer(tmp_path):
    """With a secondary criterion the search runs as without one until a candidate is feasible; the
    first feasible one, recorded, is what the search without the criterion predicts."""
    ranked = _secondary_run(tmp_path, "ranked", "objective.secondary.preserve=1", "search.max_generations=6",
                            "search.patience=2")
    r = ranked.finish(ranked.search(SerialExecutor(), progress=False))
    plain = _secondary_run(tmp_path, "plain", "search.max_generations=6")
    p = plain.finish(plain.search(SerialExecutor(), progress=False))
    assert r["first_feasible"]["generation"] == p["generations"] == p["first_feasible"]["generation"]
    assert r["first_feasible"]["vector"] == p["vector"] == p["first_feasible"]["vector"]


@pytest.mark.parametrize("listing", ['[1, 2]', '{"seeds": [1, 2]}', '{"seeds": [], "dirs": []}',
                                     '{"seeds": ["../x"], "dirs": ["seed-../x"]}', '{"seeds": [true], "dirs": ["seed-True"]}',
                                     '{"seeds": [1, 2], "dirs": ["seed-1", "../../elsewhere"]}'])
def test_a_bad_seeds_listing_is_one_line(tmp_path, capsys, listing):
    from gaitpredict.cli import main

    (tmp_path / "seeds.json").write_text(listing)
    assert main(["predict", "--resume", str(tmp_path), "--no-robustness", "--no-report"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path / "seeds.json") in err


def test_a_seed_s_prediction_without_its_keys_is_one_line(tmp_path):
    from gaitpredict.errors import GaitError
    from gaitpredict.predict.seeds import _prediction

    for text in ("{}", "[1]", '{"objective": 0.0}'):
        (tmp_path / "prediction.json").write_text(text)
        with pytest.raises(GaitError, match="prediction.json: not a finished search's prediction"):
            _prediction(tmp_path / "prediction.json")


def test_seeds_out_of_range_are_refused_before_any_work(tmp_path, capsys):
    from gaitpredict.cli import main

    assert main(["predict", "--seeds", str(10**12), "--run-dir", str(tmp_path / "r")]) == 2
    assert "expected an integer in 2..1000" in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_the_several_seeds_recipe_fills_only_what_the_scenario_and_set_leave_open():
    from gaitpredict.predict.seeds import RECIPE, recipe_edits
    from gaitpredict.scenarios.files import source_of

    everything = [f"{k}={v}" for k, v in RECIPE.items()]
    assert recipe_edits(source_of("knee_brace")[1], []) == everything
    # a --set wins over the recipe: that setting is left to it, the rest still comes
    assert recipe_edits(source_of("knee_brace")[1], ["search.sigma0=0.1", " search.max_minutes = 9"]) == \
        [e for e in everything if not e.startswith(("search.sigma0", "search.max_minutes"))]
    # a criterion of one's own stays whole: no recipe term is mixed into it, from the file or from --set
    own = source_of("added_mass_right_shank_2kg")[1]
    assert "[objective.secondary]" in own
    not_secondary = [e for e in everything if not e.startswith("objective.secondary.")]
    assert recipe_edits(own, []) == not_secondary and len(not_secondary) == len(everything) - 2
    assert recipe_edits(source_of("knee_brace")[1], ["objective.secondary.effort=1"]) == not_secondary
    file_search = 'name = "x"\n[search]\npatience = 7\n'
    assert "search.patience=80" not in recipe_edits(file_search, [])
    assert recipe_edits("not = [valid", []) == []  # the scenario's own loading reports a broken file


def test_a_coarse_stopped_coordinate_starts_clipped_in_the_tracked_reference():
    from gaitpredict.predict import evaluate as E
    from gaitpredict.scenarios import files

    full = files.compile_scenario(files.load("knee_brace")[0]).scenario
    coarse = files.compile_scenario(files.load("knee_brace", ["search.coordinates.5.points=4"])[0]).scenario
    assert coarse.space.size == full.space.size - 4
    assert np.abs(E.start_vector(full)).max() > 10 and not E.start_vector(coarse).any()
    j = E.held_reference(full).coordinate_names.index("knee_angle_r")
    assert np.degrees(E.held_reference(coarse).values[j].min()) >= -20.0 - 1e-9
    assert np.degrees(E.held_reference(full).values[j].min()) < -20.0  # the start vector clips it instead
