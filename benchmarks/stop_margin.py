"""How far a swinging knee passes the brace's stop, by where the simulated stop engages.

A joint stop is a soft MuJoCo limit (solref time constant ``stiffness_s``): a knee that swings into
it passes it by a fraction of a degree before it stops. ``JointStop.margin_deg`` makes the simulated
stop engage that much inside the stated angle. This benchmark walks one fixed candidate, the
default ``knee_brace`` prediction of ``docs/results/prediction_brace_general_ramp_rerun.json``
(found with no margin), with the stop's margin at 0-1.5 deg (and the stiffest time constant the
model's timestep allows, 0.004 s, at margin 0), from 9 start phases jittered by up to 2 % of the
cycle: the cycles walked, the right knee's peak flexion (each scored cycle; the largest over the
walks), the walks whose every scored cycle stays at most 20 deg, and the worst cycle's flight share
and 95th-percentile vertical GRF.

Writes benchmarks/results/stop_margin.json. Run: .venv/bin/python benchmarks/stop_margin.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.predict import evaluate as E
from gaitpredict.rundir import write_json
from gaitpredict.scenarios import files
from gaitpredict.scenarios.schema import compile_scenario
from gaitpredict.sim import realism
from machine import machine

ROOT = Path(__file__).parents[1]
CANDIDATE = ROOT / "docs" / "results" / "prediction_brace_general_ramp_rerun.json"
SETTINGS = [(0.0, 0.005), (0.0, 0.004), (0.5, 0.005), (0.75, 0.005), (1.0, 0.005), (1.5, 0.005)]
STATED_DEG = 20.0


def walks(margin_deg: float, stiffness_s: float, vector: np.ndarray) -> dict:
    scenario = files.load("knee_brace", [f"condition.stops.0.margin_deg={margin_deg}",
                                         f"condition.stops.0.stiffness_s={stiffness_s}"])[0]
    ctx = E.Context(compile_scenario(scenario).scenario)
    knee, scored = 7 + C.ACTUATED.index("knee_angle_r"), ctx.cfg.objective.scored_cycles
    rows = []
    for offset in np.linspace(-0.02, 0.02, 9):
        r = ctx.simulate(vector, offset)
        row = {"start_offset": round(float(offset), 4), "cycles": r.cycles_completed}
        if r.cycles_completed == ctx.cfg.objective.cycles:
            peaks = [float(np.degrees(-r.qpos[a:e, knee].min())) for a, e in r.cycle_bounds()[-scored:]]
            worst = realism.summary(r, threshold_n=ctx.sim.cfg.contact_threshold_n, skip=5, model=ctx.sim.model)["worst"]
            row.update(knee_peak_deg=[round(p, 3) for p in peaks], flight_pct=round(worst["flight_pct"], 2),
                       grf_p95_bw=round(worst["grf_p95_bw"], 3))
        rows.append(row)
    walked = [w for w in rows if "knee_peak_deg" in w]
    return {"margin_deg": margin_deg, "stiffness_s": stiffness_s, "walked": len(walked), "of": len(rows),
            "knee_peak_max_deg": round(max((max(w["knee_peak_deg"]) for w in walked), default=float("nan")), 2),
            "knee_peak_min_deg": round(min((min(w["knee_peak_deg"]) for w in walked), default=float("nan")), 2),
            "within_stated": sum(1 for w in walked if max(w["knee_peak_deg"]) <= STATED_DEG),
            "flight_pct_max": max((w["flight_pct"] for w in walked), default=None),
            "grf_p95_bw_max": max((w["grf_p95_bw"] for w in walked), default=None), "walks": rows}


def main() -> None:
    vector = np.array(json.loads(CANDIDATE.read_text())["vector"])
    result = {"what": f"the default knee_brace prediction's candidate ({CANDIDATE.relative_to(ROOT)}) walked 15 cycles "
                      "from 9 start phases (offsets -0.02..0.02 of the cycle) with the right knee's stop engaging "
                      f"margin_deg inside its stated {STATED_DEG:g} deg, at solref time constant stiffness_s; knee peak: "
                      "flexion in each of the last 10 cycles; within_stated: walks whose every scored cycle peaks at "
                      "most at the stated angle; flight and GRF p95: the worst cycle after the first 5",
              "machine": machine(), "rows": []}
    for margin, stiffness in SETTINGS:
        row = walks(margin, stiffness, vector)
        print({k: v for k, v in row.items() if k != "walks"}, flush=True)
        result["rows"].append(row)
    write_json(Path(__file__).parent / "results" / "stop_margin.json", result)


if __name__ == "__main__":
    main()
