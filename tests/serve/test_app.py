"""The server's input checks, through its HTTP interface (no job runs: the queue is not started)."""

import json
import warnings

import numpy as np
import pytest

with warnings.catch_warnings():  # starlette 1.x suggests httpx2 for its test client; httpx is the pinned one
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from starlette.testclient import TestClient

from gaitpredict.model import skeleton
from gaitpredict.scenarios import files as S
from gaitpredict.serve.app import create_app
from gaitpredict.serve.store import MAX_UPLOAD_BYTES


@pytest.fixture
def client(tmp_path):
    runs = tmp_path / "runs"
    (tmp_path / "secret.txt").write_text("not for the web")
    with TestClient(create_app(runs, start_queue=False, max_waiting=2)) as c:
        c.runs = runs
        yield c


def _one_line_error(r, status):
    assert r.status_code == status, (r.status_code, r.text)
    msg = r.json()["error"]
    assert "\n" not in msg and "Traceback" not in msg and msg
    return msg


def test_page_and_assets_are_served_from_the_package(client):
    page = client.get("/")
    assert page.status_code == 200 and "<canvas id=\"viewer\"" in page.text
    for src in ("/static/app.js", "/static/view3d.js", "/static/plots.js", "/static/style.css"):
        assert client.get(src).status_code == 200, src
    assert "http://" not in page.text and "https://" not in page.text  # nothing from the network


@pytest.mark.parametrize("path", [
    "/api/runs/..%2F..%2Fsecret.txt", "/api/runs/../secret.txt", "/api/runs/.hidden", "/api/runs/a%00b",
    "/api/runs/x/files/..%2Fserve.json", "/api/runs/x/files/config.json", "/api/runs/%2E%2E/plots",
    "/static/..%2F..%2Fstore.py", "/api/scenarios/..%2F..%2Fsecret/form", "/api/scenarios/upload:..%2Fx.toml/form"])
def test_path_traversal_is_refused(client, path):
    r = client.get(path)
    assert r.status_code in (400, 404), (path, r.status_code)
    assert "not for the web" not in r.text and "import" not in r.text


def test_only_listed_files_of_an_existing_run_download(client):
    d = client.runs / "run1"
    d.mkdir()
    (d / "serve.json").write_text("{}")
    (d / "prediction.mot").write_text("mot")
    (d / "state.npz").write_bytes(b"x")
    assert client.get("/api/runs/run1/files/prediction.mot").text == "mot"
    assert "not a file a run offers" in _one_line_error(client.get("/api/runs/run1/files/state.npz"), 400)
    assert "no such run" in _one_line_error(client.get("/api/runs/run2/files/prediction.mot"), 404)


def test_oversized_upload_is_refused_before_it_is_stored(client):
    big = b"# " + b"x" * MAX_UPLOAD_BYTES + b"\n"
    msg = _one_line_error(client.post("/api/scenarios?name=big.toml", content=big), 413)
    assert str(MAX_UPLOAD_BYTES) in msg
    assert not (client.runs / "_scenarios" / "big.toml").exists()


@pytest.mark.parametrize("name", ["../x.toml", "x.txt", ".x.toml", "a/b.toml", "x.toml/", ""])
def test_upload_names_are_checked(client, name):
    _one_line_error(client.post(f"/api/scenarios?name={name}", content=b'name = "x"'), 400)
    assert list((client.runs / "_scenarios").iterdir()) == []


def test_uploads_are_read_by_the_strict_reader(client):
    text = S.source_of("knee_brace")[1].replace('name = "knee_brace"', 'name = "my_brace"')
    r = client.post("/api/scenarios?name=my_brace.toml", content=text.encode())
    assert r.status_code == 200 and r.json()["id"] == "upload:my_brace.toml"
    assert "upload:my_brace.toml" in [s["id"] for s in client.get("/api/scenarios").json()]
    form = client.get("/api/scenarios/upload:my_brace.toml/form").json()
    assert form["name"] == "my_brace"
    bad_key = text.replace("min_deg = -20.0", "min_dge = -20.0")
    assert "did you mean 'min_deg'" in _one_line_error(client.post("/api/scenarios?name=bad.toml", content=bad_key.encode()), 400)
    _one_line_error(client.post("/api/scenarios?name=bad.toml", content=b"name = [unclosed"), 400)
    _one_line_error(client.post("/api/scenarios?name=bad.toml", content=b"\xff\xfe\x00garbage"), 400)
    # an uploaded file may not point the server at files on its disk
    disk = text.replace('name = "my_brace"', 'name = "my_brace"\nreference = "/etc/passwd.npz"')
    assert "library cycle" in _one_line_error(client.post("/api/scenarios?name=disk.toml", content=disk.encode()), 400)
    assert sorted(p.name for p in (client.runs / "_scenarios").iterdir()) == ["my_brace.toml"]


def test_form_is_generated_from_the_schema(client):
    form = client.get("/api/scenarios/afo_right/form").json()
    fields = {f["key"]: f for f in form["fields"]}
    lock = fields["condition.locks.0.coordinate"]
    assert lock["kind"] == "choice" and lock["value"] == "ankle_angle_r" and "knee_angle_r" in lock["choices"]
    assert "pelvis_tx" not in lock["choices"]  # pelvis coordinates are free, never locked
    angle = fields["condition.locks.0.angle_deg"]
    lo, hi = np.degrees(skeleton.load_model().joint("ankle_angle_r").range)
    assert angle["kind"] == "number" and (angle["min"], angle["max"]) == (np.floor(lo), np.ceil(hi))  # its range of motion
    assert (fields["condition.sole.right_cm"]["min"], fields["condition.sole.right_cm"]["max"]) == (0.0, 10.0)
    assert fields["search.restarts"]["choices"] == ["none", "ipop", "bipop"]
    assert fields["objective.device_constraints"]["kind"] == "switch"


def test_new_run_records_the_edits_and_bad_values_are_one_line_errors(client):
    r = client.post("/api/runs", json={"scenario": "knee_brace", "values": {"condition.stops.0.min_deg": -25.0,
                                                                              "search.max_generations": 2}})
    assert r.status_code == 201, r.text
    run = r.json()
    spec = json.loads((client.runs / run["id"] / "serve.json").read_text())
    assert spec["edits"] == ["condition.stops.0.min_deg=-25.0", "search.max_generations=2"] and spec["warm_from"] is None
    assert (client.runs / run["id"] / "scenario.toml").read_text() == S.source_of("knee_brace")[1]
    assert client.get(f"/api/runs/{run['id']}").json()["state"] == "queued"  # the queue is not started here
    bad = {"scenario": "knee_brace", "values": {"condition.stops.0.min_deg": 500}}
    msg = _one_line_error(client.post("/api/runs", json=bad), 400)
    assert "min_deg" in msg and "[-180.0, 180.0]" in msg
    assert "not an editable key" in _one_line_error(client.post("/api/runs", json={"values": {"policy": "/tmp/x.npz"}}), 400)
    assert "not a built-in scenario" in _one_line_error(client.post("/api/runs", json={"scenario": "../../secret"}), 400)
    _one_line_error(client.post("/api/runs", content=b"{not json", headers={"content-type": "application/json"}), 400)
    _one_line_error(client.post("/api/runs", content=b"[1]", headers={"content-type": "application/json"}), 400)
    _one_line_error(client.post("/api/runs", json={"robustness_n": -1}), 400)
    assert "not a subject of this server (built-in" in _one_line_error(client.post("/api/runs", json={"subject": "../x"}), 400)
    assert client.get("/api/subjects").json()[0]["id"] == "built-in"
    _one_line_error(client.post("/api/runs", content=b"{" + b" " * 70_000 + b"}"), 413)


def test_a_full_queue_refuses_with_a_message(client):
    assert client.post("/api/runs", json={"values": {"search.max_generations": 2}}).status_code == 201
    assert client.post("/api/runs", json={"values": {"search.max_generations": 3}}).status_code == 201
    msg = _one_line_error(client.post("/api/runs", json={"values": {"search.max_generations": 4}}), 429)
    assert "waiting already" in msg
    assert len([p for p in client.runs.iterdir() if p.name != "_scenarios"]) == 2  # the refused one left nothing


def test_serve_listens_locally_unless_asked_and_warns_when_asked(tmp_path, monkeypatch, capsys):
    import uvicorn

    from gaitpredict.cli import main

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append(kw))
    assert main(["serve", "--runs", str(tmp_path / "runs")]) == 0
    assert calls[-1]["host"] == "127.0.0.1" and calls[-1]["port"] == 8765 and "WARNING" not in capsys.readouterr().err
    assert main(["serve", "--host", "0.0.0.0", "--port", "9001", "--runs", str(tmp_path / "runs")]) == 0
    assert calls[-1]["host"] == "0.0.0.0" and calls[-1]["port"] == 9001
    assert "WARNING: listening on 0.0.0.0" in capsys.readouterr().err
    assert main(["serve", "--port", "70000", "--runs", str(tmp_path / "runs")]) == 2
    assert "expected 1..65535" in capsys.readouterr().err


def test_a_several_seeds_run_shows_its_chosen_seed_with_the_seeds_band(client):
    from gaitpredict.cli import main

    run = client.runs / "multi"
    assert main(["predict", "--scenario", "afo_right", "--seeds", "2", "--run-dir", str(run), "--set", "cycles=3",
                 "--set", "scored_cycles=2", "--set", "objective.heading.weight=0", "--set", "search.popsize=4",
                 "--set", "search.max_generations=1", "--no-robustness", "--no-report", "--executor", "serial"]) == 0
    consensus = json.loads((run / "consensus.json").read_text())
    listed = {r["id"]: r for r in client.get("/api/runs").json()}
    assert listed["multi"]["seeds"] == 2 and listed["multi"]["state"] == "finished"
    chosen = json.loads((run / consensus["prediction_dir"] / "prediction.json").read_text())
    assert listed["multi"]["objective"] == chosen["objective"]
    assert client.get("/api/runs/multi/files/prediction.json").json()["vector"] == chosen["vector"]
    plots = client.get("/api/runs/multi/plots").json()
    band = plots["seeds"]
    assert band["seeds"] == [1, 2] and band["prediction_seed"] == consensus["prediction_seed"]
    rows = {r["coordinate"]: r for r in consensus["coordinates"]}
    for name in ("knee_angle_r", "pelvis_ty"):  # in the plots' units: deg, and m for a translation
        scale = 0.01 if rows[name]["unit"] == "cm" else 1.0
        np.testing.assert_allclose(band["coordinates"][name]["mean"], np.array(rows[name]["mean_cycle"]) * scale)
        np.testing.assert_allclose(band["coordinates"][name]["spread"], np.array(rows[name]["spread_band"]) * scale)
        assert len(band["coordinates"][name]["mean"]) == len(plots["coordinates"][name]["reference"])
    assert abs(np.mean(band["coordinates"]["pelvis_ty"]["mean"]) - np.mean(plots["coordinates"]["pelvis_ty"]["reference"])) < 0.05
    assert max(band["coordinates"]["ankle_angle_r"]["spread"]) > 0  # two searches, two walks
    assert client.get("/api/runs/multi/scene").status_code == 200
    # a consensus pointing outside its seeds is a one-line error, not a file read
    (run / "consensus.json").write_text(json.dumps(consensus | {"prediction_dir": "../secret"}))
    assert _one_line_error(client.get("/api/runs/multi/plots"), 400).startswith(
        "run multi: consensus.json: 'prediction_dir' expected one of ['seed-1', 'seed-2']")
    assert "multi" not in {r["id"] for r in client.get("/api/runs").json()}
