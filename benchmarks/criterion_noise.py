"""How finely the secondary criterion can tell candidates apart: ``preserve`` around a prediction.

Re-simulates a finished search's prediction, then candidates moved from it at random by a small
share of each parameter's bound range (normal draws, ``--shares``), and writes
benchmarks/results/criterion_noise.json: per share the ``preserve`` values (deg) and their spread,
against what a constant offset of 1 and 2 deg on one coordinate adds to ``preserve`` at that value
(the quadratic cost of an RMS: about d^2 / (2 n p) for n coordinates at ``preserve`` p). Where the
second is below the first, the criterion cannot see such an offset, and searches with different
seeds settle anywhere within it. Per share it also gives the spread of the moved candidates' mean
scored cycles on each coordinate the several-seeds target checks (RMS around their mean, as
``predict.seeds.consensus`` measures seeds): how far apart candidates a search cannot tell apart
walk, the floor under any spread between seeds.

Run: .venv/bin/python benchmarks/criterion_noise.py --run runs/seeds-bench/seed-1 [--draws 8]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict.run import load_config
from gaitpredict.predict.seeds import mean_scored_cycle
from gaitpredict.rundir import write_json
from seeds import CHECKED

RESULTS = Path(__file__).parent / "results"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="a finished search's run directory (e.g. a seed of benchmarks/seeds.py)")
    p.add_argument("--draws", type=int, default=8)
    p.add_argument("--shares", type=float, nargs="+", default=[0.0003, 0.001, 0.003])
    args = p.parse_args()
    run = Path(args.run)
    cfg = load_config(run)
    scenario = cfg.scenario
    vector = np.array(E.load_json(run / "prediction.json")["vector"])
    ctx = E.Context(scenario)
    low, high = (np.asarray(b) for b in scenario.space.bounds())
    rng = np.random.default_rng(0)

    checked = [c.name for c in scenario.space.coordinates] + [n for n in CHECKED if n not in
                                                            {c.name for c in scenario.space.coordinates}]

    def preserve(v: np.ndarray) -> tuple[float | None, np.ndarray | None]:
        r = ctx.simulate(v)
        if r.cycles_completed < scenario.objective.cycles:
            return None, None
        return (O.preserve(r, reference=ctx.reference_cycle, exclude=scenario.objective.constrained,
                           last=scenario.objective.scored_cycles), mean_scored_cycle(r, scenario.objective.scored_cycles))

    at = preserve(vector)[0]
    rows = []
    for share in args.shares:
        draws = [preserve(vector + share * (high - low) * rng.standard_normal(vector.size)) for _ in range(args.draws)]
        walked = [v for v, _ in draws if v is not None]
        row = {"share_of_range": share, "preserve_deg": [None if v is None else round(v, 4) for v, _ in draws],
               "walked": len(walked), "std_deg": round(float(np.std(walked)), 4) if len(walked) > 1 else None}
        cycles = np.stack([c for _, c in draws if c is not None]) if len(walked) > 1 else None
        if cycles is not None:
            row["mean_cycle_spread"] = {}
            for name in checked:
                j, k = C.COORDINATES.index(name), (100.0 if name in C.TRANSLATIONS else 180.0 / np.pi)
                x = cycles[:, :, j]
                row["mean_cycle_spread"][name] = round(float(np.sqrt(np.mean((x - x.mean(axis=0)) ** 2)) * k), 3)
        rows.append(row)
    n = sum(1 for name in C.COORDINATES if name in C.ANGLES and name not in scenario.objective.constrained)
    result = {
        "what": f"preserve (deg) of the prediction in {run} ({scenario.name}) and of candidates moved from it by "
                "share x (bound range) x N(0, 1) per parameter; the offset cost is what a constant offset on one of "
                f"the {n} preserved angles adds to preserve there (d^2 / (2 n p)); mean_cycle_spread: RMS of the walked "
                "candidates' mean scored cycles around their mean (deg; cm for pelvis_ty), as between seeds",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "command": f"python benchmarks/criterion_noise.py --run {run} --draws {args.draws}",
        "preserve_at_prediction_deg": round(at, 4) if at is not None else None,
        "moved": rows,
        "offset_cost_deg": {f"{d} deg": round(d * d / (2 * n * at), 4) for d in (1.0, 2.0)} if at else None,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_json(RESULTS / "criterion_noise.json", result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
