"""Is each seed's search distribution converged onto one gait? Its final mean, walked.

CMA-ES recommends either its best sample or the mean of its search distribution (pycma's
``xfavorite``); in a converged search the two walk the same gait, and the mean, free of the best
sample's luck, would scatter less between seeds. For every seed of the given ``predict --seeds``
runs, this walks the distribution's last mean (the final row of the seed's ``cma/*xmean.dat``,
mapped to physical units as the search maps its samples) and scores it like any candidate: the
objective and its terms, and the secondary criterion when it is feasible, beside the secondary
criterion of the seed's best candidate.

Writes benchmarks/results/seed_means.json.
Run: .venv/bin/python benchmarks/seed_means.py RUN [RUN ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gaitpredict.predict import evaluate as E
from gaitpredict.predict.run import load_config
from gaitpredict.predict.seeds import read_listing
from gaitpredict.rundir import write_json
from machine import machine

RESULTS = Path(__file__).parent / "results" / "seed_means.json"


def last_mean(seed_dir: Path) -> tuple[int, np.ndarray]:
    """The last logged generation and its distribution mean (the search's normalised space)."""
    files = sorted((seed_dir / "cma").glob("restart*_xmean.dat"))
    rows = [line.split() for line in files[-1].read_text().splitlines() if line.strip() and not line.startswith("%")]
    return int(rows[-1][0]), np.array([float(v) for v in rows[-1][5:]])


def seed_row(seed_dir: Path, ctx: E.Context) -> dict:
    """The seed's last distribution mean, walked and scored in ``ctx`` (the run's scenario)."""
    scen = load_config(seed_dir).scenario
    generation, x = last_mean(seed_dir)
    lo, hi = scen.space.bounds()
    vector = lo + np.clip(x, 0.0, 1.0) * (hi - lo)
    s = E.summarise(ctx.simulate(vector), ctx, vector)
    best = E.load_json(seed_dir / "prediction.json")
    return {"dir": seed_dir.name, "generation": generation, "mean_objective": round(s["objective"], 4),
            "mean_terms": {k: round(v, 4) for k, v in s["terms"].items()}, "mean_cycles": s["cycles"],
            "mean_secondary": None if s["secondary"] is None else round(s["secondary"], 4),
            "best_secondary": round(best["secondary"], 4), "mean_vector": vector.tolist()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    args = p.parse_args()
    out = {"what": __doc__.split("\n\n")[1].replace("\n", " "), "machine": machine(),
           "command": "python benchmarks/seed_means.py " + " ".join(args.runs), "runs": {}}
    for run in map(Path, args.runs):
        dirs = [run / d for d in read_listing(run)["dirs"]]
        ctx = E.Context(load_config(dirs[0]).scenario)  # the seeds differ only in their search seed
        rows = [seed_row(d, ctx) for d in dirs]
        out["runs"][run.name] = {"seeds": rows, "feasible_means": sum(r["mean_objective"] == 0.0 for r in rows)}
        print(run.name, out["runs"][run.name]["feasible_means"], "of", len(rows), "means feasible", flush=True)
    write_json(RESULTS, out)
    print(f"results: {RESULTS}")


if __name__ == "__main__":
    main()
