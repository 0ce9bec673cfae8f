"""What each realism term of the reward does: leave-one-out fine-tunes of the shipped policy.

Every arm continues the shipped policy with its last stage's recipe (docs/policy.md, `general-ramp`)
for the same number of samples, on C0 cycles 1-8, seed 1; one arm keeps every term (the control),
each other arm sets one term's weight to 0, one sets all five to 0 (imitation and torque terms
only), and the last is the control with seed 2 (how far two runs differ by chance alone). Each
arm's policy is then walk-tested like the shipped one (``gaitpredict evaluate-policy POLICY
--json``: 15 gait cycles from phase 0 on all 11 C0 cycles, realism over cycles 3-15, worst cycle
of each walk).

Writes benchmarks/results/reward_ablation.json: per arm its settings, training wall time, and over the 11
walks the cycles walked, the walks within every realism limit (``human_like``) and the worst value
of each realism measure, and per limit of ``sim.realism.LIMITS`` the walks within it. Resumable:
run it again on the same --run-dir after a kill (a finished arm is kept, an unfinished one resumed
from its checkpoint).

Run: .venv/bin/python benchmarks/reward_ablation.py [--samples 600000] [--run-dir runs/reward-ablation]
[--arms control,no_contact,...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.rundir import write_json
from gaitpredict.sim.realism import LIMITS
from machine import machine

RESULTS = Path(__file__).parent / "results" / "reward_ablation.json"
#: The shipped policy's last stage (docs/policy.md), continued from the shipped weights.
RECIPE = ("env.reward.w_grf_shape=0.15", "env.variation_share=0.7", "env.offset_deg=10.0", "env.offset_m=0.05",
          "env.stop_count=1,2", "env.stop_cut=0.1,0.9", "env.stop_held=0.5", "learning_rate=0.0001",
          "log_std_init=-1.95", "log_std_final=-2.0", "checkpoint_every_s=60", "init_from=shipped")
TERMS = {"contact": "w_contact", "grf": "w_grf", "flight": "w_flight", "bounce": "w_bounce", "grf_shape": "w_grf_shape"}
ARMS = {"control": (), **{f"no_{t}": (f"env.reward.{w}=0",) for t, w in TERMS.items()},
        "no_realism_terms": tuple(f"env.reward.{w}=0" for w in TERMS.values()),
        "control_seed2": ("seed=2",)}


def gaitpredict_cli(*args: str, out=None) -> None:
    subprocess.run([sys.executable, "-m", "gaitpredict.cli", *args], check=True, stdout=out)


def walk_summary(walk: dict) -> dict:
    """The worst of each realism measure over the walks (their worst cycles)."""
    rows = walk["rows"]
    worst = [r["realism"].get("worst", {}) for r in rows]

    def over(key, f):
        vals = [w[key] for w in worst if w.get(key) is not None]
        return round(f(vals), 3) if vals else None

    ds = [w["double_support_pct"] for w in worst if w.get("double_support_pct")]
    checks = [r["realism"].get("checks", {}) for r in rows]
    return {"cycles_walked": [r["cycles_walked"] for r in rows], "walk_15": sum(r["success"] for r in rows),
            "human_like": walk["human_like"], "walks": len(rows),  # walks of 15 cycles within every limit
            "walks_within_limit": {k: sum(bool(c.get(k)) for c in checks) for k in LIMITS},
            "flight_pct_max": over("flight_pct", max),
            "double_support_pct_range": [round(min(d[0] for d in ds), 1), round(max(d[1] for d in ds), 1)] if ds else None,
            "grf_peak_bw_max": over("grf_peak_bw", max), "grf_p95_bw_max": over("grf_p95_bw", max),
            "grf_corr_r_min": over("grf_corr_r", min), "onsets_r_max": over("onsets_r", max),
            "onsets_l_max": over("onsets_l", max), "joint_rms_mean_deg_max": over("joint_rms_mean_deg", max),
            "joint_rms_max_deg_max": over("joint_rms_max_deg", max),
            "tracking_rms_deg_mean": round(sum(r["tracking_rms_deg"] for r in rows) / len(rows), 3)}


def run_arm(name: str, run: Path, samples: int) -> dict:
    arm = run / name
    walk_file = arm / "walk_test.json"
    if not walk_file.is_file():
        sets = [x for s in (*RECIPE, *ARMS[name]) for x in ("--set", s)]
        if (arm / "checkpoint.pt").is_file():
            gaitpredict_cli("train", "--resume", str(arm))
        else:
            gaitpredict_cli("train", "--clips", "1-8", "--seed", "1", "--steps", str(samples), "--run-dir", str(arm), *sets)
        tmp = walk_file.with_suffix(".tmp")
        with open(tmp, "w") as f:
            gaitpredict_cli("evaluate-policy", str(arm / "policy.npz"), "--json", out=f)
        tmp.replace(walk_file)
    meta = NumpyPolicy.load(arm / "policy.npz").meta
    return {"settings": list(ARMS[name]), "samples": meta.get("samples"), "train_wall_s": meta.get("wall_s"),
            **walk_summary(json.loads(walk_file.read_text()))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=600_000)
    p.add_argument("--run-dir", default="runs/reward-ablation")
    p.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of {', '.join(ARMS)}")
    args = p.parse_args()
    names = [a for a in args.arms.split(",") if a]
    unknown = [a for a in names if a not in ARMS]
    if unknown:
        sys.exit(f"--arms: unknown arm(s) {', '.join(unknown)}; expected some of {', '.join(ARMS)}")
    run = Path(args.run_dir)
    arms = {}
    for name in names:
        print(f"arm {name}", flush=True)
        arms[name] = run_arm(name, run, args.samples)
        print(json.dumps(arms[name]), flush=True)
    out = {"what": __doc__.split("\n\n")[1].replace("\n", " "), "machine": machine(),
           "command": "python benchmarks/reward_ablation.py " + " ".join(sys.argv[1:]),
           "recipe": list(RECIPE), "samples_per_arm": args.samples, "arms": arms}
    write_json(RESULTS, out)
    print(f"results: {RESULTS}")


if __name__ == "__main__":
    main()
