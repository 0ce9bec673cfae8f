"""Walk test of a policy: 15 gait cycles from phase 0 on every C0 cycle, with tracking error."""

from __future__ import annotations

import numpy as np

from gaitpredict.curves.curveset import default_library
from gaitpredict.sim.simulator import SimConfig, Simulator

TRAINING = range(8)


def tracking_rms_deg(rollout, curves) -> float:
    """RMS error (deg) of the 23 actuated joint angles against the reference over the run."""
    if rollout.steps == 0:
        return float("nan")
    phases = rollout.start_phase + rollout.time_s / rollout.period_s
    ref = curves.targets(phases)[:, 6:]
    err = rollout.qpos[:, 7:] - ref
    return float(np.degrees(np.sqrt(np.mean(err**2))))


def evaluate_policy(policy, *, cycles: int = 15, cfg: SimConfig = SimConfig(), library=None) -> dict:
    """A row per C0 cycle: walked cycles, success, failure, tracking RMS; and success counts."""
    library = library or default_library()
    sim = Simulator(cfg)
    rows = []
    for k, curves in enumerate(library):
        r = sim.run(curves, start_phase=0.0, cycles=cycles, policy=policy)
        ok = r.success and r.cycles_completed >= cycles
        rows.append({"cycle": curves.name, "set": "train" if k in TRAINING else "held-out",
                     "cycles_walked": r.cycles_completed, "success": ok, "failure": r.failure or "-",
                     "failure_time_s": round(r.failure_time_s, 3), "tracking_rms_deg": round(tracking_rms_deg(r, curves), 2)})
    train = [r for r in rows if r["set"] == "train"]
    held = [r for r in rows if r["set"] != "train"]
    return {"rows": rows, "cycles": cycles, "train_success": sum(r["success"] for r in train), "train_total": len(train),
            "heldout_success": sum(r["success"] for r in held), "heldout_total": len(held)}
