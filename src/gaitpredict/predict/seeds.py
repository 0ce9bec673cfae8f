"""Several searches, one answer: the consensus of predictions with different seeds.

``predict --seeds N`` runs N independent searches of one scenario (seeds s, s+1, ...), each in its
own run directory ``seed-K/`` under the run's; this module reads them back and says what they
agree on: per coordinate the mean predicted cycle across the seeds, its spread (RMS of the seeds'
mean cycles around that mean) against the predicted change (RMS of that mean against the
reference cycle), the compensations every seed shows with the same sign, and which seed is the
prediction (the best fitness: the secondary criterion when the scenario has one; ties, and runs
without one, by ``preserve``, measured here on every seed).

A seed's mean cycle is that of its search's own walk, or with ``walks`` N that of N walks from
start phases spread evenly over +-``robust_jitter`` (the search's own, phase offset 0, among them
when N is odd): the check that the seeds' spread is between their gaits and not the noise of one
chaotic walk (docs/prediction.md, benchmarks/seed_walks.py).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.errors import GaitError
from gaitpredict.parallel.executors import SerialExecutor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict.compensation import compensations, cycle_coordinates, reference_cycle
from gaitpredict.predict.run import load_config
from gaitpredict.rundir import read_json, write_json
from gaitpredict.sim.rollout import Rollout

#: Where a multi-seed run lists its seeds and their directories.
SEEDS_FILE = "seeds.json"
#: Where the consensus of a multi-seed run's seeds (their predictions) is written.
CONSENSUS_FILE = "consensus.json"
#: What a seed's ``prediction.json`` must hold for the consensus.
PREDICTION_KEYS = ("objective", "fitness", "constraints_met", "generations", "search_wall_s")
#: A seed's spread counts as small at most this share of the predicted change, or this many deg.
SPREAD_SHARE, SPREAD_DEG = 0.25, 1.5
#: Smallest change every seed must show for an agreed compensation (deg; cm for translations).
AGREED_MIN = 1.0
#: The several-seeds recipe (docs/prediction.md), which ``predict --seeds N`` sets wherever the
#: scenario file and ``--set`` leave it open: rank the feasible gaits by how well they keep the
#: person's pattern, each coordinate in units of the person's own stride-to-stride variation
#: (``preserve_sd``), and how little they move the curves (``change``); let a walk turn up to 2 deg
#: a cycle (the controller keeps no direction, and at 1 deg the seeds end at different places on
#: the edge of the few candidates that walk straight); start with a smaller step (0.06 of each
#: bound's range, against the single prediction's 0.15), so that what the walk barely feels is not
#: scattered at the start; stop on 1 % in 80 generations or at 5 minutes, so 5 seeds fit 30
#: minutes on 2 cores.
RECIPE = {"objective.secondary.preserve_sd": "1", "objective.secondary.change": "0.1",
          "objective.heading.tolerance_deg_per_cycle": "2", "search.sigma0": "0.06", "search.patience": "80",
          "search.max_minutes": "5"}
_SECONDARY = "objective.secondary."


def recipe_edits(scenario_text: str, edits: list[str]) -> list[str]:
    """The recipe's ``--set`` items that a scenario file (its TOML text) and the user's ``edits``
    leave open: its secondary terms only where neither names any term (a scenario's own criterion
    stays whole), each search setting unless either sets it."""
    try:
        data = tomllib.loads(scenario_text)
    except tomllib.TOMLDecodeError:
        return []  # the scenario's own loading says what is wrong with it

    def in_file(key: str) -> bool:
        node = data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return True

    given = {e.split("=", 1)[0].strip() for e in edits}
    own_secondary = in_file(_SECONDARY.rstrip(".")) or any(k.startswith(_SECONDARY) for k in given)
    return [f"{k}={v}" for k, v in RECIPE.items()
            if not (own_secondary if k.startswith(_SECONDARY) else k in given or in_file(k))]


def seed_dirs(run_dir: Path, seeds: list[int]) -> list[Path]:
    return [Path(run_dir) / f"seed-{s}" for s in seeds]


def read_listing(run_dir: Path) -> dict:
    """A multi-seed run's ``seeds.json``: its seeds (integers at least 0) and their directories
    (``seed-K``, inside the run); anything else is a one-line error naming the file."""
    path = Path(run_dir) / SEEDS_FILE
    listing = read_json(path)
    seeds = listing.get("seeds") if isinstance(listing, dict) else None
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise GaitError(f"{path}: expected {{\"seeds\": [integers >= 0], \"dirs\": [\"seed-K\", ...]}} "
                        "(written by predict --seeds)")
    if listing.get("dirs") != [d.name for d in seed_dirs(run_dir, seeds)]:
        raise GaitError(f"{path}: 'dirs' expected {[d.name for d in seed_dirs(run_dir, seeds)]} for its seeds, "
                        f"found {str(listing.get('dirs'))[:80]}")
    return listing


def _prediction(path: Path) -> dict:
    pred = E.load_json(path)
    missing = [k for k in PREDICTION_KEYS if k not in pred] if isinstance(pred, dict) else list(PREDICTION_KEYS)
    if missing:
        raise GaitError(f"{path}: not a finished search's prediction (missing {', '.join(missing)})")
    return pred


def mean_scored_cycle(rollout: Rollout, scored: int) -> np.ndarray | None:
    """The mean of the last ``scored`` completed cycles (101 x 29, walking frame; None without any)."""
    n = len(rollout.cycle_bounds())
    if not n:
        return None
    return np.mean([cycle_coordinates(rollout, i) for i in range(max(n - scored, 0), n)], axis=0)


def scored_cycle_task(ctx: E.Context, task: tuple) -> list | None:
    """Worker entry point: ``(vector, phase_offset)`` -> the mean scored cycle of that walk (101 x 29,
    as a list), None unless it walks every cycle."""
    vector, offset = task
    try:
        r = ctx.simulate(np.asarray(vector, dtype=float), offset)
    except (ValueError, FloatingPointError):  # a diverged walk
        return None
    mean = mean_scored_cycle(r, ctx.cfg.objective.scored_cycles) if r.cycles_completed == ctx.cfg.objective.cycles else None
    return None if mean is None else mean.tolist()


def _scale(name: str) -> tuple[float, str]:
    return (100.0, "cm") if name in C.TRANSLATIONS else (180.0 / np.pi, "deg")


def consensus(run_dir: Path, *, choice: str = "best", walks: int = 1, executor=None) -> dict:
    """The consensus of a multi-seed run (module docstring), of each seed's best candidate, or with
    ``choice="first_feasible"`` of its first feasible one (what the search without a secondary
    criterion predicts; re-simulated here), each seed's mean cycle over ``walks`` walks (simulated
    on ``executor``, serially without one); written to ``consensus.json`` (or
    ``consensus_first_feasible.json``)."""
    run_dir = Path(run_dir)
    listing = read_listing(run_dir)
    seeds, dirs = listing["seeds"], [run_dir / d for d in listing["dirs"]]
    cfg, ctx = None, None
    executor = executor or SerialExecutor()
    per_seed, cycles = [], []
    for seed, d in zip(seeds, dirs):
        cfg = load_config(d)
        pred = _prediction(d / "prediction.json")
        if choice == "best":
            rollout, vector = Rollout.load(d / "best_rollout.npz"), pred["vector"]
        else:
            if pred.get("first_feasible") is None:
                raise GaitError(f"{d / 'prediction.json'}: no feasible candidate was found")
            vector = pred["first_feasible"]["vector"]
            ctx = ctx or E.Context(cfg.scenario)
            rollout = ctx.simulate(np.array(vector))
        scen = cfg.scenario
        ref = reference_cycle(E.load_reference(scen.reference, scen.sim.model.subject))
        mean = mean_scored_cycle(rollout, scen.objective.scored_cycles)
        walks_walked = int(rollout.cycles_completed == scen.objective.cycles)
        if walks > 1:
            tasks = [(vector, float(o)) for o in np.linspace(-cfg.robust_jitter, cfg.robust_jitter, walks)]
            means = [np.array(m) for m in executor.map(scored_cycle_task, tasks, setup=E.ContextSetup(scen))
                     if m is not None]
            walks_walked = len(means)
            mean = np.mean(means, axis=0) if means else mean
        preserve = O.preserve(rollout, reference=ref, exclude=scen.objective.constrained, last=scen.objective.scored_cycles)
        row = {"seed": seed, "dir": d.name, "objective": pred["objective"], "fitness": pred["fitness"],
               "secondary": pred.get("secondary"), "preserve_deg": preserve, "constraints_met": pred["constraints_met"],
               "cycles_completed": rollout.cycles_completed, "generations": pred["generations"],
               "search_wall_s": pred["search_wall_s"], "stop": pred.get("stop", ""),
               "walks_walked": walks_walked}
        if choice == "best" and (d / "robustness.json").is_file():
            row["robustness"] = _robustness(d / "robustness.json")
        if choice != "best":  # feasible, found at that generation after that search time
            g = pred["first_feasible"]["generation"]
            row.update(objective=0.0, fitness=0.0, secondary=None, constraints_met=True, generations=g,
                       search_wall_s=_wall_at(d / "generations.csv", g), stop="first feasible candidate")
        per_seed.append(row)
        cycles.append(mean)
    target = cfg.scenario.objective.cycles
    walked = [i for i, c in enumerate(cycles) if c is not None and per_seed[i]["cycles_completed"] == target]
    best = min(range(len(per_seed)), key=lambda i: (i not in walked, per_seed[i]["fitness"], per_seed[i]["preserve_deg"]))
    out = {"scenario": cfg.scenario.name, "choice": choice, "walks": walks, "seeds": per_seed,
           "prediction_seed": per_seed[best]["seed"],
           "prediction_dir": per_seed[best]["dir"], "walked": len(walked),
           "feasible": sum(1 for s in per_seed if s["objective"] == 0.0), "coordinates": [], "agreed": []}
    if walked:
        stack = np.stack([cycles[i] for i in walked])
        mean = stack.mean(axis=0)
        ref = reference_cycle(E.load_reference(cfg.scenario.reference, cfg.scenario.sim.model.subject))
        for j, name in enumerate(C.COORDINATES):
            if name == "pelvis_tx":
                continue
            k, unit = _scale(name)
            spread = float(np.sqrt(np.mean((stack[:, :, j] - mean[:, j]) ** 2)) * k)
            change = float(np.sqrt(np.mean((mean[:, j] - ref[:, j]) ** 2)) * k)
            out["coordinates"].append({
                "coordinate": name, "unit": unit, "spread": spread, "change": change,
                "spread_share": spread / change if change > 0 else None,
                "small": bool(spread <= SPREAD_SHARE * change or (unit == "deg" and spread <= SPREAD_DEG)),
                "mean_cycle": (mean[:, j] * k).round(4).tolist(),
                "spread_band": (stack[:, :, j].std(axis=0) * k).round(4).tolist(),
                "reference_cycle": (ref[:, j] * k).round(4).tolist()})
        out["agreed"] = agreed_compensations([compensations(stack[s], ref) for s in range(len(walked))])
    write_json(run_dir / (CONSENSUS_FILE if choice == "best" else f"consensus_{choice}.json"), out)
    return out


def _robustness(path: Path) -> dict:
    """Of a seed's ``robustness.json``: how many of its jittered start phases walked every cycle and
    held every constraint."""
    rb = read_json(path)
    keys = ("n", "walked", "constraints_held")
    if not isinstance(rb, dict) or not all(isinstance(rb.get(k), int) for k in keys):
        raise GaitError(f"{path}: not a robustness record (integers {', '.join(keys)} expected)")
    return {k: rb[k] for k in keys}


def _wall_at(log: Path, generation: int) -> float | None:
    """The search time (s) ``generations.csv`` records at the end of ``generation``."""
    import csv

    with open(log, newline="") as f:
        for row in csv.DictReader(f):
            if int(row["generation"]) == generation:
                return float(row["wall_s"])
    return None


def agreed_compensations(per_seed: list[list[dict]]) -> list[dict]:
    """The changes of range and of mean (from ``compensations``) that every seed shows with the same
    sign and at least ``AGREED_MIN`` deg (or cm): "pelvis_ty mean +4.1..+5.8 cm in all 5"."""
    out = []
    n = len(per_seed)
    for j, row in enumerate(per_seed[0]):
        name = row["coordinate"]
        k = 100.0 if row["unit"] == "m" else 1.0
        unit = "cm" if row["unit"] == "m" else "deg"
        for key, what in (("mean_change", "mean"), ("range_change", "range")):
            v = np.array([seed[j][key] for seed in per_seed]) * k
            if (v >= AGREED_MIN).all() or (v <= -AGREED_MIN).all():
                out.append({"coordinate": name, "measure": what, "unit": unit, "low": float(v.min()),
                            "high": float(v.max()),
                            "text": f"{name} {what} {v.min():+.1f}..{v.max():+.1f} {unit} in all {n}"})
    out.sort(key=lambda a: -min(abs(a["low"]), abs(a["high"])))
    return out
