"""Full predictions of every built-in scenario with the shipped policy, for docs/prediction.md.

Each scenario runs as ``gaitpredict predict --scenario NAME --run-dir RUNS/NAME`` (its default
budget, robustness over 100 start phases, the report), one after the other; a finished run is kept
and an interrupted one resumed. Then each run's figures go to docs/results/scenarios/NAME.json:
prediction, robustness, realism, pelvic obliquity, push-off and stride against the same policy's
walk without the condition, and the compensations of the 13th cycle against the reference.

  .venv/bin/python benchmarks/scenarios.py [--runs runs/scenarios] [--only NAME ...]
  .venv/bin/python benchmarks/scenarios.py --table      # the docs table, from docs/results/scenarios

Each JSON's ``machine`` holds the speed probe of ``benchmarks/machine.py`` taken before its search.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.model import skeleton
from gaitpredict.predict import compensation
from gaitpredict.predict import evaluate as E
from gaitpredict.predict.run import load_config
from gaitpredict.rundir import write_json
from gaitpredict.scenarios import files
from gaitpredict.sim import realism
from gaitpredict.sim.realism import body_weight_n
from gaitpredict.sim.reference import reference_qpos_qvel
from gaitpredict.sim.rollout import Rollout, heading_yaw
from gaitpredict.sim.simulator import Simulator
from machine import machine, walk_15_cycles_s

OUT = Path(__file__).parents[1] / "docs" / "results" / "scenarios"


def run(name: str, run_dir: Path) -> float:
    """Predict ``name`` into ``run_dir`` (resuming an interrupted run); the wall time (s)."""
    if (run_dir / "report.html").is_file():
        return float("nan")
    cmd = [sys.executable, "-m", "gaitpredict.cli", "predict"]
    cmd += ["--resume", str(run_dir)] if (run_dir / "state.npz").is_file() else ["--scenario", name, "--run-dir",
                                                                                 str(run_dir)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t0


def hip_height_difference_cm(model, qpos: np.ndarray) -> float:
    """Mean height of the right hip centre above the left (cm) over the rows of ``qpos``: pelvic
    obliquity as a clinician reads it (positive: the right side higher, hip hiking on the right)."""
    data = mujoco.MjData(model)
    right, left = model.body("femur_r").id, model.body("femur_l").id
    out = []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out.append(data.xpos[right][1] - data.xpos[left][1])
    return round(100.0 * float(np.mean(out)), 2)


def walk_measures(rollout: Rollout, body_weight_n: float, scored: int) -> dict | None:
    """Push-off and stride of the scored cycles: each foot's peak propulsive ground force (along the
    pelvis heading, body weights), the right ankle's peak plantarflexion (deg), stride time (s), and
    speed (m/s: the pelvis's straight-line horizontal distance over the scored cycles' duration;
    a walk that turns is measured along its own path, not along x)."""
    b = rollout.cycle_bounds()[-scored:]
    if not b:
        return None
    ankle = 7 + C.ACTUATED.index("ankle_angle_r")
    span = (b[-1][1] - b[0][0]) * rollout.dt_s
    yaw = heading_yaw(rollout.qpos)
    # the pelvis forward axis on the floor is (cos yaw, 0, -sin yaw) (x forward, y up, z to the right)
    forward = rollout.grf_n[:, :, 0] * np.cos(yaw)[:, None] - rollout.grf_n[:, :, 2] * np.sin(yaw)[:, None]
    moved = rollout.qpos[b[-1][1], [0, 2]] - rollout.qpos[b[0][0], [0, 2]]
    return {"propulsive_peak_r_bw": round(float(np.mean([forward[a:e, 0].max() for a, e in b])) / body_weight_n, 3),
            "propulsive_peak_l_bw": round(float(np.mean([forward[a:e, 1].max() for a, e in b])) / body_weight_n, 3),
            "ankle_r_peak_plantarflexion_deg": round(float(np.mean([-np.degrees(rollout.qpos[a:e, ankle].min())
                                                                    for a, e in b])), 2),
            "stride_s": round(span / len(b), 3),
            "speed_m_s": round(float(np.hypot(*moved)) / span, 3)}


def baseline() -> tuple[dict, np.ndarray]:
    """The same measures of the shipped policy walking the unmodified C0-1 with no condition, and
    its 13th cycle's coordinates."""
    sim, ref = Simulator(), E.load_reference("C0-1")
    r = sim.run(ref, cycles=15, policy=E.load_policy("shipped"))
    real = realism.summary(r, ref, threshold_n=sim.cfg.contact_threshold_n, skip=5, model=sim.model)
    return (walk_measures(r, body_weight_n(sim.model), 10) | {"realism": real["mean"], "turn_deg": round(realism.turn_deg(r), 1)},
            compensation.cycle_coordinates(r, 12))


def summary(name: str, run_dir: Path, wall_s: float, normal: tuple[dict, np.ndarray]) -> dict:
    cfg = load_config(run_dir)
    pred = E.load_json(run_dir / "prediction.json")
    rob = E.load_json(run_dir / "robustness.json")
    rollout = Rollout.load(run_dir / "best_rollout.npz")
    ref = compensation.reference_cycle(E.load_reference(cfg.scenario.reference))
    bounds = rollout.cycle_bounds()
    k = min(12, len(bounds) - 1)
    cycle = compensation.cycle_coordinates(rollout, k) if k >= 0 else None
    comp = compensation.compensations(cycle, ref) if cycle is not None else []
    comp_walk = compensation.compensations(cycle, normal[1]) if cycle is not None else []
    model = skeleton.load_model(cfg.scenario.sim.model, cfg.scenario.sim.condition.body())
    scored = bounds[-cfg.scenario.objective.scored_cycles:]
    hips = None if not scored else {
        "prediction": hip_height_difference_cm(model, rollout.qpos[scored[0][0]:scored[-1][1]:10]),
        "reference": hip_height_difference_cm(skeleton.load_model(), reference_qpos_qvel(
            skeleton.load_model(), E.load_reference(cfg.scenario.reference), np.linspace(0, 1, 100, endpoint=False))[0])}
    return {
        "scenario": name, "title": cfg.scenario.title, "run": str(run_dir),
        "policy": pred["policy"], "policy_file_sha256": pred["policy_file_sha256"],
        "walked": f"{pred['cycles_completed']} of {pred['cycles_target']}", "success": pred["success"],
        "failure": pred["failure"], "objective": pred["objective"], "terms": pred["terms"],
        "constraints_met": pred["constraints_met"], "constraints": pred["constraints"],
        "robustness": {"n": rob["n"], "walked": rob["walked"], "constraints_held": rob["constraints_held"]},
        "generations": pred["generations"], "evaluations": pred["evaluations"], "search_wall_s": pred["search_wall_s"],
        "command_wall_s": None if np.isnan(wall_s) else round(wall_s, 1),
        "realism": {k2: pred["realism"].get(k2) for k2 in ("human_like", "mean", "checks")},
        "turn_deg": None if not bounds else round(realism.turn_deg(rollout), 1),
        "right_hip_above_left_cm": hips,
        "walk": walk_measures(rollout, body_weight_n(model), cfg.scenario.objective.scored_cycles),
        "walk_without_condition": normal[0], "compensation_cycle": k + 1, "compensations": comp,
        "compensations_vs_walk_without_condition": comp_walk,
    }


def _row(name, walked, cons, rob, m, walk, turn, human, search) -> str:
    def f(k, fmt="{:.1f}"):
        return fmt.format(m[k]) if m.get(k) is not None else "-"
    push = f"{walk['propulsive_peak_r_bw']:.2f} / {walk['propulsive_peak_l_bw']:.2f}" if walk else "-"
    return (f"| {name} | {walked} | {cons} | {rob} | {f('flight_pct')} | {f('double_support_pct')} | "
            f"{f('stance_r_pct', '{:.0f}')} / {f('stance_l_pct', '{:.0f}')} | {f('grf_p95_bw', '{:.2f}')} | {push} | "
            f"{f('onsets_r')} / {f('onsets_l')} | {f('step_length_asym_pct')} | {f('speed_m_s', '{:.2f}')} | "
            f"{'-' if turn is None else f'{turn:.0f}'} | {human} | {search} |")


def table() -> str:
    """The markdown table of docs/prediction.md, one row per scenario's JSON, after the policy's
    walk without a condition."""
    rows = ["| scenario | walked | constraints (mean of the scored cycles) | robustness: walked / constraints held | "
            "flight % | double support % | stance R / L % | GRF p95 BW | push-off R / L BW | "
            "contact onsets per stride R / L | step length asymmetry % | speed m/s | turn (deg) | human-like | "
            "generations / search time |", "|" + "---|" * 15]
    results = [json.loads(p.read_text()) for p in sorted(OUT.glob("*.json"))]
    if results:
        normal = results[0]["walk_without_condition"]
        rows.append(_row("no condition (C0-1)", "15 of 15", "-", "-", normal["realism"], normal, normal.get("turn_deg"),
                         "-", "-"))
    for d in results:
        cons = "; ".join(f"{c['description']}: {c['mean_scored']:.1f} {'met' if c['violation'] == 0 else 'NOT met'}"
                         if c["mean_scored"] is not None else f"{c['description']}: not scored" for c in d["constraints"])
        r = d["robustness"]
        rows.append(_row(f"`{d['scenario']}`", d["walked"], cons or "none",
                         f"{r['walked']}/{r['n']} / {r['constraints_held']}", d["realism"]["mean"] or {}, d.get("walk"),
                         d.get("turn_deg"), "yes" if d["realism"]["human_like"] else "no",
                         f"{d['generations']} / {d['search_wall_s']:.0f} s"))
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", default="runs/scenarios")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--table", action="store_true", help="print the docs table and stop")
    args = ap.parse_args()
    if args.table:
        print(table())
        return
    OUT.mkdir(parents=True, exist_ok=True)
    normal = baseline()
    for name in args.only or files.builtin_names():
        run_dir = Path(args.runs) / name
        done = OUT / f"{name}.json"
        old = json.loads(done.read_text()) if (run_dir / "report.html").is_file() and done.is_file() else {}
        if "machine" in old:  # a finished run summarised again keeps its recorded time and machine
            wall, probe = old["command_wall_s"] or float("nan"), old["machine"]["walk_15_cycles_s"]
        else:
            probe = walk_15_cycles_s()  # the searches' budgets are wall time: how fast the machine was
            wall = run(name, run_dir)
        write_json(done, summary(name, run_dir, wall, normal) | {"machine": machine(walk_15_cycles_s=probe)})
        print(f"{name}: {OUT / f'{name}.json'}", flush=True)


if __name__ == "__main__":
    main()
