"""Foot-floor contact softness and the control hold against the realism measures, with fixed policies.

For each setting of the foot contact (MuJoCo solref time constant and damping ratio, solimp dmin,
dmax and width) and of ``SimConfig.correction_ramp`` (each policy correction ramped over its control
interval, or held), the walk test of ``evaluate-policy`` (15 cycles from phase 0 on every C0 cycle)
and the realism measures of each walk (``sim.realism``): how many walks meet every limit of a
human-like walk, and per limit the worst walk; how deep the loaded sole sinks and the one-step
force drops (``foot_measures``);
``breaks_worst_cycle_sum`` adds up, over the walks, the breaks (``sim.realism``: extra onsets that
end a contact loss of one or two physics steps) of each walk's worst cycle. The policy is held
fixed, so the table shows what the contact and the hold alone do. Writes
benchmarks/results/contact.json. Run:

    .venv/bin/python benchmarks/contact.py [--policy shipped|PATH.npz ...]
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
from gaitpredict.policy.evaluation import evaluate_policy
from gaitpredict.policy.mlp import SHIPPED, NumpyPolicy
from gaitpredict.rundir import write_json
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator

OUT = Path(__file__).parent / "results" / "contact.json"
#: (solref s, damping ratio, solimp dmin, dmax, width m, correction ramp): MuJoCo's default
#: impedance with the earlier softer solref and held corrections (the earlier default), the default
#: contact with held corrections and neighbours of it, each change alone, and the default now.
SETTINGS = ((0.025, 1.5, 0.9, 0.95, 0.001, False), (0.025, 1.0, 0.9, 0.95, 0.001, False),
            (0.025, 1.0, 0.75, 0.9, 0.004, False), (0.025, 1.0, 0.8, 0.9, 0.003, False),
            (0.025, 1.0, 0.75, 0.85, 0.004, False), (0.03, 1.0, 0.75, 0.9, 0.004, False),
            (0.025, 1.0, 0.75, 0.9, 0.006, False), (0.025, 1.0, 0.5, 0.9, 0.005, False),
            (0.025, 1.5, 0.9, 0.95, 0.001, True), (0.025, 1.0, 0.75, 0.9, 0.004, True))


def _worst(rows: list[dict], key: str, pick) -> float | None:
    """The worst walk's value of ``key`` (``pick``: min or max); a range's low or high end."""
    vals = [r["realism"]["worst"][key] for r in rows if key in r["realism"].get("worst", {})]
    vals = [(v[0] if pick is min else v[1]) if isinstance(v, list) else v for v in vals]
    return round(pick(vals), 3) if vals else None


def foot_measures(policy, cfg: SimConfig) -> dict:
    """On C0-1, 15 cycles: how deep the right foot's deepest contact sphere is in the floor (mm),
    median over the physics steps of cycles 3-15 where that foot carries more than 0.8 body weights;
    and the one-step force drops of either foot (from above 100 N to below the contact threshold),
    with how many fell on the first physics step of a control interval."""
    sim = Simulator(cfg)
    r = sim.run(library(cfg.model.subject)[0], cycles=15, policy=policy)
    m, d = sim.model, mujoco.MjData(sim.model)
    foot = m.body("calcn_r").id
    spheres = [g for g in range(m.ngeom) if m.geom_bodyid[g] == foot and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    bw = float(-m.opt.gravity[1] * m.body_subtreemass[1])
    g = r.grf_vertical_n
    depth = []
    for s in range(r.cycle_bounds()[2][0], r.steps - 1):
        if g[s + 1, 0] > 0.8 * bw:  # the sensor of step s+1 reads the state after step s
            d.qpos[:] = r.qpos[s]
            mujoco.mj_kinematics(m, d)
            depth.append(-min(d.geom_xpos[k][1] - m.geom_size[k][0] for k in spheres))
    drops = np.flatnonzero(((g[1:] < cfg.contact_threshold_n) & (g[:-1] > 100.0)).any(axis=1)) + 1
    return {"sinking_mm": round(1000 * float(np.median(depth)), 2), "force_drops": int(drops.size),
            "force_drops_at_interval_start": int(np.sum(drops % cfg.control_substeps == 0))}


def walk_tests(policy) -> list[dict]:
    default = SimConfig()
    rows = []
    for ref, damp, dmin, dmax, width, ramp in SETTINGS:
        model = replace(default.model, foot_solref_s=ref, foot_dampratio=damp, foot_solimp_dmin=dmin,
                        foot_solimp_dmax=dmax, foot_solimp_width_m=width)
        cfg = replace(default, model=model, correction_ramp=ramp)
        t0 = time.perf_counter()
        walk = evaluate_policy(policy, cfg=cfg)["rows"]
        one_onset = [r for r in walk if r["realism"].get("worst", {}).get("onsets_r", 9) <= 1
                     and r["realism"]["worst"].get("onsets_l", 9) <= 1]
        rows.append({
            "solref_s": ref, "dampratio": damp, "solimp": [dmin, dmax, width], "correction_ramp": ramp,
            "default": cfg == default, "walks_15_cycles": sum(r["success"] for r in walk), "walks": len(walk),
            "human_like": sum(r["human_like"] for r in walk), "one_onset_per_foot": len(one_onset),
            "breaks_worst_cycle_sum": sum(r["realism"]["worst"].get("breaks_r", 0) + r["realism"]["worst"].get("breaks_l", 0)
                                          for r in walk if "worst" in r["realism"]),
            "flight_pct_max": _worst(walk, "flight_pct", max), "double_support_pct_min": _worst(walk, "double_support_pct", min),
            "double_support_pct_max": _worst(walk, "double_support_pct", max), "grf_p95_bw_max": _worst(walk, "grf_p95_bw", max),
            "grf_peak_bw_max": _worst(walk, "grf_peak_bw", max), "grf_corr_r_min": _worst(walk, "grf_corr_r", min),
            "joint_rms_mean_deg_max": _worst(walk, "joint_rms_mean_deg", max),
            "joint_rms_max_deg_max": _worst(walk, "joint_rms_max_deg", max),
            **foot_measures(policy, cfg), "wall_s": round(time.perf_counter() - t0, 1)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", nargs="+", default=["shipped"])
    args = p.parse_args()
    policies = []
    for name in args.policy:
        path = SHIPPED if name == "shipped" else Path(name)
        policies.append({"policy": name, "policy_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                         "settings": walk_tests(NumpyPolicy.load(path))})
    result = {
        "what": "walk test (15 cycles from phase 0 on each C0 cycle) of fixed policies under each foot contact "
                "setting and control hold; per limit the worst walk (sim.realism.LIMITS)",
        "command": f"python benchmarks/contact.py --policy {' '.join(args.policy)}",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "policies": policies,
    }
    write_json(OUT, result)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
