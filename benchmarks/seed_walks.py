"""The seeds' spread with each seed's mean cycle over one walk or several, on finished multi-seed runs.

Re-reads runs of ``benchmarks/seeds.py`` (``predict --seeds``): for each number of walks, each
seed's prediction (and its first feasible candidate) walks from that many start phases spread
evenly over +-robust_jitter, the middle one the search's own (``predict.seeds.consensus``), and the
issue's check is taken on the mean cycles (benchmarks/seeds.py: on the modification space's
coordinates and the hip, knee and ankle angles, spread at most 25 % of the change or at most
1.5 deg). The searches are not run again.

Writes benchmarks/results/seed_walks.json. Run:
.venv/bin/python benchmarks/seed_walks.py RUN [RUN ...] [--walks 1,9,17] [--out FILE]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from gaitpredict.parallel.executors import PoolExecutor
from gaitpredict.predict.run import load_config
from gaitpredict.predict.seeds import consensus, read_listing
from gaitpredict.rundir import write_json
from gaitpredict.scenarios import files
from machine import machine, walk_15_cycles_s
from seeds import CHECKED, spread_check

OUT = Path(__file__).parent / "results" / "seed_walks.json"


def settings_of(run: Path) -> dict:
    """What the first seed's search ran with that the several-seeds runs vary."""
    listing = read_listing(run)
    cfg = load_config(run / listing["dirs"][0])
    return {"seeds": listing["seeds"], "secondary": {t.name: t.weight for t in cfg.scenario.objective.secondary},
            "patience": cfg.patience, "sigma0": cfg.sigma0, "max_minutes": cfg.max_minutes,
            "points": [c.points for c in cfg.scenario.space.coordinates]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--walks", default="1,9", help="comma-separated walk counts")
    p.add_argument("--out", default=str(OUT))
    args = p.parse_args()
    counts = [int(w) for w in args.walks.split(",")]
    probe = walk_15_cycles_s()
    ex = PoolExecutor()
    rows = []
    try:
        for run in map(Path, args.runs):
            row = {"run": run.name, **settings_of(run), "walks": {}}
            for walks in counts:
                t0 = time.perf_counter()
                after = consensus(run, walks=walks, executor=ex)
                before = consensus(run, choice="first_feasible", walks=walks, executor=ex)
                scenario = files.load(after["scenario"])[0]
                names = [c.name for c in scenario.search.coordinates]
                names += [n for n in CHECKED if n not in names]
                a, b = spread_check(after, names), spread_check(before, names)
                row["walks"][str(walks)] = {
                    "after_within": sum(v["small"] for v in a["coordinates"].values()),
                    "before_within": sum(v["small"] for v in b["coordinates"].values()), "checked": len(names),
                    "walks_walked": [s["walks_walked"] for s in after["seeds"]],
                    "wall_s": round(time.perf_counter() - t0, 1), "after": a["coordinates"], "before": b["coordinates"]}
                print(run.name, walks, row["walks"][str(walks)]["after_within"], "of", len(names),
                      {n: v["spread"] for n, v in a["coordinates"].items() if not v["small"]}, flush=True)
            rows.append(row)
    finally:
        ex.close()
    out = {"what": __doc__.split("\n\n")[1].replace("\n", " "), "machine": machine(walk_15_cycles_s=probe),
           "command": "python benchmarks/seed_walks.py " + " ".join(args.runs) + f" --walks {args.walks}"
                      + ("" if Path(args.out) == OUT else f" --out {args.out}"), "runs": rows}
    write_json(args.out, out)
    print(f"results: {args.out}")


if __name__ == "__main__":
    main()
