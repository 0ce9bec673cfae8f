"""A live server (``gaitpredict serve`` in a child process, on a free port, over a fresh runs folder)."""

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

#: The form values of a short prediction: 2 generations of 6 candidates, 15 cycles.
SHORT = {"search.max_generations": 2, "search.popsize": 6}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Live:
    """A running server: ``url``, ``runs`` (its folder), ``get``/``post`` JSON helpers."""

    def __init__(self, runs: Path):
        self.runs, self.port = Path(runs), free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(self.runs.parent / f"serve-{self.port}.log", "wb")
        env = os.environ | {"PYTHONPATH": str(Path(__file__).parents[2] / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
        self.proc = subprocess.Popen([sys.executable, "-m", "gaitpredict.cli", "serve", "--port", str(self.port), "--runs",
                                      str(self.runs)], stdout=self.log, stderr=subprocess.STDOUT, env=env)
        deadline = time.time() + 90
        while time.time() < deadline:
            try:
                self.get("/api/subjects")
                return
            except OSError:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"server exited: {(self.runs.parent / f'serve-{self.port}.log').read_text()}") from None
                time.sleep(0.3)
        raise RuntimeError("server did not start in 90 s")

    def get(self, path: str):
        with urllib.request.urlopen(self.url + path, timeout=60) as r:
            return json.loads(r.read())

    def post(self, path: str, body: dict | None = None):
        req = urllib.request.Request(self.url + path, data=json.dumps(body or {}).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.loads(r.read())

    def wait(self, run_id: str, states=("finished", "failed", "cancelled"), timeout: float = 300) -> dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            run = self.get(f"/api/runs/{run_id}")
            if run["state"] in states:
                return run
            time.sleep(0.3)
        raise TimeoutError(f"{run_id}: not {states} after {timeout} s")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


@pytest.fixture
def live(tmp_path):
    server = Live(tmp_path / "runs")
    yield server
    server.stop()
