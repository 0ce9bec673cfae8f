"""Package a training run's policy as the shipped policy.

    python -m gaitpredict.policy.ship RUN

copies ``RUN/policy.npz`` into ``gaitpredict/policy/shipped/`` with its training curve (PNG),
``training.json`` (config, seed, samples, wall time, git hash, the command that regenerates it)
and the walk test of ``evaluate-policy``.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from gaitpredict.policy.evaluation import evaluate_policy
from gaitpredict.policy.mlp import SHIPPED, NumpyPolicy
from gaitpredict.report.plots import plot_training


def ship(run_dir: Path) -> Path:
    run_dir = Path(run_dir)
    policy = NumpyPolicy.load(run_dir / "policy.npz")
    info = json.loads((run_dir / "run.json").read_text())
    out = SHIPPED.parent
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "policy.npz", SHIPPED)
    plot_training(run_dir / "metrics.csv", out / "training_curve.png")
    cfg = info["config"]
    meta = {
        "samples": policy.meta["samples"], "wall_s": policy.meta["wall_s"], "seed": cfg["seed"],
        "trained_on": cfg["clips"], "git": info["git"], "versions": info["versions"], "config": cfg,
        "command": (f"gaitpredict train --clips {cfg['clips']} --seed {cfg['seed']} --steps {cfg['total_steps']}"
                    + ("" if policy.meta["samples"] >= cfg["total_steps"] else
                       f"  (this policy: the checkpoint after {policy.meta['samples']} samples)")),
        "attribution": "trained by gaitpredict on reference curves derived from Falisse et al. (2019), MIT",
        "walk_test": evaluate_policy(policy),
    }
    (out / "training.json").write_text(json.dumps(meta, indent=1))
    return SHIPPED


if __name__ == "__main__":
    print(ship(Path(sys.argv[1])))
