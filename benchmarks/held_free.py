"""Can the controller keep a joint within a band by its reference alone? A fine-tune that teaches it.

The paper's stiff knee has no device: the search must find curves with which the controller keeps
the right knee at most 20 deg flexed by itself. The shipped policy learned held stops (a random
joint's reference clipped into a stop that acts on the body) but never a clipped reference with no
stop, and in swing it flexes the knee well past a straight reference (docs/prediction.md). This
benchmark continues the shipped policy with its last stage's recipe (``benchmarks/reward_ablation.py``
``RECIPE``) plus ``env.held_free``: that share of the held stops leaves the body, so the episode's
reference alone keeps the (random) joint within the (random) band. Still nothing of any prediction
scenario: random joints, either side, either end of the range, cut 10-90 %.

After every chunk of samples the policy is measured two ways:
- the walk test of the shipped policy (``gaitpredict evaluate-policy POLICY --json``: 15 cycles on
  each of the 11 C0 cycles; walks within every realism limit);
- the straight-knee probe: each C0 cycle with the right knee's control values clipped at 20 deg of
  flexion, walked 15 cycles with no stop; the cycles walked and the right knee's peak flexion
  (mean over the last 10 cycles), how far the knee bends past a reference that asks for 20.
The shipped policy is measured first, as chunk 0, and on the probe with the knee clipped at 30, 40,
50 and 60 deg too (``shipped_clip_sweep``): how far past a straightened reference it bends the knee.

Writes benchmarks/results/held_free.json. Resumable: run again on the same --run-dir after a kill.

Run: .venv/bin/python benchmarks/held_free.py [--chunk 400000] [--chunks 4] [--held-free 0.5]
[--run-dir runs/held-free]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from gaitpredict.curves.curveset import default_library
from gaitpredict.curves.modification import clip_offsets
from gaitpredict.policy.mlp import SHIPPED, NumpyPolicy
from gaitpredict.rundir import write_json
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator
from machine import machine
from reward_ablation import RECIPE, gaitpredict_cli, walk_summary

RESULTS = Path(__file__).parent / "results" / "held_free.json"
KNEE_LIMIT_DEG = 20.0
SWEEP_DEG = (30.0, 40.0, 50.0, 60.0)


def straight_knee_probe(policy_path: Path, limit_deg: float = KNEE_LIMIT_DEG) -> dict:
    """Each C0 cycle with the right knee's reference clipped at ``limit_deg`` of flexion, no stop:
    cycles walked and the knee's peak flexion over the last 10 (deg; None when fewer were walked)."""
    policy, sim = NumpyPolicy.load(policy_path), Simulator(SimConfig())
    walked, peaks = [], []
    for ref in default_library():
        j = ref.coordinate_names.index("knee_angle_r")
        values = ref.values.copy()
        values[j] += np.radians(clip_offsets(ref, "knee_angle_r", -limit_deg, np.inf))
        r = sim.run(ref.derived(name=ref.name, positions=ref.positions, values=values, changed=[j]), cycles=15,
                    policy=policy)
        walked.append(r.cycles_completed)
        pk = r.peak_knee_flexion_deg("r")
        peaks.append(round(float(pk[-10:].mean()), 2) if r.cycles_completed >= 10 else None)
    done = [p for p in peaks if p is not None]
    return {"cycles_walked": walked, "walk_15": sum(w >= 15 for w in walked), "knee_peak_deg": peaks,
            "knee_peak_deg_median": round(float(np.median(done)), 2) if done else None}


def measure(policy_path: Path, where: Path) -> dict:
    walk_file = where / "walk_test.json"
    if not walk_file.is_file():
        tmp = walk_file.with_suffix(".tmp")
        with open(tmp, "w") as f:
            gaitpredict_cli("evaluate-policy", str(policy_path), "--json", out=f)
        tmp.replace(walk_file)
    probe_file = where / "straight_knee.json"
    if not probe_file.is_file():
        write_json(probe_file, straight_knee_probe(policy_path))
    meta = NumpyPolicy.load(policy_path).meta
    return {"samples": meta.get("samples", 0) if policy_path != SHIPPED else 0, **walk_summary(json.loads(walk_file.read_text())),
            "straight_knee": json.loads(probe_file.read_text())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chunk", type=int, default=400_000, help="samples between measurements")
    p.add_argument("--chunks", type=int, default=4)
    p.add_argument("--held-free", type=float, default=0.5)
    p.add_argument("--run-dir", default="runs/held-free")
    args = p.parse_args()
    run = Path(args.run_dir)
    train = run / "train"
    sets = (*RECIPE, f"env.held_free={args.held_free}")
    (run / "chunk-0").mkdir(parents=True, exist_ok=True)
    chunks = [{"chunk": 0, **measure(SHIPPED, run / "chunk-0")}]
    print(json.dumps(chunks[-1]), flush=True)
    for k in range(1, args.chunks + 1):
        where = run / f"chunk-{k}"
        policy = where / "policy.npz"
        if not policy.is_file():
            steps = str(k * args.chunk)
            if (train / "checkpoint.pt").is_file():
                gaitpredict_cli("train", "--resume", str(train), "--steps", steps)
            else:
                gaitpredict_cli("train", "--clips", "1-8", "--seed", "1", "--steps", steps, "--run-dir", str(train),
                             *[x for s in sets for x in ("--set", s)])
            where.mkdir(exist_ok=True)
            tmp = where / "policy.tmp.npz"
            shutil.copyfile(train / "policy.npz", tmp)
            tmp.replace(policy)
        chunks.append({"chunk": k, **measure(policy, where)})
        print(json.dumps(chunks[-1]), flush=True)
    sweep_file = run / "chunk-0" / "clip_sweep.json"
    if not sweep_file.is_file():
        write_json(sweep_file, {str(d): straight_knee_probe(SHIPPED, d) for d in SWEEP_DEG})
    out = {"what": __doc__.split("\n\n")[1].replace("\n", " "), "machine": machine(),
           "command": "python benchmarks/held_free.py " + " ".join(sys.argv[1:]),
           "recipe": list(sets), "chunk_samples": args.chunk, "chunks": chunks,
           "shipped_clip_sweep": json.loads(sweep_file.read_text())}
    write_json(RESULTS, out)
    print(f"results: {RESULTS}")


if __name__ == "__main__":
    main()
