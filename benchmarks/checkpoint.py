"""What a training checkpoint costs: saving one at every iteration's end (the default), against
the iteration it follows, and replaying the environments on resume.

The checkpoint is the real one of the default training (85-256-256-23 actor, critic, Adam state,
2 workers x 16 environments, each with a 10 s episode's actions so far: the largest it gets).
Writes benchmarks/results/checkpoint.json. Run: .venv/bin/python benchmarks/checkpoint.py
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gaitpredict.policy.collect import _replay, make_envs
from gaitpredict.policy.ppo import PPOConfig, Trainer

OUT = Path(__file__).parent / "results" / "checkpoint.json"
REPEATS = 20
#: End-to-end PPO samples per second with a walking policy on this machine (collection and update).
TRAIN_JSON = Path(__file__).parent / "results" / "train.json"


def full_episode_snapshot(cfg: PPOConfig, n_env: int, steps: int, seed: int) -> tuple[dict, float]:
    """A worker's snapshot after ``steps`` control steps of small random corrections from a seeded
    start, and how long replaying it into fresh environments takes (s)."""
    from gaitpredict.policy.env import step_envs

    rng = np.random.default_rng(seed)
    envs = make_envs(cfg.task, cfg.clips, cfg.env, n_env)
    seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(n_env)]
    actions = [0.05 * rng.standard_normal((steps, 23)) for _ in range(n_env)]
    obs = np.stack([e.reset(seed=s)[0] for e, s in zip(envs, seeds)])
    for k in range(steps):
        obs = step_envs(envs, np.stack([a[k] for a in actions]))[0]
    snap = {"starts": json.dumps([{"seed": s} for s in seeds]), "obs": obs, "ep_return": np.zeros(n_env),
            "actions": actions}
    fresh = make_envs(cfg.task, cfg.clips, cfg.env, n_env)
    t = time.perf_counter()
    _replay(fresh, cfg.task, snap)
    return snap, time.perf_counter() - t


def main() -> None:
    cfg = PPOConfig()
    steps = 30  # small random corrections stay up about 1 s (no episode may end); the saved size is for 10 s
    snap, replay_s = full_episode_snapshot(cfg, cfg.envs_per_worker, steps, 1)
    long_episode = int(cfg.env.episode_s * 31.25)
    big = dict(snap, actions=[np.zeros((long_episode, 23)) for _ in range(cfg.envs_per_worker)])
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp), progress=False)
        episodes = {"return": list(range(100)), "length_s": list(range(100)), "cycles": list(range(100))}
        times = []
        for _ in range(REPEATS):
            t = time.perf_counter()
            trainer.save_checkpoint([big] * cfg.n_workers, episodes)
            times.append(time.perf_counter() - t)
        size = (Path(tmp) / "checkpoint.pt").stat().st_size
        t = time.perf_counter()
        trainer.load_checkpoint()
        load_s = time.perf_counter() - t
    batch = cfg.n_workers * cfg.envs_per_worker * cfg.rollout_steps
    train = json.loads(TRAIN_JSON.read_text()) if TRAIN_JSON.is_file() else {}
    sps = train.get("walking", {}).get("end_to_end_policy_steps_per_s")
    iteration_s = batch / sps if sps else None
    save_s = statistics.median(times)
    result = {
        "what": "save_checkpoint of the default training (checkpoint.pt with 2 x 16 environments' 10 s episodes of "
                "actions, then policy.npz; each written atomically, without fsync), its load, and the replay of one "
                f"worker's {cfg.envs_per_worker} environments over {steps} control steps on resume",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__},
        "repeats": REPEATS,
        "checkpoint_bytes": size,
        "save_s_median": round(save_s, 4),
        "save_s_max": round(max(times), 4),
        "load_s": round(load_s, 4),
        "iteration_samples": batch,
        "iteration_s_at_walking_speed": round(iteration_s, 3) if iteration_s else None,
        "save_share_of_an_iteration": round(save_s / iteration_s, 4) if iteration_s else None,
        "replay_s_per_worker": round(replay_s, 3),
        "replay_control_steps_per_s": round(cfg.envs_per_worker * steps / replay_s, 0),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
