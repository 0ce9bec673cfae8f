"""How close the feet come to each other and to the other shank in the walk test.

The feet's contact spheres collide only with the floor (docs/simulator.md). This measures what
colliding feet would meet: the shipped policy walks 15 cycles from phase 0 on every C0 cycle (the
walk test of ``evaluate-policy``), and at every other physics step the smallest gap between a
contact sphere of one foot and one of the other foot, and between a foot's spheres and the other
leg's shank capsule (MuJoCo's ``mj_geomDistance``; negative: they overlap); and the same over one
cycle of the reference kinematics themselves (the measured curves posed on the skeleton, 500
phases), which tells the feet's geometry from what the controller does. Writes
benchmarks/results/foot_clearance.json. Run:

    .venv/bin/python benchmarks/foot_clearance.py
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import mujoco
import numpy as np

from gaitpredict.data.subjects import library
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim import reference
from gaitpredict.sim.simulator import Simulator

OUT = Path(__file__).parent / "results" / "foot_clearance.json"
FOOT_SPHERES = ("heel_lat", "heel_med", "ball_lat", "ball_med", "fore_lat", "fore_med")
EVERY = 2  # physics steps between two measurements (4 ms)
REACH_M = 0.2  # gaps beyond this are not resolved


def gaps(model: mujoco.MjModel, qpos: np.ndarray, every: int = EVERY) -> tuple[np.ndarray, np.ndarray]:
    """Per measured pose: the smallest foot-foot gap and the smallest foot-to-other-shank gap (m)."""
    data = mujoco.MjData(model)
    feet = {s: [model.geom(f"{n}_{s}").id for n in FOOT_SPHERES] for s in "rl"}
    shank = {s: model.geom(f"shank_{s}").id for s in "rl"}
    foot_foot, foot_shank = [], []
    for q in qpos[::every]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        foot_foot.append(min(mujoco.mj_geomDistance(model, data, a, b, REACH_M, None)
                             for a in feet["r"] for b in feet["l"]))
        foot_shank.append(min(mujoco.mj_geomDistance(model, data, f, shank[o], REACH_M, None)
                              for s, o in (("r", "l"), ("l", "r")) for f in feet[s]))
    return np.array(foot_foot), np.array(foot_shank)


def main() -> None:
    sim, policy = Simulator(), shipped_policy()
    rows = []
    for i, curves in enumerate(library("built-in"), start=1):
        r = sim.run(curves, start_phase=0.0, cycles=15, policy=policy)
        ff, fs = gaps(sim.model, r.qpos)
        ref_q, _ = reference.reference_qpos_qvel(sim.model, curves, np.linspace(0.0, 1.0, 500, endpoint=False))
        rff, rfs = gaps(sim.model, ref_q, every=1)
        rows.append({"cycle": f"C0-{i}", "cycles_walked": r.cycles_completed,
                     "foot_foot_min_gap_mm": round(float(ff.min()) * 1000, 1),
                     "foot_foot_overlap_share_pct": round(float((ff < 0).mean()) * 100, 2),
                     "foot_other_shank_min_gap_mm": round(float(fs.min()) * 1000, 1),
                     "reference_foot_foot_min_gap_mm": round(float(rff.min()) * 1000, 1),
                     "reference_foot_foot_overlap_share_pct": round(float((rff < 0).mean()) * 100, 2),
                     "reference_foot_other_shank_min_gap_mm": round(float(rfs.min()) * 1000, 1)})
        print(rows[-1])
    result = {
        "what": "shipped policy, walk test (15 cycles from phase 0 per C0 cycle): smallest gap between the two feet's "
                "contact spheres and between a foot's spheres and the other shank, every "
                f"{EVERY} physics steps (negative: overlap; share: of the measured steps); reference_*: the same "
                "over one cycle of the reference kinematics posed on the skeleton (500 phases)",
        "machine": {"python": platform.python_version(), "mujoco": mujoco.__version__},
        "rows": rows,
        "walks_with_foot_overlap": sum(r["foot_foot_min_gap_mm"] < 0 for r in rows),
        "foot_foot_min_gap_mm": min(r["foot_foot_min_gap_mm"] for r in rows),
        "foot_other_shank_min_gap_mm": min(r["foot_other_shank_min_gap_mm"] for r in rows),
        "reference_cycles_with_foot_overlap": sum(r["reference_foot_foot_min_gap_mm"] < 0 for r in rows),
        "reference_foot_foot_min_gap_mm": min(r["reference_foot_foot_min_gap_mm"] for r in rows),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
