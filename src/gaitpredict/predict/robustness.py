"""Robustness of a prediction (Bonis et al.): re-simulate the best candidate from start phases
drawn uniformly within +-jitter of the optimised one; count how many walk the scenario's cycles and
in how many of those every constraint of its objective holds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gaitpredict.errors import GaitError
from gaitpredict.predict import evaluate as E
from gaitpredict.predict.objective import describe
from gaitpredict.predict.run import load_config
from gaitpredict.rundir import check_writable, save_npz

#: The gait cycle (0-based) that Figure 1 of the paper shows: the 13th.
FIGURE_CYCLE = 12


def robustness(run_dir: Path, executor, *, n: int = 100, jitter: float = 0.02, seed: int = 1) -> dict:
    """Robustness figures of a finished run; also written to ``robustness.json``."""
    run_dir = Path(run_dir)
    cfg = load_config(run_dir)
    pred = E.load_json(run_dir / "prediction.json")
    check_writable(run_dir)  # before any simulation
    try:
        vector = np.array(pred["vector"], dtype=float)
    except (KeyError, TypeError, ValueError):
        vector = np.zeros(0)
    if vector.shape != (cfg.scenario.space.size,) or not np.isfinite(vector).all():
        raise GaitError(f"{run_dir / 'prediction.json'}: vector of {cfg.scenario.space.size} finite numbers "
                        f"expected, found shape {vector.shape}")
    offsets = np.random.default_rng(np.random.SeedSequence([seed, 7])).uniform(-jitter, jitter, n)
    # Keep the Figure-1 cycle (the 13th, or the last of a shorter walk) of every run.
    keep = min(FIGURE_CYCLE, cfg.scenario.objective.cycles - 1)
    tasks = [(vector, float(o), keep) for o in offsets]
    results = executor.map(E.evaluate_task, tasks, setup=E.ContextSetup(cfg.scenario))
    cycles = np.array([r["cycle"] if r["success"] and r.get("cycle") is not None else np.full((101, 29), np.nan)
                       for r in results])
    save_npz(run_dir / "robustness_cycles.npz", cycles=cycles, offsets=offsets,
             success=np.array([r["success"] for r in results]))
    walked = [r for r in results if r["success"]]
    held = [r for r in walked if r["constraints_met"]]
    out = {"n": n, "jitter": jitter, "seed": seed, "cycles": cfg.scenario.objective.cycles, "walked": len(walked),
           "constraints_held": len(held), "constraints": [describe(t) for t in cfg.scenario.objective.constraints],
           "offsets": offsets.tolist(),
           "per_run": [{"offset": float(o), "success": r["success"], "cycles": r["cycles"], "failure": r["failure"],
                        "constraints": r["constraints"], "constraints_met": r["constraints_met"]}
                       for o, r in zip(offsets, results)]}
    E.save_json(run_dir / "robustness.json", out)
    return out
