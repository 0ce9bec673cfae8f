"""Several seeds of one scenario, before and after the secondary criterion.

Runs ``gaitpredict predict --seeds N`` on a scenario (default: the default prediction,
``knee_brace``), which adds the several-seeds recipe (``predict.seeds.RECIPE``: the secondary
criterion ``preserve_sd`` (weight 1) and ``change`` (weight 0.1), a heading tolerance of 2 deg a
cycle, a smaller initial step, an 80-generation convergence window and 5 minutes a seed; ``--set``
overrides any of it), then reads the consensus of each seed's prediction ("after") and of each
seed's first feasible candidate ("before": what the search without a secondary criterion
predicts; the searches are identical up to that candidate). Writes
benchmarks/results/seeds_SCENARIO.json: per coordinate the between-seed spread against the
predicted change, the issue's check (on the modification space's coordinates
and the hip, knee and ankle angles: spread at most 25 % of the change, or at most 1.5 deg), the
compensations every seed shows, and the time to the first feasible candidate against the whole
search.

Run: .venv/bin/python benchmarks/seeds.py [--scenario NAME] [--seeds 5] [--run-dir runs/seeds-bench]
[--set KEY=VALUE ...] [--tag TAG] (resumable: run it again on the same --run-dir after a kill).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gaitpredict.cli import main as cli
from gaitpredict.predict.seeds import consensus, recipe_edits
from gaitpredict.rundir import write_json
from gaitpredict.scenarios import files
from machine import machine, walk_15_cycles_s

RESULTS = Path(__file__).parent / "results"
CHECKED = ("hip_flexion_r", "hip_flexion_l", "knee_angle_r", "knee_angle_l", "ankle_angle_r", "ankle_angle_l")


def spread_check(c: dict, names: list[str]) -> dict:
    rows = {r["coordinate"]: r for r in c["coordinates"]}
    table = {n: {"spread": round(rows[n]["spread"], 2), "change": round(rows[n]["change"], 2), "unit": rows[n]["unit"],
                 "small": rows[n]["small"]} for n in names}
    return {"coordinates": table, "all_small": all(v["small"] for v in table.values()),
            "mean_spread_deg": round(sum(v["spread"] for v in table.values() if v["unit"] == "deg")
                                     / max(sum(1 for v in table.values() if v["unit"] == "deg"), 1), 2),
            "agreed": [a["text"] for a in c["agreed"][:10]],
            "seeds": [{k: s[k] for k in ("seed", "constraints_met", "cycles_completed", "generations", "search_wall_s",
                                         "preserve_deg", "stop")} for s in c["seeds"]],
            "prediction_seed": c["prediction_seed"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="knee_brace")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--run-dir", default="runs/seeds-bench")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="more settings of every seed's search, after the recipe's (e.g. search.patience=20)")
    p.add_argument("--tag", default="", help="results file seeds_SCENARIO_TAG.json (default: seeds_SCENARIO.json)")
    args = p.parse_args()
    run = Path(args.run_dir)
    probe_before = walk_15_cycles_s()
    t0 = time.perf_counter()
    if (run / "seeds.json").is_file():
        code = cli(["predict", "--resume", str(run), "--no-robustness", "--no-report"])
    else:
        code = cli(["predict", "--scenario", args.scenario, "--seeds", str(args.seeds), "--run-dir", str(run),
                    *(x for kv in args.set for x in ("--set", kv)),
                    "--no-robustness", "--no-report"])
    if code:
        raise SystemExit(code)
    wall = time.perf_counter() - t0
    probe_after = walk_15_cycles_s()
    settings = [*recipe_edits(files.source_of(args.scenario)[1], args.set), *args.set]
    after, before = consensus(run), consensus(run, choice="first_feasible")
    scenario = files.load(args.scenario)[0]
    names = [c.name for c in scenario.search.coordinates] + [n for n in CHECKED if n not in
                                                               {c.name for c in scenario.search.coordinates}]
    result = {
        "what": f"scenario {scenario.name}, {args.seeds} seeds, 15 cycles; 'after': each seed's prediction "
                f"with {' '.join(settings)}; 'before': each seed's first feasible candidate "
                "(the search without a criterion stops there); spread = RMS of the seeds' mean scored cycles around "
                "their mean, change = RMS of that mean against the reference cycle (deg; cm for pelvis_ty)",
        "machine": machine(walk_15_cycles_s={"before": probe_before, "after": probe_after}),
        "command": " ".join([f"python benchmarks/seeds.py --scenario {args.scenario} --seeds {args.seeds}",
                             *(f"--set {kv}" for kv in args.set), *([f"--tag {args.tag}"] if args.tag else [])]),
        "settings": settings,
        "wall_s_this_invocation": round(wall, 1),
        "search_wall_s_total": round(sum(s["search_wall_s"] for s in after["seeds"]), 1),
        "search_wall_s_to_first_feasible_total": round(sum(s["search_wall_s"] or 0.0 for s in before["seeds"]), 1),
        "target": "on every checked coordinate spread <= 25 % of the change or <= 1.5 deg; 5 seeds <= 30 min on 2 cores",
        "before": spread_check(before, names),
        "after": spread_check(after, names),
    }
    out = RESULTS / f"seeds_{args.scenario}{'_' + args.tag if args.tag else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    print(json.dumps({k: result[k] for k in ("search_wall_s_total", "search_wall_s_to_first_feasible_total")}))
    for k in ("before", "after"):
        rows = result[k]["coordinates"].items()
        print(k, "all small:", result[k]["all_small"], {n: (v["spread"], v["change"]) for n, v in rows})


if __name__ == "__main__":
    main()
