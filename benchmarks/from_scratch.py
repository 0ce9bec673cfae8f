"""Training the policy from scratch with the whole recipe: how long until it walks, and how human-like.

Two parts, so the training runs undisturbed and the walk tests come after:

    python benchmarks/from_scratch.py watch RUN SNAPSHOTS
        keeps a copy of every checkpoint's policy.npz of the training run RUN (``gaitpredict train
        --run-dir RUN``, started beside it) as SNAPSHOTS/policy_<samples>.npz, and of its
        metrics.csv and run.json (RUN's path in SNAPSHOTS/source.txt); stops when RUN's process
        is gone and its last checkpoint is copied.

    python benchmarks/from_scratch.py evaluate SNAPSHOTS [SNAPSHOTS2 ...] --name NAME [--every K]
        the walk test of ``gaitpredict evaluate-policy`` (15 gait cycles from phase 0 on each of the
        11 C0 cycles, realism over cycles 3-15) on every K-th snapshot and the last, the stages'
        directories in the order they trained (a later stage's training time counts on from the
        earlier's end); writes benchmarks/results/from_scratch_NAME.json: the learning curve
        (walks and human-like walks per snapshot), the first snapshot that walks 8/8 training
        cycles, 11/11, and 11/11 human-like, with the training time it took, the most human-like
        snapshot, and the straight-knee probe of it and of the last; adds that summary to
        benchmarks/results/train.json under ``recipe_from_scratch``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import time
from pathlib import Path

from gaitpredict.rundir import write_json
from held_free import straight_knee_probe
from machine import machine
from reward_ablation import walk_summary

RESULTS = Path(__file__).parent / "results"
#: Where train.json keeps these summaries (``benchmarks/train.py`` keeps them when it rewrites the file).
TRAIN_KEY = "recipe_from_scratch"
#: The straight-knee probe (``benchmarks/held_free.py``) of the most human-like and the last
#: snapshot: the right knee's reference clipped at these flexions, no stop.
PROBE_CLIPS_DEG = (20.0, 30.0, 40.0)


def _training_running(run: Path) -> bool:
    """Whether a ``gaitpredict train`` process writes to ``run`` (its command line names it)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"train" in cmd and any(arg.endswith(run.name.encode()) for arg in cmd):
            return True
    return False


def watch(run: Path, snapshots: Path, poll_s: float = 5.0) -> None:
    from gaitpredict.policy.mlp import NumpyPolicy

    snapshots.mkdir(parents=True, exist_ok=True)
    (snapshots / "source.txt").write_text(f"{run}\n")
    policy, last = run / "policy.npz", None

    def copy(name: str) -> None:
        shutil.copyfile(run / name, snapshots / f"{name}.tmp")
        (snapshots / f"{name}.tmp").replace(snapshots / name)

    while True:
        running = _training_running(run)
        if policy.exists() and policy.stat().st_mtime_ns != last:
            last = policy.stat().st_mtime_ns
            time.sleep(1.0)  # let the checkpoint's files land
            copy("policy.npz")
            samples = NumpyPolicy.load(snapshots / "policy.npz").meta["samples"]
            (snapshots / "policy.npz").replace(snapshots / f"policy_{samples}.npz")
            copy("run.json")
            copy("metrics.csv")
            print(f"{samples} samples", flush=True)
        if not running:
            copy("metrics.csv")  # every row, the last checkpoint's included
            return
        time.sleep(poll_s)


def _snapshots(dirs: list[Path]) -> list[dict]:
    """Every snapshot of the stages in training order, with the training time counted across
    stages: a stage's own from its metrics.csv, to the checkpoint the next stage started from."""
    out, offset_s, offset_samples = [], 0.0, 0
    for stage, d in enumerate(dirs):
        wall = {int(r["steps"]): float(r["wall_s"]) for r in csv.DictReader((d / "metrics.csv").open())}
        steps = sorted(int(f.stem.split("_")[1]) for f in d.glob("policy_*.npz"))
        if not steps:
            sys.exit(f"{d}: no snapshots")
        if steps[-1] not in wall:
            sys.exit(f"{d / 'metrics.csv'}: no row for the snapshot of {steps[-1]} samples (copy the run's final metrics.csv)")
        for n in steps:
            out.append({"stage": d.name, "stage_index": stage, "file": d / f"policy_{n}.npz",
                        "stage_samples": n, "samples": offset_samples + n,
                        "training_min": round((offset_s + wall[n]) / 60, 2)})
        offset_s += wall[steps[-1]]
        offset_samples += steps[-1]
    return out


def _command(snapshots: Path) -> str:
    """The ``gaitpredict train`` command of the run a snapshot directory was kept from."""
    from gaitpredict.policy.ship import train_command

    info = json.loads((snapshots / "run.json").read_text())
    last = max(int(f.stem.split("_")[1]) for f in snapshots.glob("policy_*.npz"))
    return train_command(Path((snapshots / "source.txt").read_text().strip()), info["config"], last)


def evaluate(dirs: list[Path], name: str, every: int) -> dict:
    from gaitpredict.policy.evaluation import evaluate_policy
    from gaitpredict.predict.evaluate import load_policy

    for d in dirs:  # before the walk tests, not after
        missing = [n for n in ("metrics.csv", "run.json", "source.txt") if not (d / n).is_file()]
        if missing:
            sys.exit(f"{d}: no {', '.join(missing)} (kept by the watch part beside the snapshots)")
    snaps = _snapshots(dirs)
    chosen = [s for k, s in enumerate(snaps) if k % every == every - 1 or k == len(snaps) - 1]
    curve = []
    for s in chosen:
        table = evaluate_policy(load_policy(str(s["file"])), cycles=15)
        point = {k: v for k, v in s.items() if k != "file"} | {
            "train_walks": table["train_success"], "heldout_walks": table["heldout_success"]} | walk_summary(table)
        curve.append(point)
        print(f"{s['stage']} {s['stage_samples']:>9} ({s['training_min']:.1f} min): walks {point['train_walks']}/8 "
              f"+ {point['heldout_walks']}/3 held out, human-like {point['human_like']}/11", flush=True)

    def first(test):
        hit = next((p for p in curve if test(p)), None)
        return None if hit is None else {"samples": hit["samples"], "training_min": hit["training_min"], "stage": hit["stage"]}

    best = max(curve, key=lambda p: p["human_like"])  # the first of the most human-like
    probes = {}
    for label, point in (("most_human_like", best), ("last", curve[-1])):
        file = next(s["file"] for s in snaps if s["samples"] == point["samples"])
        probes[label] = {"samples": point["samples"],
                         **{f"clip_{lim:.0f}_deg": straight_knee_probe(file, lim) for lim in PROBE_CLIPS_DEG}}
    summary = {"name": name, "stages": [d.name for d in dirs], "commands": [_command(d) for d in dirs],
               "training_min_total": curve[-1]["training_min"],
               "samples_total": snaps[-1]["samples"],
               "first_walks_8_of_8_training": first(lambda p: p["train_walks"] == 8),
               "first_walks_11_of_11": first(lambda p: p["train_walks"] + p["heldout_walks"] == 11),
               "first_human_like_11_of_11": first(lambda p: p["human_like"] == 11),
               "most_human_like": best, "last": curve[-1],
               "straight_knee_probe": probes}
    result = {"what": __doc__.split("\n\n")[0], "command": " ".join(sys.argv), "machine": machine(),
              "summary": summary, "curve": curve}
    write_json(RESULTS / f"from_scratch_{name}.json", result)
    train = RESULTS / "train.json"
    data = json.loads(train.read_text())
    data.setdefault(TRAIN_KEY, {})[name] = summary
    write_json(train, data)
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    w = sub.add_parser("watch")
    w.add_argument("run", type=Path)
    w.add_argument("snapshots", type=Path)
    e = sub.add_parser("evaluate")
    e.add_argument("snapshots", type=Path, nargs="+")
    e.add_argument("--name", required=True)
    e.add_argument("--every", type=int, default=1)
    args = p.parse_args()
    if args.what == "watch":
        watch(args.run, args.snapshots)
    else:
        evaluate(args.snapshots, args.name, max(1, args.every))


if __name__ == "__main__":
    main()
