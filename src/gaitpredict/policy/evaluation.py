"""Walk test of a policy: 15 gait cycles from phase 0 on every C0 cycle, with tracking error and
the realism measures of each walk (``sim.realism``)."""

from __future__ import annotations

import numpy as np

from gaitpredict.sim import realism
from gaitpredict.sim.condition import ConditionConfig, JointStop
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator

TRAINING = range(8)


def tracking_rms_deg(rollout, curves) -> float:
    """RMS error (deg) of the 23 actuated joint angles against the reference over the run."""
    if rollout.steps == 0:
        return float("nan")
    phases = rollout.start_phase + rollout.time_s / rollout.period_s
    ref = curves.targets(phases)[:, 6:]
    err = rollout.qpos[:, 7:] - ref
    return float(np.degrees(np.sqrt(np.mean(err**2))))


def evaluate_policy(policy, *, cycles: int = 15, cfg: SimConfig = SimConfig(), library=None,
                    knee_brace_deg: float | None = None) -> dict:
    """A row per C0 cycle: walked cycles, success, failure, tracking RMS; and success counts.

    With ``knee_brace_deg`` the right knee is braced at that flexion and each reference's knee
    curve is clipped where the stop engages (the stiff-knee prediction's starting point); rows add
    the right knee's peak flexion."""
    from dataclasses import replace

    from gaitpredict.curves.modification import clip_offsets
    from gaitpredict.data.subjects import library as subject_library

    library = library or subject_library(cfg.model.subject)
    brace = () if knee_brace_deg is None else (JointStop("knee_angle_r", min_deg=-knee_brace_deg),)
    condition = ConditionConfig(stops=brace)
    sim = Simulator(replace(cfg, condition=condition))
    rows = []
    for k, curves in enumerate(library):
        if knee_brace_deg is not None:
            j = curves.coordinate_names.index("knee_angle_r")
            values = curves.values.copy()
            values[j] += np.radians(clip_offsets(curves, "knee_angle_r", condition.engaged_deg()["knee_angle_r"][0], np.inf))
            curves = curves.derived(name=curves.name, positions=curves.positions, values=values, changed=[j])
        r = sim.run(curves, start_phase=0.0, cycles=cycles, policy=policy)
        ok = r.success and r.cycles_completed >= cycles
        row = {"cycle": curves.name, "set": "train" if k in TRAINING else "held-out",
               "cycles_walked": r.cycles_completed, "success": ok, "failure": r.failure or "-",
               "failure_time_s": round(r.failure_time_s, 3), "tracking_rms_deg": round(tracking_rms_deg(r, curves), 2)}
        if knee_brace_deg is not None:
            knee = r.peak_knee_flexion_deg("r")
            row["knee_peak_r_deg"] = round(float(knee.max()), 2) if knee.size else None
        real = realism.summary(r, curves, threshold_n=cfg.contact_threshold_n, model=sim.model,
                                subject=cfg.model.subject)
        row["human_like"] = real["human_like"]
        row["realism"] = real
        rows.append(row)
    train = [r for r in rows if r["set"] == "train"]
    held = [r for r in rows if r["set"] != "train"]
    return {"rows": rows, "cycles": cycles, "train_success": sum(r["success"] for r in train), "train_total": len(train),
            "heldout_success": sum(r["success"] for r in held), "heldout_total": len(held),
            "human_like": sum(r["success"] and r["human_like"] for r in rows), "limits": realism.LIMITS}
