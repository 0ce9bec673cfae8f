"""PPO throughput: policy steps/s during data collection on 2 cores, as a fraction of the physics
limit, and the PPO update rate.

Writes benchmarks/results/train.json. Run: .venv/bin/python benchmarks/train.py
The physics limit is bare mj_step throughput of the model on 2 cores (two processes) divided by
the physics steps per policy step.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from gaitpredict.curves.curveset import default_library
from gaitpredict.policy.ppo import PPOConfig, Trainer
from gaitpredict.sim.simulator import Simulator

OUT = Path(__file__).parent / "results" / "train.json"


def bare_steps_per_s(_=None, seconds: float = 3.0) -> float:
    """mj_step calls per second of one process on the walking model (reference start pose)."""
    sim = Simulator()
    m, d = sim.model, sim.data
    curves = default_library()[0]
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sim.reset(curves, (n % 100) / 100)  # keep the model walking-like, not lying on the floor
        d.ctrl[:] = d.qpos[7:]
        for _ in range(200):
            mujoco.mj_step(m, d)
        n += 200
    return n / (time.perf_counter() - t0)


def environments_alone(seconds: float = 4.0) -> dict:
    """One process: 16 environments stepped by ``step_envs`` with the shipped policy's actions
    (plus exploration noise; inference not timed) vs bare mj_step of the same model."""
    import numpy as np

    from gaitpredict.policy.env import step_envs
    from gaitpredict.policy.mlp import shipped_policy
    from gaitpredict.policy.ppo import make_envs

    envs = make_envs("imitation", "1-8", PPOConfig().env, 16)
    policy = shipped_policy()
    obs = np.stack([e.reset(seed=i)[0] for i, e in enumerate(envs)])
    rng = np.random.default_rng(0)
    stepped, busy = 0, 0.0
    while busy < seconds:
        actions = policy(obs) + 0.3 * rng.standard_normal((16, 23))
        t0 = time.perf_counter()
        obs, _, term, trunc, _, _ = step_envs(envs, actions)
        for i in np.flatnonzero(term | trunc):
            obs[i] = envs[i].reset()[0]
        busy += time.perf_counter() - t0
        stepped += 16
    rate = stepped / busy
    limit = bare_steps_per_s(seconds=seconds) / PPOConfig().env.sim.control_substeps
    return {"policy_steps_per_s": round(rate, 1), "physics_limit_one_core": round(limit, 1),
            "fraction_of_physics_limit": round(rate / limit, 3)}


def collection(init_from: str) -> tuple[dict, PPOConfig]:
    """Median policy steps/s of data collection, end to end, and PPO update samples/s."""
    cfg = PPOConfig(total_steps=6 * 4096, n_workers=2, envs_per_worker=16, rollout_steps=128, checkpoint_every_s=1e9,
                    init_from=init_from)
    with tempfile.TemporaryDirectory() as tmp:
        Trainer(cfg, Path(tmp), progress=False).train()
        rows = list(csv.DictReader(open(Path(tmp) / "metrics.csv")))[1:]  # skip the first (process start-up)
    batch = cfg.n_workers * cfg.envs_per_worker * cfg.rollout_steps
    return {"iterations_measured": len(rows),
            "collection_policy_steps_per_s": round(statistics.median(batch / float(r["collect_s"]) for r in rows), 1),
            "end_to_end_policy_steps_per_s": round(statistics.median(float(r["steps_per_s"]) for r in rows), 1),
            "ppo_update_samples_per_s": round(statistics.median(batch / float(r["update_s"]) for r in rows), 1),
            "mean_episode_length_s": round(statistics.median(float(r["charts/episode_length_s"]) for r in rows), 2),
            }, cfg


def main() -> None:
    with mp.get_context("spawn").Pool(2) as pool:
        bare = sum(pool.map(bare_steps_per_s, range(2)))
    alone = environments_alone()
    walking, cfg = collection("shipped")
    fresh, _ = collection("")
    with mp.get_context("spawn").Pool(2) as pool:  # again after the runs: the machine is shared
        bare = statistics.median([bare, sum(pool.map(bare_steps_per_s, range(2)))])
    sub = cfg.env.sim.control_substeps
    limit = bare / sub
    result = {
        "what": "PPO on gaitpredict/Imitation-v0 (C0 cycles 1-8), 2 worker processes x 16 environments, "
                f"{sub} physics steps per policy step, actor/critic 2 x {cfg.hidden[0]}; 'walking': "
                "starting from the shipped policy (long episodes, as in most of a training run); 'from_scratch': "
                "random networks (short episodes, many resets)",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__},
        "bare_mj_step_per_s_2_cores": round(bare, 1),
        "physics_limit_policy_steps_per_s": round(limit, 1),
        "walking": {**walking, "fraction_of_physics_limit": round(walking["collection_policy_steps_per_s"] / limit, 3)},
        "from_scratch": {**fresh, "fraction_of_physics_limit": round(fresh["collection_policy_steps_per_s"] / limit, 3)},
        "environments_alone_one_process": alone,
        "ppo_update_epochs": cfg.epochs,
        "targets": {"policy_steps_per_s_min": 3000, "fraction_of_physics_limit_min": 0.8},
        "stock_sb3_reference_steps_per_s": 488,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
