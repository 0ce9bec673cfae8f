"""Soak: 2,000 simulations in one process, as a long prediction's worker runs them; the resident
memory must not grow (target: under 50 MB after the warm-up).

Each simulation is a stiff-knee candidate (a random vector of the modification space, a random
start phase) walked by the shipped policy for up to one gait cycle through ``evaluate_task``, the
prediction's own worker entry point; every 500 simulations the scenario switches between the
braced knee and no brace, so the per-process context (simulator, model, policy) is rebuilt too.

Writes benchmarks/results/soak.json. Run: .venv/bin/python benchmarks/soak.py
"""

from __future__ import annotations

import gc
import json
import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np

from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.sim.config import SimConfig

OUT = Path(__file__).parent / "results" / "soak.json"
SIMULATIONS = 2000
WARM_UP = 100
SAMPLE_EVERY = 100
TARGET_MB = 50.0


def rss_mb() -> float:
    """Resident set size of this process now (MB)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def scenario(braced: bool) -> E.ScenarioConfig:
    objective = O.ObjectiveConfig(cycles=1, scored_cycles=1)
    return E.ScenarioConfig(objective=objective) if braced else E.ScenarioConfig(sim=SimConfig(), objective=objective)


def main() -> None:
    rng = np.random.default_rng(18)
    scenarios = [scenario(True), scenario(False)]
    contexts = [E.Context(c) for c in scenarios]
    lo, hi = scenarios[0].space.bounds()
    samples, outcomes = [], {}
    t0 = time.perf_counter()
    base = None
    for k in range(SIMULATIONS):
        ctx = contexts[(k // 500) % 2]
        vector = lo + rng.uniform(0.3, 0.7, lo.size) * (hi - lo)
        out = E.evaluate_task(ctx, (vector, float(rng.uniform(-0.02, 0.02))))
        outcomes[out["failure"] or "walked"] = outcomes.get(out["failure"] or "walked", 0) + 1
        if k + 1 == WARM_UP:
            gc.collect()
            base = rss_mb()
        if (k + 1) % SAMPLE_EVERY == 0:
            samples.append({"simulations": k + 1, "rss_mb": round(rss_mb(), 1)})
            print(samples[-1], flush=True)
    wall = time.perf_counter() - t0
    gc.collect()
    end = rss_mb()
    after_warm_up = [s["rss_mb"] for s in samples if s["simulations"] >= WARM_UP]
    result = {
        "what": f"{SIMULATIONS} simulations in one process through evaluate_task (stiff-knee candidates, shipped "
                "policy, up to 1 cycle, random start phases; braced / unbraced scenario switching every 500)",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__},
        "simulations": SIMULATIONS,
        "wall_s": round(wall, 1),
        "outcomes": outcomes,
        "rss_mb_after_warm_up": round(base, 1),
        "rss_mb_end": round(end, 1),
        "rss_growth_mb": round(end - base, 1),
        "rss_mb_max_after_warm_up": max(after_warm_up),
        "samples": samples,
        "target_growth_mb_max": TARGET_MB,
        "passed": end - base < TARGET_MB,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "samples"}, indent=1))
    if not result["passed"]:
        raise SystemExit(f"soak: RSS grew {end - base:.1f} MB (target under {TARGET_MB} MB)")


if __name__ == "__main__":
    main()
