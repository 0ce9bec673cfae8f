"""PPO throughput: policy steps/s during data collection on 2 cores, as a fraction of the physics
limit, and the PPO update rate.

Writes benchmarks/results/train.json. Run: .venv/bin/python benchmarks/train.py
The physics limit is bare mj_step throughput of the model on 2 cores (two processes) divided by
the physics steps per policy step, measured right before each iteration's collection and paired
with it.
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
from gaitpredict.policy.collect import make_envs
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


def environments_alone(init_from: str, iterations: int = 500) -> dict:
    """One process, 16 environments stepped by ``step_envs`` with the actions of the networks a
    training starts from (shipped or random) plus exploration noise, each step interleaved with
    a bare chunk as ``bare_steps_per_s`` (a reset and 200 mj_steps), so both see the same machine.
    Also the physics cost of the states the environments visited: their control intervals
    replayed by bare mj_step, interleaved with bare chunks as well."""
    import numpy as np

    from gaitpredict.policy.collect import _normalise
    from gaitpredict.policy.env import step_envs
    from gaitpredict.policy.networks import forward, numpy_layers

    cfg = PPOConfig(init_from=init_from)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp), progress=False)
        if init_from:
            from gaitpredict.policy.mlp import SHIPPED

            trainer.load_networks(SHIPPED)
    actor, mean, inv_std = numpy_layers(trainer.actor), trainer.norm.mean, 1.0 / trainer.norm.std
    envs = make_envs("imitation", cfg.clips, cfg.env, 16)
    physics = envs[0].sim.physics
    obs = np.stack([e.reset(seed=i)[0] for i, e in enumerate(envs)])
    rng, std = np.random.default_rng(0), float(np.exp(cfg.log_std_init))
    bare_sim, curves = Simulator(), default_library()[0]
    m, d = bare_sim.model, bare_sim.data

    def bare_chunk(k: int) -> float:
        t0 = time.perf_counter()
        bare_sim.reset(curves, (k % 100) / 100)
        d.ctrl[:] = d.qpos[7:]
        for _ in range(200):
            mujoco.mj_step(m, d)
        return time.perf_counter() - t0

    t_env = t_bare = 0.0
    intervals = []  # (environment, integration state before, servo targets) of every stepped interval
    for k in range(iterations):
        t_bare += bare_chunk(k)
        actions = forward(actor, _normalise(obs, mean, inv_std)) + std * rng.standard_normal((16, 23))
        before = physics.batch.state.copy()
        t0 = time.perf_counter()
        obs, _, term, trunc, _, _ = step_envs(envs, actions)
        for i in np.flatnonzero(term | trunc):
            obs[i] = envs[i].reset()[0]
        t_env += time.perf_counter() - t0
        intervals += [(i, before[i], physics.buffers(16, 16)[0][i].copy()) for i in range(16)]
    limit = 200 * iterations / t_bare / 16
    t_replay = t_bare2 = 0.0
    integration = mujoco.mjtState.mjSTATE_INTEGRATION
    for k in range(0, len(intervals), 12):
        t_bare2 += bare_chunk(k)
        t0 = time.perf_counter()
        for i, state, ctrl in intervals[k:k + 12]:
            mujoco.mj_setState(envs[i].sim.model, d, state, integration)
            for row in ctrl:
                d.ctrl[:] = row
                mujoco.mj_step(envs[i].sim.model, d)
        t_replay += time.perf_counter() - t0
    n_chunks = -(-len(intervals) // 12)
    state_cost = (t_replay / (16 * len(intervals))) / (t_bare2 / (200 * n_chunks))
    rate = 16 * iterations / t_env
    return {"policy_steps_per_s": round(rate, 1), "physics_limit_one_core": round(limit, 1),
            "fraction_of_physics_limit": round(rate / limit, 3),
            "visited_states_cost_per_step_vs_limit_states": round(state_cost, 3),
            "fraction_of_the_visited_states_bare_mj_step": round(rate / limit * state_cost, 3)}


def _bare(seconds: float) -> float:
    return bare_steps_per_s(seconds=seconds)


def collection(init_from: str, pool) -> tuple[dict, PPOConfig]:
    """Data collection paired with the physics limit: before every iteration's collection (the
    workers idle, waiting for it), bare mj_step runs for 1.5 s in two processes; each iteration's
    fraction is its collection rate over the limit measured just before it (this shared machine's
    speed drifts within minutes). Medians over the iterations after the first."""
    cfg = PPOConfig(total_steps=13 * 4096, n_workers=2, envs_per_worker=16, rollout_steps=128, checkpoint_every_s=1e9,
                    init_from=init_from)
    batch = cfg.n_workers * cfg.envs_per_worker * cfg.rollout_steps
    sub = cfg.env.sim.control_substeps
    paired = []  # (collection policy steps/s, physics limit policy steps/s)

    class PairedTrainer(Trainer):
        def _collect(self, envs, std):
            limit = sum(pool.map(_bare, [1.5, 1.5])) / sub
            t0 = time.perf_counter()
            out = super()._collect(envs, std)
            paired.append((batch / (time.perf_counter() - t0), limit))
            return out

    with tempfile.TemporaryDirectory() as tmp:
        PairedTrainer(cfg, Path(tmp), progress=False).train()
        rows = list(csv.DictReader(open(Path(tmp) / "metrics.csv")))[1:]  # skip the first (process start-up)
    paired = paired[1:]
    updates = [float(r["update_s"]) for r in rows]
    return {"iterations_measured": len(rows),
            "collection_policy_steps_per_s": round(statistics.median(r for r, _ in paired), 1),
            "end_to_end_policy_steps_per_s": round(statistics.median(batch / (batch / r + u)
                                                                     for (r, _), u in zip(paired, updates)), 1),
            "physics_limit_policy_steps_per_s": round(statistics.median(lim for _, lim in paired), 1),
            "fraction_of_physics_limit": round(statistics.median(r / lim for r, lim in paired), 3),
            "paired_fractions_sorted": sorted(round(r / lim, 3) for r, lim in paired),
            "ppo_update_samples_per_s": round(statistics.median(batch / u for u in updates), 1),
            "mean_episode_length_s": round(statistics.median(float(r["charts/episode_length_s"]) for r in rows), 2),
            }, cfg


def main() -> None:
    alone = {"walking": environments_alone("shipped"), "from_scratch": environments_alone("")}
    with mp.get_context("spawn").Pool(2) as pool:
        walking, cfg = collection("shipped", pool)
        fresh, _ = collection("", pool)
    sub = cfg.env.sim.control_substeps
    result = {
        "what": "PPO on gaitpredict/Imitation-v0 (C0 cycles 1-8), 2 worker processes x 16 environments, "
                f"{sub} physics steps per policy step, actor/critic 2 x {cfg.hidden[0]}; 'walking': "
                "starting from the shipped policy (long episodes, as in most of a training run); 'from_scratch': "
                "random networks (short episodes, many resets); physics limit = bare mj_step throughput of two "
                f"processes / {sub}, measured just before each iteration's collection; collection = the workers "
                "stepping with the actor (the critic runs on the whole batch in the update)",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__},
        "walking": walking,
        "from_scratch": fresh,
        "environments_alone_one_process": alone,
        "ppo_update_epochs": cfg.epochs,
        "targets": {"policy_steps_per_s_min": 3000, "fraction_of_physics_limit_min": 0.8},
        "stock_sb3_reference_steps_per_s": 488,
    }
    if OUT.exists():  # the training runs' times measured by benchmarks/from_scratch.py stay
        result |= {k: v for k, v in json.loads(OUT.read_text()).items() if k == "recipe_from_scratch"}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
