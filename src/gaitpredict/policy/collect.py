"""Data collection for PPO: ``n_workers`` processes each step ``envs_per_worker`` environments
(one simulator group, their physics in one MuJoCo call per step) with the actor they are sent, and
replay an episode's recorded actions to rebuild it after a resume."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from typing import TYPE_CHECKING

import numpy as np

from gaitpredict.policy.env import EnvConfig
from gaitpredict.policy.networks import forward

if TYPE_CHECKING:
    from gaitpredict.policy.ppo import PPOConfig


def _normalise(obs: np.ndarray, mean: np.ndarray, inv_std: np.ndarray) -> np.ndarray:
    """Observations as the networks see them (float32, clipped at 10 standard deviations)."""
    return np.clip((obs - mean) * inv_std, -10, 10).astype(np.float32)


def make_envs(task: str, clips: str, cfg: EnvConfig, n_env: int) -> list:
    if task == "toy":
        from gaitpredict.policy.toy import ToyTrackingEnv

        return [ToyTrackingEnv() for _ in range(n_env)]
    from gaitpredict.curves.curveset import select
    from gaitpredict.data.subjects import library
    from gaitpredict.policy.env import ImitationEnv
    from gaitpredict.sim.group import SimulatorGroup

    curves = select(library(cfg.sim.model.subject), clips)
    return [ImitationEnv(curves, cfg, sim) for sim in SimulatorGroup(cfg.sim, n_env).members]


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class Rollouts:
    """Samples of ``T`` steps of ``n`` environments, (T x n [x dim]) each: the observation as
    observed and normalised as the networks saw it, action, its log-probability, reward, episode
    end; the normalised observation after the last step; each truncated episode's last normalised
    observation with its (step, environment), for the trainer to bootstrap; and every ended
    episode as (step, environment, return, length_s, cycles)."""

    def __init__(self, T: int, n: int, n_obs: int, n_act: int):
        self.snapshot: dict | None = None  # the environments after these steps, on request (``_worker``)
        self.raw_obs = np.zeros((T, n, n_obs))
        self.obs = np.zeros((T, n, n_obs), np.float32)
        self.act = np.zeros((T, n, n_act))
        self.logp, self.rew = np.zeros((T, n)), np.zeros((T, n))
        self.done = np.zeros((T, n), bool)
        self.last_obs = np.zeros((n, n_obs), np.float32)
        self.truncated: list[tuple[int, int]] = []
        self.truncated_obs: list[np.ndarray] = []
        self.episodes: list[tuple] = []

    @staticmethod
    def concatenate(parts: list[Rollouts]) -> Rollouts:
        """Parts side by side (environments of the second after the first's, ...)."""
        out = Rollouts.__new__(Rollouts)
        for k in ("raw_obs", "obs", "act", "logp", "rew", "done"):
            setattr(out, k, np.concatenate([getattr(p, k) for p in parts], axis=1))
        out.last_obs = np.concatenate([p.last_obs for p in parts])
        offsets = np.cumsum([0] + [p.last_obs.shape[0] for p in parts])
        out.truncated = [(t, int(i + off)) for p, off in zip(parts, offsets) for t, i in p.truncated]
        out.truncated_obs = [o for p in parts for o in p.truncated_obs]
        out.episodes = sorted((t, int(i + off), *rest) for p, off in zip(parts, offsets) for t, i, *rest in p.episodes)
        out.snapshots = [p.snapshot for p in parts]
        return out


def _replay(envs: list, task: str, snapshot: dict) -> tuple[np.ndarray, np.ndarray]:
    """Bring fresh environments to a snapshot's state: each starts its episode as it did (its seed,
    or its generator's state before the reset) and replays the episode's actions, all environments
    of the group stepping together; returns (observations, episode returns). The physics is
    deterministic, so the observations must come out bit for bit as saved."""
    from gaitpredict.policy.env import step_envs

    obs = []
    for e, start in zip(envs, json.loads(snapshot["starts"])):
        if "seed" in start:
            obs.append(e.reset(seed=start["seed"])[0])
        else:
            e.np_random = np.random.Generator(np.random.PCG64())
            e.np_random.bit_generator.state = start["state"]
            obs.append(e.reset()[0])
    obs = np.stack(obs)
    actions = [np.asarray(a, dtype=np.float64) for a in snapshot["actions"]]
    for k in range(max((len(a) for a in actions), default=0)):
        idx = [i for i, a in enumerate(actions) if len(a) > k]
        if task == "imitation":
            obs[idx] = step_envs([envs[i] for i in idx], np.stack([actions[i][k] for i in idx]))[0]
        else:
            for i in idx:
                obs[i] = envs[i].step(actions[i][k])[0]
    if not np.array_equal(obs, np.asarray(snapshot["obs"])):
        raise RuntimeError("replaying the saved episodes did not reproduce the saved observations")
    return obs, np.asarray(snapshot["ep_return"], dtype=np.float64).copy()


def _worker(remote, task: str, clips: str, cfg: EnvConfig, n_env: int, seed_seq: np.random.SeedSequence,
            snapshot: dict | None = None):
    """Steps its environments with the actor it is sent, ``T`` steps at a time: the actor runs
    here, so a worker never waits for the trainer while it collects (the trainer evaluates the
    critic on the whole batch afterwards). Starts from ``snapshot`` when given (``_replay``). An
    error is sent back as ("error", text) for the trainer to report."""
    try:
        _work(remote, task, clips, cfg, n_env, seed_seq, snapshot)
    except Exception as exc:  # reported by the trainer as one line
        try:
            remote.send(("error", f"{type(exc).__name__}: {exc}"))
        except OSError:
            pass


def _work(remote, task, clips, cfg, n_env, seed_seq, snapshot) -> None:
    from gaitpredict.policy.env import step_envs

    envs = make_envs(task, clips, cfg, n_env)
    if snapshot is None:
        seeds = [int(s) for s in seed_seq.generate_state(n_env)]
        obs = np.stack([e.reset(seed=s)[0] for e, s in zip(envs, seeds)])
        ep_return = np.zeros(n_env)
        starts = [{"seed": s} for s in seeds]
    else:
        obs, ep_return = _replay(envs, task, snapshot)
        starts = json.loads(snapshot["starts"])
    # every environment's episode so far: how it started and the actions since (rows of the rollouts)
    actions = [list(np.asarray(a, dtype=np.float64)) for a in snapshot["actions"]] if snapshot else [[] for _ in envs]
    remote.send(obs.shape[1])
    while True:
        cmd, job = remote.recv()
        if cmd == "close":
            remote.close()
            return
        T, mean, inv_std, std, actor, seed, want_snapshot = job
        rng = np.random.default_rng(seed)
        out = Rollouts(T, n_env, obs.shape[1], envs[0].action_space.shape[0])

        for t in range(T):
            x = _normalise(obs, mean, inv_std)
            mu = forward(actor, x)
            a = mu + std * rng.standard_normal(mu.shape)
            out.raw_obs[t], out.obs[t], out.act[t] = obs, x, a
            for i in range(n_env):
                actions[i].append(out.act[t, i])
            out.logp[t] = -0.5 * np.sum(((a - mu) / std) ** 2, axis=1)
            if task == "imitation":
                obs, rew, term, trunc, _, _ = step_envs(envs, a)
            else:
                steps = [e.step(ai) for e, ai in zip(envs, a)]
                obs = np.stack([st[0] for st in steps])
                rew, term, trunc = (np.array([st[k] for st in steps]) for k in (1, 2, 3))
            for i in np.flatnonzero(trunc):  # bootstrapped by the trainer with the value of this state
                out.truncated.append((t, int(i)))
                out.truncated_obs.append(_normalise(obs[i], mean, inv_std))
            ended = term | trunc
            out.rew[t], out.done[t] = rew, ended
            ep_return += rew
            for i in np.flatnonzero(ended):
                sim = getattr(envs[i], "sim", None)
                info = (sim.steps * sim.dt, sim.tracker.cycles_completed) if sim else (envs[i].t, 0)
                out.episodes.append((t, int(i), float(ep_return[i]), *info))
                ep_return[i] = 0.0
                starts[i] = {"state": envs[i].np_random.bit_generator.state}
                actions[i] = []
                obs[i] = envs[i].reset()[0]
        out.last_obs[:] = _normalise(obs, mean, inv_std)
        if want_snapshot:
            out.snapshot = {"starts": json.dumps(starts), "obs": obs.copy(), "ep_return": ep_return.copy(),
                            "actions": [np.array(a, dtype=np.float64).reshape(len(a), out.act.shape[2]) for a in actions]}
        remote.send(out)


class VecEnv:
    """Environments spread over worker processes, each running the policy on its own: one message
    each way per iteration."""

    def __init__(self, cfg: PPOConfig, seed_seq: np.random.SeedSequence, snapshots: list | None = None):
        ctx = mp.get_context("spawn")
        self.remotes, self.procs = [], []
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))  # single-threaded workers (read at their imports)
        try:
            for k, child_seq in enumerate(seed_seq.spawn(cfg.n_workers)):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker, args=(child, cfg.task, cfg.clips, cfg.env, cfg.envs_per_worker,
                                                      child_seq, snapshots[k] if snapshots else None), daemon=True)
                p.start()
                self.remotes.append(parent)
                self.procs.append(p)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.n_obs = [self._recv(k) for k in range(len(self.remotes))][0]
        self.n = cfg.n_workers * cfg.envs_per_worker

    def _recv(self, k: int):
        """Worker ``k``'s reply; its error or its death as a one-line GaitError."""
        from gaitpredict.errors import GaitError

        try:
            msg = self.remotes[k].recv()
        except (EOFError, OSError):
            self.procs[k].join(timeout=5)
            raise GaitError(f"training worker {k} died (exit code {self.procs[k].exitcode})") from None
        if isinstance(msg, tuple) and len(msg) == 2 and msg[0] == "error":
            raise GaitError(f"training worker {k}: {msg[1]}")
        return msg

    def collect(self, T: int, mean, inv_std, std: float, actor, seeds, *, snapshot: bool = False) -> Rollouts:
        """``T`` steps of every environment with the actor's layers on observations normalised by
        (mean, inv_std), noise std ``std``, one seed per worker; with ``snapshot``, each worker's
        environments after them (``Rollouts.snapshots``)."""
        for r, seed in zip(self.remotes, seeds):
            r.send(("collect", (T, mean, inv_std, std, actor, seed, snapshot)))
        return Rollouts.concatenate([self._recv(k) for k in range(len(self.remotes))])

    def close(self):
        for r in self.remotes:
            try:
                r.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=5)
