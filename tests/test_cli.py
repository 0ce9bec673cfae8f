import json

import pytest

from gaitpredict.cli import main
from tests.conftest import write_zero_policy


def test_simulate_json(capsys):
    assert main(["simulate", "--cycle", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cycle"] == "C0-2" and out["failure"] in ("fall", "leg_collision")


def test_simulate_out_that_is_a_file_is_refused_before_simulating(tmp_path, capsys):
    (tmp_path / "taken").write_text("keep me")
    assert main(["simulate", "--cycles", "1", "--out", str(tmp_path / "taken")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a directory" in err and (tmp_path / "taken").read_text() == "keep me"


def test_simulate_out_writes_opensim_files_and_realism(tmp_path, capsys):
    assert main(["simulate", "--policy", "shipped", "--cycles", "4", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cycles_completed"] == 4 and isinstance(out["human_like"], bool)
    assert out["realism_worst"]["flight_pct"] <= 0.5  # the shipped policy walks without a flight phase
    for f in ("simulation.mot", "simulation_grf.mot", "simulation_grf.xml", "rollout.npz", "realism.json"):
        assert (tmp_path / f).is_file(), f
    realism = json.loads((tmp_path / "realism.json").read_text())
    assert len(realism["cycles"]) == 2  # cycles 3-4: the first two are the start's transient


def test_simulate_video(tmp_path, capsys):
    assert main(["simulate", "--cycle", "1", "--cycles", "1", "--video", str(tmp_path / "v.mp4")]) == 0
    assert (tmp_path / "v.mp4").stat().st_size > 1000


@pytest.mark.parametrize("argv,message", [
    (["simulate", "--set", "control_substep=4"], "did you mean 'control_substeps'"),
    (["simulate", "--set", "max_correction_rad=abc"], "expected float"),
    (["simulate", "--cycle", "12"], "expected 1..11"),
    (["predict", "--set", "reference=C0-99", "--executor", "serial"], "not a library cycle"),
    (["predict", "--resume", "/nonexistent/run"], "not a prediction run"),
    (["predict", "--resume", "/nonexistent/run", "--set", "reference=C0-2"], "only max_generations"),
    (["evaluate-policy", "/nonexistent.npz"], "cannot read policy"),
    (["train", "--resume", "/nonexistent"], "not a training run"),
])
def test_bad_input_is_one_line_and_nonzero(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0


def test_presets(capsys):
    assert main(["curves", "presets"]) == 0
    assert "stiff_knee: 48 parameters" in capsys.readouterr().out


def test_data_show_plot(falisse_cache, tmp_path, capsys):
    assert main(["data", "show", "falisse2019", "--trial", "3", "--plot", str(tmp_path / "c.png")]) == 0
    out = capsys.readouterr().out
    assert "C0-3" in out and (tmp_path / "c.png").stat().st_size > 10_000


def test_evaluate_policy_table(tmp_path, capsys):
    path = write_zero_policy(tmp_path / "zero.npz")
    assert main(["evaluate-policy", path, "--cycles", "2", "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert len(table["rows"]) == 11 and table["train_total"] == 8
    assert table["train_success"] == 0  # open loop walks no cycle (docs/simulator.md)


def test_evaluate_policies_matrix(tmp_path, capsys):
    a = write_zero_policy(tmp_path / "a.npz")
    b = write_zero_policy(tmp_path / "b.npz")
    assert main(["evaluate-policy", a, b, "--cycles", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["policy", "samples", "C0-1"] and len(lines) == 3
    assert "leg_collision" in lines[1] and lines[1].split()[-2:] == ["0/8", "0/3"]
    assert main(["evaluate-policy", a, "--brace", "200"]) == 2
