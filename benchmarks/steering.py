"""Heading feedback: how straight the shipped policy walks, and how human-like, by its gain.

The shipped policy keeps no walking direction (its observation is in the heading frame); its C0
walks turn by up to 63 deg. ``SimConfig.steer_gain`` adds a feedback outside the policy: both hips'
rotation targets move against the change of direction since the start (docs/policy.md). For each
gain this walks the shipped policy's walk test (15 cycles from phase 0 on each of the 11 C0 cycles;
realism over cycles 3-15, worst cycle of each walk, ``sim.realism``) and measures each walk's turn:
the largest change of walking direction from the start (``realism.turn_deg``) and the mean change
a cycle over the last 10 cycles (what the objective's ``heading`` term scores; its tolerance is 1).

Writes benchmarks/results/steering.json. Run: .venv/bin/python benchmarks/steering.py [--gains 0,0.2,...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gaitpredict.curves.curveset import default_library
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.predict import objective as O
from gaitpredict.rundir import write_json
from gaitpredict.sim import realism
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator
from machine import machine

RESULTS = Path(__file__).parent / "results" / "steering.json"


def walk_test(gain: float) -> dict:
    sim, policy = Simulator(SimConfig(steer_gain=gain)), shipped_policy()
    rows = []
    for ref in default_library():
        r = sim.run(ref, cycles=15, policy=policy)
        s, turn = realism.summary(r, ref, model=sim.model), realism.turn_deg(r)
        rows.append({"cycle": ref.name, "cycles_walked": r.cycles_completed, "human_like": bool(s.get("human_like")),
                     "failed_limits": sorted(k for k, ok in s.get("checks", {}).items() if not ok),
                     "turn_deg": None if turn is None else round(turn, 1),
                     "turn_deg_per_cycle_last10": round(O.heading(r, tolerance_deg_per_cycle=0.0), 2)
                     if r.cycle_bounds() else None})
    turns = [x["turn_deg"] for x in rows if x["turn_deg"] is not None]
    per_cycle = [x["turn_deg_per_cycle_last10"] for x in rows if x["turn_deg_per_cycle_last10"] is not None]
    return {"walk_15": sum(x["cycles_walked"] == 15 for x in rows), "human_like": sum(x["human_like"] for x in rows),
            "turn_deg_range": [min(turns), max(turns)] if turns else None,
            "turn_deg_median": float(np.median(turns)) if turns else None,
            "turn_deg_per_cycle_last10_max": max(per_cycle) if per_cycle else None,
            "within_heading_tolerance": int(sum(v <= 1.0 for v in per_cycle)), "walks": rows}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gains", default="0,0.2,0.3,0.4,0.5,0.6")
    args = p.parse_args()
    gains = [float(g) for g in args.gains.split(",")]
    out = {"what": __doc__.split("\n\n")[1].replace("\n", " "), "machine": machine(),
           "command": "python benchmarks/steering.py " + " ".join(sys.argv[1:]), "gains": {}}
    for g in gains:
        out["gains"][f"{g:g}"] = walk_test(g)
        r = out["gains"][f"{g:g}"]
        print(f"gain {g:g}: walk 15 {r['walk_15']}/11, human-like {r['human_like']}/11, turn {r['turn_deg_range']} deg, "
              f"last-10 turn within 1 deg/cycle {r['within_heading_tolerance']}/11", flush=True)
    write_json(RESULTS, out)
    print(f"results: {RESULTS}")


if __name__ == "__main__":
    main()
