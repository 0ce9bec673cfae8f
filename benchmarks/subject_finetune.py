"""Adapting the shipped policy to an added subject: ``gaitpredict train --subject NAME --init shipped``
on 2 cores, its policy walk-tested on every cycle of the subject at each checkpoint (15 gait
cycles from phase 0, ``evaluate_policy``), until every cycle walks or the budget ends.

Writes benchmarks/results/subject_finetune.json: per checkpoint the wall time since the command
started, the samples, the cycles walked per cycle and the realism measures; the time to walking
every cycle. Run (the subject added first, docs/subjects.md):

    .venv/bin/python benchmarks/subject_finetune.py --subject opensim-gait2392
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

OUT = Path(__file__).parent / "results" / "subject_finetune.json"


def walk_test(policy_path: Path, subject: str, cycles: int) -> dict:
    from gaitpredict import config as config_util
    from gaitpredict.policy.evaluation import evaluate_policy
    from gaitpredict.policy.mlp import NumpyPolicy
    from gaitpredict.sim.config import SimConfig

    policy = NumpyPolicy.load(policy_path)
    cfg = config_util.override(SimConfig(), [f"model.subject={subject}"])
    table = evaluate_policy(policy, cycles=cycles, cfg=cfg)
    rows = [{"cycle": r["cycle"], "cycles_walked": r["cycles_walked"], "success": r["success"], "failure": r["failure"],
             "tracking_rms_deg": r["tracking_rms_deg"], "realism_worst": r["realism"].get("worst", {}),
             "human_like": r["human_like"]} for r in table["rows"]]
    return {"samples": policy.meta.get("samples"), "rows": rows, "all_walk": all(r["success"] for r in rows)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--subject", default="opensim-gait2392")
    ap.add_argument("--run-dir", default=None)
    ap.add_argument("--budget-min", type=float, default=25.0)
    ap.add_argument("--cycles", type=int, default=15)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args()
    run_dir = Path(args.run_dir or f"runs/finetune-{args.subject}-{time.strftime('%Y%m%d-%H%M%S')}")
    cmd = [sys.executable, "-m", "gaitpredict.cli", "train", "--subject", args.subject, "--init", "shipped",
           "--run-dir", str(run_dir)]
    before = walk_test(Path(__file__).parents[1] / "src" / "gaitpredict" / "policy" / "shipped" / "policy.npz",
                       args.subject, args.cycles)
    print(f"shipped policy on {args.subject}: {[r['cycles_walked'] for r in before['rows']]} cycles walked", flush=True)
    t0 = time.perf_counter()
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log = open(run_dir.parent / f"{run_dir.name}.log", "w")
    # its own session: a background shell's ignored SIGINT is not inherited, and SIGTERM reaches it alone
    child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    checkpoints, seen, walked_at, loads = [], None, None, []
    try:
        while time.perf_counter() - t0 < 60 * args.budget_min and child.poll() is None:
            load = os.getloadavg()[0]
            loads.append(load)
            time.sleep(10)
            p = run_dir / "policy.npz"
            if not p.is_file() or p.stat().st_mtime == seen:
                continue
            seen = p.stat().st_mtime
            wall = time.perf_counter() - t0
            result = walk_test(p, args.subject, args.cycles)
            result["wall_s"] = round(wall, 1)
            checkpoints.append(result)
            print(f"{wall / 60:5.1f} min, {result['samples']} samples: "
                  f"{[r['cycles_walked'] for r in result['rows']]} cycles walked", flush=True)
            if result["all_walk"]:
                walked_at = result
                keep = run_dir / "walking_policy.npz"  # the checkpoint's policy.npz is overwritten by the next one
                keep.write_bytes(p.read_bytes())
                result["policy"] = str(keep)
                break
    finally:
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)
            child.wait(timeout=120)
    out = {"what": f"gaitpredict train --subject {args.subject} --init shipped (defaults of train --init), 2 worker "
                   f"processes on 2 cores; each new policy.npz walk-tested on every cycle of the subject "
                   f"({args.cycles} gait cycles from phase 0); wall time from the command's start",
           "command": " ".join(["gaitpredict"] + cmd[3:]), "subject": args.subject,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "load_average_1min_mean": round(sum(loads) / max(len(loads), 1), 2),
                       "load_average_note": "the machine's 1-minute load average while training, sampled every 10 s "
                                            "(2 cores: above 2, other work shared them)"},
           "shipped_policy": before, "checkpoints": checkpoints,
           "time_to_walk_every_cycle_s": walked_at["wall_s"] if walked_at else None,
           "samples_to_walk_every_cycle": walked_at["samples"] if walked_at else None,
           "budget_min": args.budget_min}
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"results: {args.out}")
    return 0 if walked_at else 1


if __name__ == "__main__":
    sys.exit(main())
