"""Which finished run a re-prediction starts from."""

import json

import numpy as np

from gaitpredict.predict import warmstart
from gaitpredict.scenarios import files as S
from gaitpredict.serve import warm
from gaitpredict.serve.store import Store

LABELS = ["p0", "p1"]


def _finished(store, run_id, min_deg, *, family="knee_brace", created=0.0, labels=LABELS, final=True, subject=None):
    d = store.root / run_id
    d.mkdir()
    scenario, _ = S.load("knee_brace", [f"condition.stops.0.min_deg={min_deg}"])
    text = S.dump(scenario)
    if subject:  # another person (the resolved file as a run of theirs records it)
        assert 'subject = "built-in"' in text
        text = text.replace('subject = "built-in"', f'subject = "{subject}"')
    (d / "scenario_resolved.toml").write_text(text)
    (d / "serve.json").write_text(json.dumps({"family": family, "created": created}))
    (d / "job.json").write_text(json.dumps({"state": "finished"}))
    (d / "prediction.json").write_text(json.dumps({"objective": 0.0, "generations": 3, "search_wall_s": 1.0}))
    (d / "run.json").write_text(json.dumps({"labels": labels}))
    if final:
        es = warmstart.WarmStart(np.full(2, 0.5), 0.1, np.ones(2)).strategy({"seed": 1, "verbose": -9})
        warmstart.save_final(d, es, np.full(2, 0.5), labels, np.zeros(2), np.ones(2))


def test_nearest_finished_run_of_the_family(tmp_path):
    store = Store(tmp_path)
    target = S.dump(S.load("knee_brace", ["condition.stops.0.min_deg=-25"])[0])
    assert warm.nearest(store, "knee_brace", target, LABELS) is None
    _finished(store, "far", -40.0, created=1.0)
    _finished(store, "near", -20.0, created=2.0)
    _finished(store, "nearest-but-other-family", -25.0, family="knee_brace_bilateral", created=3.0)
    _finished(store, "nearest-but-other-space", -25.0, labels=["q0", "q1"], created=4.0)
    _finished(store, "nearest-but-unfinished", -25.0, created=5.0, final=False)
    _finished(store, "nearest-but-another-subject", -25.0, created=5.5, subject="someone")
    assert warm.nearest(store, "knee_brace", target, LABELS) == "near"
    _finished(store, "same-newer", -20.0, created=6.0)
    assert warm.nearest(store, "knee_brace", target, LABELS) == "same-newer"  # ties: the newest


def test_the_search_budget_is_no_distance():
    a = warm.flatten({"search": {"max_generations": 2, "sigma0": 0.1}, "condition": {"stops": [{"min_deg": -20.0}]}})
    b = warm.flatten({"search": {"max_generations": 900, "sigma0": 0.1}, "condition": {"stops": [{"min_deg": -20.0}]}})
    assert warm.distance(a, b) == 0.0 and "condition.stops.0.min_deg" in a
    c = warm.flatten({"search": {"max_generations": 2, "sigma0": 0.1}, "condition": {"stops": [{"min_deg": -25.0}]}})
    assert warm.distance(a, c) > 0
