"""The browser app's what-if loop, timed through its HTTP interface on this machine (2 cores).

For each pair: a cold default prediction of a built-in scenario, then one of its condition's
parameters changed and re-predicted with the warm start the app picks (the nearest finished run:
the cold one). The issue's pair is the knee brace at 20 deg, then at 25 deg
(``condition.stops.0.min_deg`` -20 -> -25); the second, the right hip's flexion stop at 15 deg, then
20 deg (``hip_flexion_limit_right``, a scenario whose cold prediction reaches objective 0).

Each run is timed from the request to the finished run (search, re-simulation, report: what the
page then shows), and its search alone. Targets: the warm re-prediction to objective 0 over 15
cycles in at most 60 s, the cold one in at most 3 minutes. Also takes the README's screenshot (the
knee brace's warm run shown, its cold one overlaid) in headless Chromium.

Writes benchmarks/results/serve.json (and docs/serve.png). Run:
  nice -n 19 .venv/bin/python benchmarks/serve.py [--runs DIR] [--no-screenshot | --screenshot-only]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "serve.json"
SHOT = ROOT / "docs" / "serve.png"
TARGETS = {"warm_wall_s_max": 60.0, "cold_wall_s_max": 180.0}
#: (scenario, the changed parameter and its new value)
PAIRS = {"knee_brace_20_to_25_deg": ("knee_brace", {"condition.stops.0.min_deg": -25}),
         "hip_flexion_stop_15_to_20_deg": ("hip_flexion_limit_right", {"condition.stops.0.max_deg": 20})}


class Server:
    def __init__(self, runs: Path):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([sys.executable, "-m", "gaitpredict.cli", "serve", "--port", str(self.port),
                                      "--runs", str(runs)], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        for _ in range(300):
            try:
                self.call("/api/subjects")
                return
            except OSError:
                time.sleep(0.3)
        raise RuntimeError("the server did not start")

    def call(self, path: str, body: dict | None = None):
        req = urllib.request.Request(self.url + path, data=None if body is None else json.dumps(body).encode(),
                                     method="GET" if body is None else "POST", headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=120) as r:
            return json.loads(r.read())

    def predict(self, scenario: str, values: dict, *, warm: bool) -> dict:
        t0 = time.perf_counter()
        run = self.call("/api/runs", {"scenario": scenario, "values": values, "warm": warm})
        while (state := self.call(f"/api/runs/{run['id']}"))["state"] not in ("finished", "failed", "cancelled"):
            time.sleep(0.2)
        wall = time.perf_counter() - t0
        if state["state"] != "finished":
            raise RuntimeError(f"{run['id']}: {state['state']} ({state['error']})")
        plots = self.call(f"/api/runs/{run['id']}/plots")
        return {"run": run["id"], "warm_from": run["warm_from"], "edits": run["edits"], "wall_s": round(wall, 1),
                "search_wall_s": state["search_wall_s"], "generations": state["generations"],
                "objective": state["objective"], "cycles_completed": plots["summary"]["cycles_completed"],
                "constraints_met": plots["summary"]["constraints_met"]}

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=30)


def screenshot(url: str, shown: str, compare: str, path: Path) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=[
            "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-first-run"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(url)
        page.wait_for_selector("body[data-ready='1']", timeout=60000)
        page.fill('#form [data-key="condition.stops.0.min_deg"]', "-25")
        page.click(f'#runs tr[data-run="{compare}"] button.compare')
        page.click(f'#runs tr[data-run="{shown}"] button.show')
        page.wait_for_function(f"() => document.querySelector('#cmp-label').textContent.includes('{compare}')", timeout=60000)
        page.evaluate("() => window.scrollTo(0, 0)")
        page.wait_for_timeout(1500)
        page.screenshot(path=str(path))
        browser.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", default=None, help="runs folder (default: a new temporary one)")
    ap.add_argument("--no-screenshot", action="store_true")
    ap.add_argument("--screenshot-only", action="store_true", help="retake docs/serve.png from the runs of the last "
                    "results (serve.json) kept in --runs")
    args = ap.parse_args()
    runs = Path(args.runs or tempfile.mkdtemp(prefix="gaitpredict-serve-"))
    server = Server(runs)
    if args.screenshot_only:
        knee = json.loads(OUT.read_text())["pairs"]["knee_brace_20_to_25_deg"]
        try:
            screenshot(server.url, knee["warm"]["run"], knee["cold"]["run"], SHOT)
        finally:
            server.stop()
        return
    pairs = {}
    try:
        for name, (scenario, change) in PAIRS.items():
            cold = server.predict(scenario, {}, warm=False)
            warm = server.predict(scenario, change, warm=True)
            pairs[name] = {"scenario": scenario, "cold": cold, "warm": warm, "met": {
                "warm": warm["wall_s"] <= TARGETS["warm_wall_s_max"] and warm["objective"] == 0.0,
                "cold": cold["wall_s"] <= TARGETS["cold_wall_s_max"] and cold["objective"] == 0.0}}
            print(name, json.dumps(pairs[name]), flush=True)
        if not args.no_screenshot:
            knee = pairs["knee_brace_20_to_25_deg"]
            screenshot(server.url, knee["warm"]["run"], knee["cold"]["run"], SHOT)
    finally:
        server.stop()
    result = {"what": "gaitpredict serve: a cold default prediction, then one condition parameter changed and "
                      "re-predicted warm; timed from the request to the finished run, through the HTTP interface",
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "load_average_at_end": [round(x, 2) for x in os.getloadavg()]},
              "pairs": pairs, "targets": TARGETS, "command": "nice -n 19 .venv/bin/python benchmarks/serve.py"}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
