"""A compact PPO (clipped surrogate, GAE) for the correction policy, readable top to bottom.

Data collection: ``n_workers`` processes each step ``envs_per_worker`` environments (one simulator
group, their physics in one MuJoCo call per step) with the actor they are sent; the trainer runs
the critic on the whole batch. Observation normalisation with running statistics.

Checkpoints at every iteration's end (or every ``checkpoint_every_s``) hold only tensors and
plain containers (loaded with ``weights_only=True``: a crafted file cannot run code), the random
generators' states as JSON text, and each environment's episode so far as its start (seed or
generator state) and its actions: ``resume`` rebuilds the environments by replaying those actions
and checks they reach the saved observations, so a killed and resumed run reproduces an unbroken
one bit for bit, losing at most the iteration it was killed in.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import platform
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaitpredict.config import (
    NON_EMPTY,
    NON_NEGATIVE,
    POSITIVE,
    Rule,
    at_least,
    between,
    checked,
    one_of,
)
from gaitpredict.policy.env import EnvConfig
from gaitpredict.policy.mlp import NumpyPolicy, forward
from gaitpredict.provenance import git_hash

#: A 1-based cycle selection such as "1-8", "3" or "1,4,9-11" (``curveset.select``).
CLIPS = Rule("a cycle selection such as 1-8 or 1,3,9-11",
             lambda s: bool(re.fullmatch(r"\s*\d+\s*(-\s*\d+\s*)?(,\s*\d+\s*(-\s*\d+\s*)?)*", s)))


@checked(task=one_of("imitation", "toy"), clips=CLIPS, seed=at_least(0), total_steps=at_least(1),
         n_workers=at_least(1), envs_per_worker=at_least(1), rollout_steps=at_least(1),
         gamma=between(0.0, 1.0, low_open=True), gae_lambda=between(0.0, 1.0), clip=POSITIVE,
         learning_rate=between(0.0, 1.0, low_open=True), epochs=at_least(1),
         minibatch=at_least(1), value_coef=NON_NEGATIVE, max_grad_norm=POSITIVE,
         hidden=(NON_EMPTY, at_least(1)), log_std_init=between(-20.0, 2.0), log_std_final=between(-20.0, 2.0),
         anneal_steps=NON_NEGATIVE, checkpoint_every_s=NON_NEGATIVE, torch_threads=at_least(1))
@dataclass(frozen=True)
class PPOConfig:
    """Every PPO hyperparameter."""

    env: EnvConfig = field(default_factory=EnvConfig)
    #: "imitation" (the gait policy) or "toy" (a one-joint check of the plumbing).
    task: str = "imitation"
    #: 1-based C0 cycles to train on.
    clips: str = "1-8"
    seed: int = 1
    total_steps: int = 12_000_000
    n_workers: int = 2
    envs_per_worker: int = 16
    #: Policy steps per environment per iteration (batch = n_workers * envs_per_worker * this).
    rollout_steps: int = 128
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip: float = 0.2
    learning_rate: float = 1.5e-4
    epochs: int = 5
    minibatch: int = 1024
    value_coef: float = 0.5
    max_grad_norm: float = 1.0
    hidden: tuple[int, ...] = (256, 256)
    #: Initial log standard deviation of the action noise (actions in [-1, 1]).
    log_std_init: float = -1.2
    #: Final log std, reached linearly at total_steps (noise annealing).
    log_std_final: float = -1.8
    #: Anneal over this many samples instead of total_steps (0: total_steps); lets a shorter run
    #: follow a longer run's schedule exactly.
    anneal_steps: int = 0
    #: Checkpoint at the end of the first iteration this long after the last one (0: every
    #: iteration; a checkpoint costs a few ms, docs/policy.md).
    checkpoint_every_s: float = 0.0
    torch_threads: int = 1
    #: Start from another run's checkpoint.pt or a policy .npz ("shipped": the shipped policy), e.g.
    #: to fine-tune with the stiff-knee augmentation; "" trains from scratch.
    init_from: str = ""


#: What ``train --resume RUN --set`` may change: when to stop and how fast to run, never the problem.
RESUMABLE = ("total_steps", "checkpoint_every_s", "torch_threads")


def problem_hash(cfg: PPOConfig) -> str:
    """The hash of what a training run learns (its config without ``RESUMABLE``)."""
    from gaitpredict import config as config_util
    from gaitpredict.rundir import problem_hash as digest

    return digest(config_util.to_dict(cfg), free=RESUMABLE)


# -- environment workers --------------------------------------------------------------------

def make_envs(task: str, clips: str, cfg: EnvConfig, n_env: int) -> list:
    if task == "toy":
        from gaitpredict.policy.toy import ToyTrackingEnv

        return [ToyTrackingEnv() for _ in range(n_env)]
    from gaitpredict.curves.curveset import default_library, select
    from gaitpredict.policy.env import ImitationEnv
    from gaitpredict.sim.simulator import Simulator

    curves = select(default_library(), clips)
    return [ImitationEnv(curves, cfg, sim) for sim in Simulator.group(cfg.sim, n_env)]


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


# -- networks ---------------------------------------------------------------------------------

def _mlp(torch, sizes, out_scale):
    layers = []
    for i in range(len(sizes) - 1):
        lin = torch.nn.Linear(sizes[i], sizes[i + 1])
        torch.nn.init.orthogonal_(lin.weight, gain=np.sqrt(2) if i < len(sizes) - 2 else out_scale)
        torch.nn.init.zeros_(lin.bias)
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


def _linear_layers(net) -> list:
    """The Linear layers of an ``_mlp``, first to last."""
    return [m for m in net if m.__class__.__name__ == "Linear"]


def _numpy_layers(net) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W (in x out), b) of every Linear layer of a tanh MLP, as float32 arrays."""
    return [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in _linear_layers(net)]


def _normalise(obs: np.ndarray, mean: np.ndarray, inv_std: np.ndarray) -> np.ndarray:
    """Observations as the networks see them (float32, clipped at 10 standard deviations)."""
    return np.clip((obs - mean) * inv_std, -10, 10).astype(np.float32)


def gae(rew: np.ndarray, val: np.ndarray, last_val: np.ndarray, done: np.ndarray, gamma: float,
        lam: float) -> np.ndarray:
    """Generalised advantage estimates (T x n) of rewards ``rew``, values ``val`` (T x n), the
    value after the last step ``last_val`` (n,) and episode ends ``done`` (T x n): no value is
    carried across an episode's end (a truncated episode's bootstrap is in its reward)."""
    T, n = rew.shape
    adv = np.zeros((T, n))
    running = np.zeros(n)
    for t in reversed(range(T)):
        nv = last_val if t == T - 1 else val[t + 1]
        nonterm = 1.0 - done[t]
        delta = rew[t] + gamma * nv * nonterm - val[t]
        running = delta + gamma * lam * nonterm * running
        adv[t] = running
    return adv


class RunningNorm:
    """Running mean / variance of observations (Chan et al. parallel update)."""

    def __init__(self, n: int):
        self.mean, self.var, self.count = np.zeros(n), np.ones(n), 1e-4

    def update(self, x: np.ndarray) -> None:
        bm, bv, bc = x.mean(0), x.var(0), x.shape[0]
        delta = bm - self.mean
        tot = self.count + bc
        self.mean = self.mean + delta * bc / tot
        self.var = (self.var * self.count + bv * bc + delta**2 * self.count * bc / tot) / tot
        self.count = tot

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var) + 1e-6


# -- training ---------------------------------------------------------------------------------


class Trainer:
    """PPO training run living in ``run_dir`` (config, versions, metrics, checkpoints, policy)."""

    def __init__(self, cfg: PPOConfig, run_dir: Path, *, progress: bool = True):
        import torch

        self.torch = torch
        torch.set_num_threads(cfg.torch_threads)
        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        from gaitpredict.rundir import check_writable

        check_writable(self.run_dir)
        cores = os.cpu_count() or 1
        if cfg.n_workers > 4 * cores:  # the batch layout is part of the problem: refused, not capped
            from gaitpredict.errors import ConfigError

            raise ConfigError(f"PPOConfig.n_workers: expected at most {4 * cores} on this {cores}-core machine "
                              f"(4 per core), found {cfg.n_workers}; raise envs_per_worker instead")
        if cfg.n_workers > cores:
            print(f"note: n_workers={cfg.n_workers} on {cores} cores: the workers share them", file=sys.stderr)
        torch.manual_seed(cfg.seed)
        probe = make_envs(cfg.task, cfg.clips, cfg.env, 1)[0]
        n_obs, self.n_act = probe.observation_space.shape[0], probe.action_space.shape[0]
        self.actor = _mlp(torch, (n_obs, *cfg.hidden, self.n_act), 0.01)
        self.critic = _mlp(torch, (n_obs, *cfg.hidden, 1), 1.0)
        self.log_std = torch.nn.Parameter(torch.full((self.n_act,), cfg.log_std_init))
        self.opt = torch.optim.Adam([*self.actor.parameters(), *self.critic.parameters()], lr=cfg.learning_rate,
                                    eps=1e-5)
        self.norm = RunningNorm(n_obs)
        self.steps, self.iteration, self.wall_s = 0, 0, 0.0
        self.rng = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(2)[1])

    # checkpointing -----------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoint.pt"

    def save_checkpoint(self, snapshots: list[dict] | None, episodes: dict) -> None:
        """Everything the next iteration needs, as tensors and plain containers (``weights_only``
        loads it), then the policy; each file written atomically."""
        from gaitpredict.rundir import atomic_path, save_npz

        t = self.torch
        tensor = t.from_numpy
        state = {"format": "gaitpredict-ppo-2", "problem": problem_hash(self.cfg),
                 "actor": self.actor.state_dict(), "critic": self.critic.state_dict(), "log_std": self.log_std.data,
                 "opt": self.opt.state_dict(),
                 "norm": {"mean": tensor(self.norm.mean.copy()), "var": tensor(self.norm.var.copy()),
                          "count": float(self.norm.count)},
                 "steps": int(self.steps), "iteration": int(self.iteration), "wall_s": float(self.wall_s),
                 "rng": json.dumps(self.rng.bit_generator.state), "torch_rng": t.get_rng_state(),
                 "episodes": {k: tensor(np.asarray(v[-100:], dtype=np.float64)) for k, v in episodes.items()},
                 "workers": None if snapshots is None else [
                     {"starts": s["starts"], "obs": tensor(s["obs"]), "ep_return": tensor(s["ep_return"]),
                      "actions": [tensor(a) for a in s["actions"]]} for s in snapshots]}
        # Not flushed to the disk (an fsync costs up to a second on a busy disk, every iteration): a
        # kill leaves the previous complete files; only a power cut could lose the last ones.
        with atomic_path(self.checkpoint_path, durable=False) as tmp:
            t.save(state, tmp)
        policy = self.export()  # uncompressed: float weights barely compress, and it is 5x faster
        save_npz(self.run_dir / "policy.npz", compressed=False, durable=False, **policy.arrays())

    def _read_checkpoint(self, path: Path, *, numpy_arrays: bool = False) -> dict:
        """A checkpoint's contents, loaded with ``weights_only=True`` (tensors and plain containers
        only: anything else, such as code, is refused); a bad file is a one-line GaitError.
        ``numpy_arrays`` also admits plain float numpy arrays (what checkpoints of earlier versions
        hold), by torch's allow-list of exactly the numpy classes that rebuild an array."""
        import contextlib
        import pickle
        import zipfile

        from gaitpredict.errors import GaitError

        arrays = [np.ndarray, np.dtype, np.dtypes.Float64DType, np.dtypes.Float32DType, np.dtypes.Int64DType,
                  np._core.multiarray._reconstruct]
        try:
            with self.torch.serialization.safe_globals(arrays) if numpy_arrays else contextlib.nullcontext():
                s = self.torch.load(path, weights_only=True)
        except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile, ValueError, TypeError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise GaitError(f"{path}: not a gaitpredict checkpoint, refused by the weights-only loader "
                            f"({first[:160]})") from None
        except OSError as exc:
            raise GaitError(f"{path}: cannot read ({exc.strerror or exc})") from None
        if not isinstance(s, dict) or (s.get("format") != "gaitpredict-ppo-2" and not numpy_arrays):
            raise GaitError(f"{path}: not a gaitpredict checkpoint of this version (format gaitpredict-ppo-2 expected; "
                            "an earlier run can be continued with --set init_from=RUN/checkpoint.pt)")
        return s

    def load_checkpoint(self) -> tuple[list[dict] | None, dict]:
        """Continue from ``checkpoint.pt``; returns the workers' snapshots and the recent episodes."""
        from gaitpredict.errors import GaitError

        path = self.checkpoint_path
        s = self._read_checkpoint(path)
        if s.get("problem") != problem_hash(self.cfg):
            raise GaitError(f"{path}: the checkpoint belongs to another problem than {self.run_dir / 'run.json'} "
                            "describes; start a new run")
        try:
            self.actor.load_state_dict(s["actor"])
            self.critic.load_state_dict(s["critic"])
            self.log_std.data.copy_(s["log_std"])
            self.opt.load_state_dict(s["opt"])
            norm = s["norm"]
            self.norm.mean, self.norm.var = norm["mean"].numpy().copy(), norm["var"].numpy().copy()
            self.norm.count = float(norm["count"])
            self.steps, self.iteration, self.wall_s = int(s["steps"]), int(s["iteration"]), float(s["wall_s"])
            self.rng.bit_generator.state = json.loads(s["rng"])
            self.torch.set_rng_state(s["torch_rng"])
            episodes = {k: v.numpy().tolist() for k, v in s["episodes"].items()}
            snapshots = None if s["workers"] is None else [
                {"starts": w["starts"], "obs": w["obs"].numpy(), "ep_return": w["ep_return"].numpy(),
                 "actions": [a.numpy() for a in w["actions"]]} for w in s["workers"]]
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise GaitError(f"{path}: damaged checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0][:160]})") from None
        if snapshots is not None and len(snapshots) != self.cfg.n_workers:
            raise GaitError(f"{path}: holds {len(snapshots)} workers' environments, the config {self.cfg.n_workers}")
        return snapshots, episodes

    def load_networks(self, path: Path) -> None:
        """Start from another run: its checkpoint.pt (networks and observation statistics, not its
        counters) or a policy .npz (the actor and observation statistics; the critic starts fresh)."""
        from gaitpredict.errors import GaitError

        if path.suffix == ".npz":
            policy = NumpyPolicy.load(path)
            lins = _linear_layers(self.actor)
            if [tuple(m.weight.shape[::-1]) for m in lins] != [w.shape for w in policy.weights]:
                raise GaitError(f"{path}: policy layers {[w.shape for w in policy.weights]} do not match "
                                f"hidden={self.cfg.hidden} and this environment")
            with self.torch.no_grad():
                for m, w, b in zip(lins, policy.weights, policy.biases):
                    m.weight.copy_(self.torch.as_tensor(np.asarray(w, dtype=np.float32).T))
                    m.bias.copy_(self.torch.as_tensor(np.asarray(b, dtype=np.float32)))
            self.norm.mean, self.norm.var = policy.obs_mean.copy(), (policy.obs_std - 1e-6) ** 2
            self.norm.count = float(policy.meta.get("samples", 1e6))
            return
        s = self._read_checkpoint(path, numpy_arrays=True)
        try:
            self.actor.load_state_dict(s["actor"])
            self.critic.load_state_dict(s["critic"])
            if isinstance(s["norm"], dict):
                mean, var = s["norm"]["mean"].numpy().copy(), s["norm"]["var"].numpy().copy()
                count = float(s["norm"]["count"])
            else:  # (mean, var, count) as numpy arrays: a checkpoint of an earlier version
                mean, var, count = (np.array(s["norm"][0], dtype=np.float64), np.array(s["norm"][1], dtype=np.float64),
                                    float(s["norm"][2]))
        except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
            raise GaitError(f"{path}: cannot start from this checkpoint ({str(exc).splitlines()[0][:200]})") from None
        if mean.shape != self.norm.mean.shape:
            raise GaitError(f"{path}: observation statistics of size {mean.shape[0]}, this environment "
                            f"{self.norm.mean.shape[0]}")
        self.norm.mean, self.norm.var, self.norm.count = mean, var, count

    def export(self) -> NumpyPolicy:
        lins = _linear_layers(self.actor)
        meta = {"trained_on": self.cfg.clips, "seed": self.cfg.seed, "samples": self.steps, "init_from": self.cfg.init_from,
                "wall_s": round(self.wall_s, 1), "iteration": self.iteration, "hidden": list(self.cfg.hidden),
                "git": git_hash(), "max_correction_rad": self.cfg.env.sim.max_correction_rad}
        return NumpyPolicy(self.norm.mean.copy(), self.norm.std.copy(),
                           tuple(m.weight.detach().numpy().T.astype(np.float64) for m in lins),
                           tuple(m.bias.detach().numpy().astype(np.float64) for m in lins), meta)

    def write_run_info(self) -> None:
        import mujoco
        import torch

        from gaitpredict import config as config_util
        from gaitpredict.rundir import write_json

        info = {"config": config_util.to_dict(self.cfg), "problem_sha256": problem_hash(self.cfg), "git": git_hash(),
                "python": platform.python_version(),
                "versions": {"torch": torch.__version__, "mujoco": mujoco.__version__, "numpy": np.__version__}}
        write_json(self.run_dir / "run.json", info)

    def _collect(self, envs: VecEnv, std: float) -> Rollouts:
        """One iteration's samples: the workers run the current networks on observations normalised
        by the statistics so far (updated after, with every observation of the iteration), with
        noise from seeds drawn here (so the samples do not depend on the workers' timing)."""
        mean, inv_std = self.norm.mean.copy(), 1.0 / self.norm.std
        seeds = self.rng.integers(2**63, size=len(envs.remotes))
        out = envs.collect(self.cfg.rollout_steps, mean, inv_std, std, _numpy_layers(self.actor), seeds, snapshot=True)
        if not (np.isfinite(out.raw_obs).all() and np.isfinite(out.rew).all() and np.isfinite(out.last_obs).all()
                and all(np.isfinite(o).all() for o in out.truncated_obs)):
            self._diverged("the environments returned non-finite observations or rewards")
        self.norm.update(out.raw_obs.reshape(-1, out.raw_obs.shape[-1]))
        return out

    def _values(self, batch: Rollouts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The critic on every observation of the batch and after its last step, and the rewards
        with each truncated episode bootstrapped by the value of its last state."""
        def value(x: np.ndarray) -> np.ndarray:
            with self.torch.no_grad():
                return self.critic(self.torch.as_tensor(x.reshape(-1, x.shape[-1])))[:, 0].double().numpy()

        T, n = batch.rew.shape
        rew = batch.rew.copy()
        if batch.truncated:
            t, i = np.array(batch.truncated).T
            rew[t, i] += self.cfg.gamma * value(np.stack(batch.truncated_obs))
        return value(batch.obs).reshape(T, n), value(batch.last_obs), rew

    def _diverged(self, what: str) -> None:
        """Stop training: one line naming the iteration and what broke; the last good checkpoint
        (and its policy.npz) stays as it was."""
        from gaitpredict.errors import GaitError

        kept = (f"the last good checkpoint ({self.checkpoint_path}) is kept" if self.checkpoint_path.is_file()
                else "no checkpoint was written")
        raise GaitError(f"training stopped in iteration {self.iteration + 1}: {what}; {kept}")

    # the loop ------------------------------------------------------------------------------------
    def train(self, *, resume: bool = False) -> NumpyPolicy:
        from gaitpredict.rundir import truncate_lines, write_text

        torch, cfg = self.torch, self.cfg
        snapshots, episodes = None, {"return": [], "length_s": [], "cycles": []}  # the last 100 ended episodes
        resumed = resume and self.checkpoint_path.is_file()
        if resumed:
            snapshots, episodes = self.load_checkpoint()
            self.write_run_info()  # records what --set changed (stopping rules, speed)
        else:
            if resume:
                print(f"note: {self.run_dir} has no checkpoint yet (stopped in its first iteration): "
                      "training from the start", file=sys.stderr)
            if cfg.init_from:
                from gaitpredict.policy.mlp import SHIPPED

                self.load_networks(SHIPPED if cfg.init_from == "shipped" else Path(cfg.init_from))
            self.write_run_info()
        metrics_path = self.run_dir / "metrics.csv"
        if resumed:  # rows of iterations after the checkpoint are done again
            truncate_lines(metrics_path, 1 + self.iteration)
        if not resumed or not metrics_path.is_file() or not metrics_path.stat().st_size:
            write_text(metrics_path, ",".join([
                "steps", "iteration", "wall_s", "steps_per_s", "charts/episode_return", "charts/episode_length_s",
                "charts/episode_cycles", "losses/policy", "losses/value", "losses/approx_kl", "losses/clipfrac", "log_std",
                "collect_s", "update_s", "checkpoint_s"]) + "\n")
        seed_seq = np.random.SeedSequence([cfg.seed, 0])  # the first episodes' seeds (a resumed run replays its own)
        envs = VecEnv(cfg, seed_seq, snapshots)
        mfile = open(metrics_path, "a", newline="")
        writer = csv.writer(mfile)
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.total_steps, initial=self.steps, unit="step", dynamic_ncols=True)
        try:  # TensorBoard when installed; the CSV is always written
            from torch.utils.tensorboard import SummaryWriter

            tb = SummaryWriter(str(self.run_dir / "tensorboard"))
        except ImportError:
            tb = None
        n, T = envs.n, cfg.rollout_steps
        last_ckpt, ckpt_s = time.perf_counter(), 0.0
        params = [*self.actor.parameters(), *self.critic.parameters()]
        try:
            while self.steps < cfg.total_steps:
                t_iter = time.perf_counter()
                frac = min(self.steps / (cfg.anneal_steps or cfg.total_steps), 1.0)
                self.log_std.data.fill_(cfg.log_std_init + frac * (cfg.log_std_final - cfg.log_std_init))
                std = float(np.exp(self.log_std.item() if self.log_std.numel() == 1 else self.log_std[0].item()))
                batch = self._collect(envs, std)
                for _, _, ret, length, cycles in batch.episodes:
                    episodes["return"].append(ret)
                    episodes["length_s"].append(length)
                    episodes["cycles"].append(cycles)
                for v in episodes.values():
                    del v[:-100]
                t_collect = time.perf_counter() - t_iter
                t_up = time.perf_counter()
                val, last_val, rew = self._values(batch)
                adv = gae(rew, val, last_val, batch.done, cfg.gamma, cfg.gae_lambda)
                ret = adv + val
                # PPO update
                B = T * n
                X = torch.as_tensor(batch.obs.reshape(B, -1), dtype=torch.float32)
                A = torch.as_tensor(batch.act.reshape(B, -1), dtype=torch.float32)
                LP = torch.as_tensor(batch.logp.reshape(B), dtype=torch.float32)
                ADV = torch.as_tensor(adv.reshape(B), dtype=torch.float32)
                RET = torch.as_tensor(ret.reshape(B), dtype=torch.float32)
                kls, clipfracs, pls, vls = [], [], [], []
                for _ in range(cfg.epochs):
                    perm = torch.as_tensor(self.rng.permutation(B))
                    for s in range(0, B, cfg.minibatch):
                        idx = perm[s:s + cfg.minibatch]
                        mu = self.actor(X[idx])
                        # log std is annealed on a schedule, not learned: it enters as a constant.
                        newlp = -0.5 * (((A[idx] - mu) / std) ** 2).sum(1)
                        ratio = torch.exp(newlp - LP[idx])
                        adv_mb = ADV[idx]
                        adv_mb = (adv_mb - adv_mb.mean()) / (adv_mb.std() + 1e-8)
                        pl = -torch.min(ratio * adv_mb, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv_mb).mean()
                        vl = 0.5 * ((self.critic(X[idx])[:, 0] - RET[idx]) ** 2).mean()
                        loss = pl + cfg.value_coef * vl
                        if not torch.isfinite(loss):
                            self._diverged(f"non-finite loss (policy {pl.item():.4g}, value {vl.item():.4g})")
                        self.opt.zero_grad()
                        loss.backward()
                        torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                        self.opt.step()
                        with torch.no_grad():
                            lr_ = newlp - LP[idx]
                            kls.append(float(((torch.exp(lr_) - 1) - lr_).mean()))
                            clipfracs.append(float(((ratio - 1).abs() > cfg.clip).float().mean()))
                            pls.append(float(pl))
                            vls.append(float(vl))
                with torch.no_grad():
                    if not all(bool(torch.isfinite(p).all()) for p in params):
                        self._diverged("non-finite network weights after the update")
                t_update = time.perf_counter() - t_up
                dt_iter = time.perf_counter() - t_iter
                self.wall_s += dt_iter
                self.steps += B
                self.iteration += 1
                mean_ret, mean_len, mean_cyc = (float(np.mean(episodes[k][-100:])) if episodes[k] else float("nan")
                                                for k in ("return", "length_s", "cycles"))
                writer.writerow([self.steps, self.iteration, round(self.wall_s, 2), round(B / dt_iter, 1),
                                 round(mean_ret, 4), round(mean_len, 3), round(mean_cyc, 3), round(np.mean(pls), 5),
                                 round(np.mean(vls), 5), round(np.mean(kls), 6), round(np.mean(clipfracs), 4),
                                 round(float(np.log(std)), 4), round(t_collect, 3), round(t_update, 3),
                                 round(ckpt_s, 4)])
                mfile.flush()
                if tb is not None:
                    for key, val in (("charts/episode_return", mean_ret), ("charts/episode_length_s", mean_len),
                                     ("losses/approx_kl", float(np.mean(kls))), ("losses/clipfrac", float(np.mean(clipfracs))),
                                     ("losses/value", float(np.mean(vls)))):
                        tb.add_scalar(key, val, self.steps)
                if bar is not None:
                    bar.update(B)
                    bar.set_postfix(ret=f"{mean_ret:.2f}", len_s=f"{mean_len:.2f}", cyc=f"{mean_cyc:.1f}",
                                    sps=f"{B / dt_iter:.0f}")
                if self.steps >= cfg.total_steps or time.perf_counter() - last_ckpt >= cfg.checkpoint_every_s:
                    t_ck = time.perf_counter()
                    self.save_checkpoint(batch.snapshots, episodes)
                    last_ckpt = time.perf_counter()
                    ckpt_s = last_ckpt - t_ck  # logged with the next row
        finally:
            envs.close()
            mfile.close()
            if tb is not None:
                tb.close()
            if bar is not None:
                bar.close()
        return self.export()
