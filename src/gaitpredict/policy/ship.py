"""Package a training run's policy as the shipped policy.

    python -m gaitpredict.policy.ship RUN

copies ``RUN/policy.npz`` into ``gaitpredict/policy/shipped/`` with its training curve (PNG),
``training.json`` (every training stage: a run started from another run's checkpoint is a
fine-tune, and the chain back to the run from scratch is followed; config, seed, samples, wall
time, git hash, the commands that regenerate it) and the walk tests of ``evaluate-policy``
(plain and with the knee brace).

A stage may also start from a policy ``.npz`` in a directory with its ``run.json`` (a policy shipped
before, restored from the repository's history). ``scenario_specific_settings`` names every
training setting that rehearses a prediction scenario; the shipped policy must have none.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from gaitpredict import config as config_util
from gaitpredict.errors import GaitError
from gaitpredict.policy.evaluation import evaluate_policy
from gaitpredict.policy.mlp import SHIPPED, NumpyPolicy
from gaitpredict.policy.ppo import PPOConfig
from gaitpredict.report.plots import plot_training


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


#: Settings added after some stages were trained, with the value those stages ran with.
ADDED_LATER = {"env.sim.correction_ramp": False, "env.sim.model.foot_solimp_dmin": 0.9,
               "env.sim.model.foot_solimp_dmax": 0.95, "env.sim.model.foot_solref_s": 0.01,
               "env.sim.model.foot_dampratio": 1.0, "env.sim.model.foot_solimp_width_m": 0.001}


def train_command(run_dir: Path, cfg: dict, samples: int) -> str:
    """The ``gaitpredict train`` command of one stage: its non-default settings as --set (a
    setting the stage's config lacks takes its value from ``ADDED_LATER``), except fields today's
    configuration no longer has (an earlier version's, which today's ``train`` would refuse; the
    stage's whole config stays in the record beside the command)."""
    defaults = _flat(config_util.to_dict(PPOConfig()))
    flat = {**ADDED_LATER, **_flat(cfg)}
    sets = [f"--set {k}={','.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in flat.items()
            if k not in ("clips", "seed", "total_steps") and k in defaults and defaults[k] != v]
    cmd = f"gaitpredict train --clips {cfg['clips']} --seed {cfg['seed']} --steps {cfg['total_steps']} --run-dir {run_dir}"
    cmd = " ".join([cmd, *sets])
    if samples < cfg["total_steps"]:
        cmd += f"  (stopped at the checkpoint after {samples} samples)"
    return cmd


#: Training settings that rehearse a prediction scenario: episodes braced or on stiff-knee
#: references (older versions' ``env.stiff_knee_*``), or a condition (a device, an impairment) in
#: every episode (``env.sim.condition``; older versions' ``knee_brace_deg``).
def scenario_specific_settings(cfg: dict) -> list[str]:
    """The settings of one stage's config (as in run.json) that rehearse a prediction scenario."""
    flat = _flat(cfg)
    bad = [k for k, v in flat.items() if "stiff_knee_share" in k and v]
    bad += [k for k, v in flat.items() if k.endswith("knee_brace_deg") and v is not None]
    bad += [k for k, v in flat.items() if ".condition." in f".{k}" and v not in (None, [], 0, 0.0)]
    return bad


def stages(run_dir: Path) -> list[dict]:
    """The run and the runs it was started from, oldest first."""
    out = []
    while True:
        info = json.loads((run_dir / "run.json").read_text())
        policy = NumpyPolicy.load(run_dir / "policy.npz")
        cfg = info["config"]
        metrics = run_dir / "metrics.csv"
        out.append({"run": run_dir.name, "samples": policy.meta["samples"], "wall_s": policy.meta["wall_s"],
                    "git": info["git"], "config": cfg, "command": train_command(run_dir, cfg, policy.meta["samples"]),
                    "metrics": metrics if metrics.is_file() else None})
        parent = cfg.get("init_from") or ""
        if not parent:
            return out[::-1]
        if parent == "shipped" or Path(parent).name not in ("checkpoint.pt", "policy.npz"):
            raise GaitError(f"{run_dir}: started from {parent!r}; only chains of runs (checkpoint.pt or policy.npz "
                            "beside run.json) can be packaged")
        run_dir = Path(parent).parent


def ship(run_dir: Path) -> Path:
    run_dir = Path(run_dir)
    policy = NumpyPolicy.load(run_dir / "policy.npz")
    chain = stages(run_dir)
    out = SHIPPED.parent
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "policy.npz", SHIPPED)
    bad = {s["run"]: scenario_specific_settings(s["config"]) for s in chain}
    if any(bad.values()):
        raise GaitError(f"{run_dir}: a stage rehearses a prediction scenario: {bad}")
    plot_training([m for m in (s.pop("metrics") for s in chain) if m is not None], out / "training_curve.png")
    info = json.loads((run_dir / "run.json").read_text())
    meta = {
        "samples": sum(s["samples"] for s in chain), "wall_s": round(sum(s["wall_s"] for s in chain), 1),
        "seed": info["config"]["seed"], "trained_on": info["config"]["clips"], "versions": info["versions"],
        "stages": chain,
        "commands": [s["command"] for s in chain],
        "attribution": "trained by gaitpredict on reference curves derived from Falisse et al. (2019), MIT",
        "walk_test": evaluate_policy(policy),
        "walk_test_braced_20deg": evaluate_policy(policy, knee_brace_deg=20.0),
    }
    (out / "training.json").write_text(json.dumps(meta, indent=1))
    return SHIPPED


if __name__ == "__main__":
    print(ship(Path(sys.argv[1])))
