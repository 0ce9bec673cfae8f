"""The job queue with real worker processes: cancel kills a job and resume finishes it to the numbers
of an unbroken run; a server stopped mid-run keeps its finished runs and resumes the killed one."""

import csv
import time

import pytest

from tests.serve.conftest import Live

#: 6 generations of 6 candidates, 15 cycles: long enough to be stopped in the middle.
VALUES = {"search.max_generations": 6, "search.popsize": 6}


def _rows(live, run_id):
    with open(live.runs / run_id / "generations.csv", newline="") as f:
        return [(r["generation"], r["best_objective"], r["gen_median"]) for r in csv.DictReader(f)]


def _wait_generation(live, run_id, n, timeout=240):
    deadline = time.time() + timeout
    while time.time() < deadline:
        p = live.runs / run_id / "generations.csv"
        if p.is_file() and len(p.read_text().splitlines()) - 1 >= n:
            return
        time.sleep(0.2)
    raise TimeoutError(f"{run_id}: not {n} generations after {timeout} s")


@pytest.mark.slow
def test_cancel_kills_and_resume_finishes_like_an_unbroken_run(live):
    a = live.post("/api/runs", {"values": VALUES, "warm": False})["id"]
    _wait_generation(live, a, 2)
    live.post(f"/api/runs/{a}/cancel")
    run = live.wait(a, ("cancelled",))
    assert run["state"] == "cancelled"
    n = len(_rows(live, a))
    time.sleep(1.5)
    assert len(_rows(live, a)) == n < 6, "the killed job went on"
    live.post(f"/api/runs/{a}/resume")
    assert live.wait(a)["state"] == "finished"
    b = live.post("/api/runs", {"values": VALUES, "warm": False})["id"]
    assert live.wait(b)["state"] == "finished"
    assert _rows(live, a) == _rows(live, b) and len(_rows(live, a)) == 6
    assert live.get(f"/api/runs/{a}")["objective"] == live.get(f"/api/runs/{b}")["objective"]


@pytest.mark.slow
def test_a_restarted_server_keeps_finished_runs_and_resumes_the_killed_one(tmp_path):
    first = Live(tmp_path / "runs")
    try:
        done = first.post("/api/runs", {"values": {"search.max_generations": 1, "search.popsize": 6}, "warm": False})["id"]
        assert first.wait(done)["state"] == "finished"
        killed = first.post("/api/runs", {"values": VALUES, "warm": False})["id"]
        _wait_generation(first, killed, 2)
    finally:
        first.stop()  # stops the job's processes with it
    rows = _rows(first, killed)
    assert len(rows) < 6
    second = Live(tmp_path / "runs")
    try:
        runs = {r["id"]: r for r in second.get("/api/runs")}
        assert runs[done]["state"] == "finished"
        assert second.wait(killed)["state"] == "finished"
        assert _rows(second, killed)[:len(rows)] == rows and len(_rows(second, killed)) == 6
    finally:
        second.stop()
