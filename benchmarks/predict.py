"""Prediction throughput: simulations per second on 2 cores with each backend, and the wall time
of a full stiff-knee prediction.

Writes benchmarks/results/predict.json. Run:
  .venv/bin/python benchmarks/predict.py [--prediction-run RUN]
``--prediction-run`` adds the search wall time of a finished ``gaitpredict predict`` run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from gaitpredict.parallel.executors import make_executor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict.run import PredictConfig, PredictionRun

OUT = Path(__file__).parent / "results" / "predict.json"
CANDIDATES = 16


def sims_per_second(name: str, cfg: PredictConfig) -> dict:
    run = PredictionRun(cfg, Path("unused"))
    rng = np.random.default_rng(0)
    tasks = [(run.to_physical(run.x0() + 0.05 * rng.standard_normal(run.space.size)), 0.0) for _ in range(CANDIDATES)]
    setup = E.ContextSetup(cfg.scenario)
    t_start = time.perf_counter()
    ex = make_executor(name, workers=2)
    start_s = time.perf_counter() - t_start
    try:
        ex.map(E.evaluate_task, tasks[:2], setup=setup)  # workers build their simulator once
        t0 = time.perf_counter()
        out = ex.map(E.evaluate_task, tasks, setup=setup)
        wall = time.perf_counter() - t0
    finally:
        ex.close()
    simulated = sum(o["failure_time_s"] if o["failure"] else o["cycles"] * 1.0 for o in out)
    return {"simulations_per_s": round(CANDIDATES / wall, 2), "wall_s": round(wall, 3),
            "startup_s": round(start_s, 2), "candidates": CANDIDATES,
            "mean_cycles_walked": round(float(np.mean([o["cycles"] for o in out])), 2),
            "approx_simulated_s": round(simulated, 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--prediction-run", default=None)
    args = ap.parse_args()
    cfg = PredictConfig()
    result = {"what": f"stiff-knee candidates near C0-1 (policy {cfg.scenario.policy}), 15-cycle objective",
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "backends": {}}
    for name in ("serial", "pool", "ray"):
        try:
            result["backends"][name] = sims_per_second(name, cfg)
        except Exception as exc:  # e.g. Ray not installed
            result["backends"][name] = {"error": str(exc)}
    if args.prediction_run:
        pred = json.loads((Path(args.prediction_run) / "prediction.json").read_text())
        result["full_prediction"] = {k: pred[k] for k in ("search_wall_s", "generations", "evaluations", "objective",
                                                         "cycles_completed", "constraints_met", "parameters")}
        result["full_prediction"]["run"] = str(args.prediction_run)
        result["targets"] = {"full_prediction_wall_s_max": 900}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
