"""Foot-floor contact softness against the realism measures, with one fixed policy.

For each setting of the foot contact (MuJoCo solref time constant and damping ratio, solimp dmin,
dmax and width), the walk test of ``evaluate-policy`` (15 cycles from phase 0 on every C0 cycle)
and the realism measures of each walk (``sim.realism``): how many walks meet every limit of a
human-like walk, and per limit the worst walk; how deep the loaded sole sinks (``sinking_mm``);
``breaks_worst_cycle_sum`` adds up, over the walks, the breaks (``sim.realism``: extra onsets that
end a contact loss of one or two physics steps) of each walk's worst cycle. The policy is held
fixed, so the table shows what the contact alone does. Writes benchmarks/results/contact.json. Run:

    .venv/bin/python benchmarks/contact.py [--policy shipped|PATH.npz]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from gaitpredict.data.subjects import library
from gaitpredict.model.skeleton import ModelConfig
from gaitpredict.policy.evaluation import evaluate_policy
from gaitpredict.policy.mlp import SHIPPED, NumpyPolicy
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator

OUT = Path(__file__).parent / "results" / "contact.json"
#: (solref s, damping ratio, solimp dmin, dmax, width m): MuJoCo's default impedance with the
#: earlier softer solref, the default now, and neighbours of it.
SETTINGS = ((0.025, 1.5, 0.9, 0.95, 0.001), (0.025, 1.0, 0.9, 0.95, 0.001), (0.025, 1.0, 0.75, 0.9, 0.004),
            (0.025, 1.0, 0.8, 0.9, 0.003), (0.025, 1.0, 0.75, 0.85, 0.004), (0.03, 1.0, 0.75, 0.9, 0.004),
            (0.025, 1.0, 0.75, 0.9, 0.006), (0.025, 1.0, 0.5, 0.9, 0.005))


def _worst(rows: list[dict], key: str, pick) -> float | None:
    vals = [r["realism"]["worst"][key] for r in rows if key in r["realism"].get("worst", {})]
    vals = [v[0] if isinstance(v, list) and pick is min else v[-1] if isinstance(v, list) else v for v in vals]
    return round(pick(vals), 3) if vals else None


def sinking_mm(policy, cfg: SimConfig) -> float:
    """How deep the right foot's deepest contact sphere is in the floor (mm), median over the
    physics steps where the right foot carries more than 0.8 body weights (C0-1, cycles 3-6)."""
    sim = Simulator(cfg)
    r = sim.run(library(cfg.model.subject)[0], cycles=6, policy=policy)
    m, d = sim.model, mujoco.MjData(sim.model)
    foot = m.body("calcn_r").id
    spheres = [g for g in range(m.ngeom) if m.geom_bodyid[g] == foot and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    bw = float(-m.opt.gravity[1] * m.body_subtreemass[1])
    start = r.cycle_bounds()[2][0]
    depth = []
    for s in range(start, r.steps - 1):
        if r.grf_vertical_n[s + 1, 0] > 0.8 * bw:  # the sensor of step s+1 reads the state after step s
            d.qpos[:] = r.qpos[s]
            mujoco.mj_kinematics(m, d)
            depth.append(-min(d.geom_xpos[g][1] - m.geom_size[g][0] for g in spheres))
    return round(1000 * float(np.median(depth)), 2)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="shipped")
    args = p.parse_args()
    path = SHIPPED if args.policy == "shipped" else Path(args.policy)
    policy = NumpyPolicy.load(path)
    default = ModelConfig()
    rows = []
    for ref, damp, dmin, dmax, width in SETTINGS:
        model = replace(default, foot_solref_s=ref, foot_dampratio=damp, foot_solimp_dmin=dmin, foot_solimp_dmax=dmax,
                        foot_solimp_width_m=width)
        t0 = time.perf_counter()
        walk = evaluate_policy(policy, cfg=replace(SimConfig(), model=model))["rows"]
        one_onset = [r for r in walk if r["realism"].get("worst", {}).get("onsets_r", 9) <= 1
                     and r["realism"]["worst"].get("onsets_l", 9) <= 1]
        rows.append({
            "solref_s": ref, "dampratio": damp, "solimp": [dmin, dmax, width],
            "default": model == default, "walks_15_cycles": sum(r["success"] for r in walk), "walks": len(walk),
            "human_like": sum(r["human_like"] for r in walk), "one_onset_per_foot": len(one_onset),
            "breaks_worst_cycle_sum": sum(r["realism"]["worst"].get("breaks_r", 0)
                                                + r["realism"]["worst"].get("breaks_l", 0) for r in walk
                                                if "worst" in r["realism"]),
            "flight_pct_max": _worst(walk, "flight_pct", max), "double_support_pct_min": _worst(walk, "double_support_pct", min),
            "double_support_pct_max": _worst(walk, "double_support_pct", max), "grf_p95_bw_max": _worst(walk, "grf_p95_bw", max),
            "grf_peak_bw_max": _worst(walk, "grf_peak_bw", max), "grf_corr_r_min": _worst(walk, "grf_corr_r", min),
            "joint_rms_mean_deg_max": _worst(walk, "joint_rms_mean_deg", max),
            "joint_rms_max_deg_max": _worst(walk, "joint_rms_max_deg", max),
            "sinking_mm": sinking_mm(policy, replace(SimConfig(), model=model)), "wall_s": round(time.perf_counter() - t0, 1)})
        print(json.dumps(rows[-1]), flush=True)
    result = {
        "what": "walk test (15 cycles from phase 0 on each C0 cycle) of one fixed policy under each foot contact "
                "setting; per limit the worst walk (sim.realism.LIMITS)",
        "policy": str(path.name if args.policy == "shipped" else path),
        "policy_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "command": f"python benchmarks/contact.py --policy {args.policy}",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "settings": rows,
    }
    tmp = OUT.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(OUT)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
