"""A compact PPO (clipped surrogate, GAE) for the correction policy, readable top to bottom.

Data collection: ``n_workers`` processes each step ``envs_per_worker`` environments; the main
process runs the policy on the whole batch. Observation normalisation with running statistics.
Checkpoints every ``checkpoint_every_s``; ``resume`` continues from the last one.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import platform
import time
from dataclasses import dataclass, field
from multiprocessing import connection as mp_connection
from pathlib import Path

import numpy as np

from gaitpredict.policy.env import EnvConfig
from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.provenance import git_hash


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
    #: Each worker's environments in this many groups: a worker steps one group while the trainer
    #: chooses the next actions of another (1: each worker waits for its next actions).
    env_groups: int = 2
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
    checkpoint_every_s: float = 120.0
    torch_threads: int = 1
    #: Start from another run's checkpoint.pt or a policy .npz ("shipped": the shipped policy), e.g.
    #: to fine-tune with the stiff-knee augmentation; "" trains from scratch.
    init_from: str = ""


# -- environment workers --------------------------------------------------------------------

def make_envs(task: str, clips: str, cfg: EnvConfig, n_env: int) -> list:
    if task == "toy":
        from gaitpredict.policy.toy import ToyTrackingEnv

        return [ToyTrackingEnv() for _ in range(n_env)]
    from gaitpredict.curves.curveset import default_library, select
    from gaitpredict.policy.env import ImitationEnv

    curves = select(default_library(), clips)
    return [ImitationEnv(curves, cfg) for _ in range(n_env)]


def _worker(remote, task: str, clips: str, cfg: EnvConfig, n_env: int, groups: int, seed_seq: np.random.SeedSequence):
    from gaitpredict.policy.env import step_envs

    envs = make_envs(task, clips, cfg, n_env)
    seeds = seed_seq.generate_state(n_env)
    obs = np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, seeds)])
    remote.send(obs)
    parts = np.array_split(np.arange(n_env), groups)
    while True:
        cmd, g, data = remote.recv()
        if cmd == "close":
            remote.close()
            return
        group = [envs[i] for i in parts[g]]
        n = len(group)
        o = np.empty((n, obs.shape[1]))
        rew, term, trunc = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        final = np.zeros_like(o)
        ep_info = []
        if task == "imitation":
            o[:], rew[:], term[:], trunc[:], _, _ = step_envs(group, data)
        else:
            for i, e in enumerate(group):
                o[i], rew[i], term[i], trunc[i], _ = e.step(data[i])
        for i, e in enumerate(group):
            if term[i] or trunc[i]:
                final[i] = o[i]
                sim = getattr(e, "sim", None)
                ep_info.append((sim.steps * sim.dt, sim.tracker.cycles_completed) if sim else (e.t, 0))
                o[i] = e.reset()[0]
        remote.send((o, rew, term, trunc, final, ep_info))


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class VecEnv:
    """Environments spread over worker processes, each worker's in ``groups`` groups. A unit (one
    worker's group) is stepped as soon as its actions arrive, and its results are taken as soon as
    they are back: the workers step their other groups while the trainer chooses actions, and no
    worker waits for another."""

    def __init__(self, cfg: PPOConfig, seed_seq: np.random.SeedSequence):
        ctx = mp.get_context("spawn")
        self.remotes, self.procs = [], []
        groups = min(cfg.env_groups, cfg.envs_per_worker)
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))  # single-threaded workers (read at their imports)
        try:
            for child_seq in seed_seq.spawn(cfg.n_workers):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker, args=(child, cfg.task, cfg.clips, cfg.env, cfg.envs_per_worker, groups,
                                                      child_seq), daemon=True)
                p.start()
                self.remotes.append(parent)
                self.procs.append(p)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.obs = np.concatenate([r.recv() for r in self.remotes])
        self.n = self.obs.shape[0]
        k = cfg.envs_per_worker
        #: (worker, group) of every unit, and its environments' global indices
        self.units = [(w, g) for w in range(cfg.n_workers) for g in range(groups)]
        bounds = np.cumsum([0] + [len(p) for p in np.array_split(np.arange(k), groups)])
        self.index = [slice(w * k + bounds[g], w * k + bounds[g + 1]) for w, g in self.units]
        self._pending: list[list[int]] = [[] for _ in self.remotes]  # units sent to each worker, oldest first

    def send(self, u: int, actions: np.ndarray) -> None:
        """Step unit ``u`` with ``actions`` (one row per environment of the unit); returns at once."""
        w, g = self.units[u]
        self.remotes[w].send(("step", g, actions))
        self._pending[w].append(u)

    def recv_any(self):
        """The next results to come back: unit, then its obs (after any reset), reward, terminated,
        truncated, final obs of ended episodes, and (length_s, cycles) of each ended episode."""
        ready = mp_connection.wait([r for r, p in zip(self.remotes, self._pending) if p])
        w = self.remotes.index(ready[0])
        u = self._pending[w].pop(0)
        o, *rest = self.remotes[w].recv()
        self.obs[self.index[u]] = o
        return (u, o, *rest)

    def close(self):
        for r in self.remotes:
            try:
                r.send(("close", 0, None))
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


def _numpy_layers(net) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W (in x out), b) of every Linear layer of a tanh MLP, as float32 arrays."""
    return [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in net
            if m.__class__.__name__ == "Linear"]


def _forward(layers, x: np.ndarray) -> np.ndarray:
    """The MLP of ``_mlp`` on float32 rows, in numpy."""
    for k, (W, b) in enumerate(layers):
        x = x @ W + b
        if k < len(layers) - 1:
            np.tanh(x, out=x)
    return x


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


class _Batch:
    """One iteration's samples, (T x n_env [x dim]) each: obs as observed and normalised as the
    networks saw them."""

    def __init__(self, T: int, n: int, n_obs: int, n_act: int):
        self.T = T
        self.obs = np.zeros((T, n, n_obs), np.float32)
        self.raw_obs = np.zeros((T, n, n_obs))
        self.act = np.zeros((T, n, n_act))
        self.logp, self.rew, self.val = np.zeros((T, n)), np.zeros((T, n)), np.zeros((T, n))
        self.done = np.zeros((T, n), bool)
        self.last_val = np.zeros(n)  # value of the state after the last step (GAE bootstrap)


class Trainer:
    """PPO training run living in ``run_dir`` (config, versions, metrics, checkpoints, policy)."""

    def __init__(self, cfg: PPOConfig, run_dir: Path, *, progress: bool = True):
        import torch

        self.torch = torch
        torch.set_num_threads(cfg.torch_threads)
        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        self.run_dir.mkdir(parents=True, exist_ok=True)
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

    def save_checkpoint(self) -> None:
        t = self.torch
        state = {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(), "log_std": self.log_std.data,
                 "opt": self.opt.state_dict(), "norm": (self.norm.mean, self.norm.var, self.norm.count),
                 "steps": self.steps, "iteration": self.iteration, "wall_s": self.wall_s,
                 "rng": self.rng.bit_generator.state, "torch_rng": t.get_rng_state()}
        tmp = self.checkpoint_path.with_suffix(".tmp")
        t.save(state, tmp)
        tmp.replace(self.checkpoint_path)
        self.export().save(self.run_dir / "policy.npz")

    def load_checkpoint(self) -> None:
        s = self.torch.load(self.checkpoint_path, weights_only=False)
        self.actor.load_state_dict(s["actor"])
        self.critic.load_state_dict(s["critic"])
        self.log_std.data.copy_(s["log_std"])
        self.opt.load_state_dict(s["opt"])
        self.norm.mean, self.norm.var, self.norm.count = s["norm"]
        self.steps, self.iteration, self.wall_s = s["steps"], s["iteration"], s["wall_s"]
        self.rng.bit_generator.state = s["rng"]
        self.torch.set_rng_state(s["torch_rng"])

    def load_networks(self, path: Path) -> None:
        """Start from another run: its checkpoint.pt (networks and observation statistics, not its
        counters) or a policy .npz (the actor and observation statistics; the critic starts fresh)."""
        from gaitpredict.errors import GaitError

        if path.suffix == ".npz":
            policy = NumpyPolicy.load(path)
            lins = [m for m in self.actor if isinstance(m, self.torch.nn.Linear)]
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
        try:
            s = self.torch.load(path, weights_only=False)
            self.actor.load_state_dict(s["actor"])
            self.critic.load_state_dict(s["critic"])
        except (OSError, RuntimeError, KeyError) as exc:
            raise GaitError(f"{path}: cannot start from this checkpoint ({exc})") from None
        self.norm.mean, self.norm.var, self.norm.count = s["norm"]

    def export(self) -> NumpyPolicy:
        lins = [m for m in self.actor if isinstance(m, self.torch.nn.Linear)]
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

        info = {"config": config_util.to_dict(self.cfg), "git": git_hash(), "python": platform.python_version(),
                "versions": {"torch": torch.__version__, "mujoco": mujoco.__version__, "numpy": np.__version__}}
        (self.run_dir / "run.json").write_text(json.dumps(info, indent=1))

    def _collect(self, envs: VecEnv, b: _Batch, std: float, ep_return: np.ndarray, episodes: dict) -> None:
        """Fill ``b`` with ``b.T`` steps of every environment, each unit of environments stepped
        again as soon as its results are back. The batch does not depend on the order in which
        units come back: the observation statistics are frozen during collection (updated after),
        the exploration noise is drawn up front, and episodes are logged in step order."""
        cfg, T = self.cfg, b.T
        mean, inv_std = self.norm.mean.copy(), 1.0 / self.norm.std
        noise = self.rng.standard_normal(b.act.shape)
        actor, critic = _numpy_layers(self.actor), _numpy_layers(self.critic)  # inference without torch's overhead
        ended_log = []  # (step, env, return, length_s, cycles)

        def act(u: int, t: int) -> None:
            i = envs.index[u]
            b.raw_obs[t, i] = envs.obs[i]
            x = np.clip((envs.obs[i] - mean) * inv_std, -10, 10).astype(np.float32)
            mu = _forward(actor, x)
            b.val[t, i] = _forward(critic, x)[:, 0]
            a = mu + std * noise[t, i]
            b.obs[t, i], b.act[t, i] = x, a
            b.logp[t, i] = -0.5 * np.sum(((a - mu) / std) ** 2, axis=1)
            envs.send(u, a)

        def collect(u: int, t: int, r, term, trunc, final, infos) -> None:
            i = envs.index[u]
            if trunc.any():  # bootstrap truncated episodes with the value of their last state
                xf = np.clip((final[trunc] - mean) * inv_std, -10, 10).astype(np.float32)
                r = r.copy()
                r[trunc] += cfg.gamma * _forward(critic, xf)[:, 0]
            ended = term | trunc
            b.rew[t, i], b.done[t, i] = r, ended
            ret = ep_return[i] + r
            for j, info in zip(np.flatnonzero(ended), infos):
                ended_log.append((t, i.start + int(j), float(ret[j]), *info))
            ret[ended] = 0.0
            ep_return[i] = ret

        steps = [0] * len(envs.units)
        for u in range(len(envs.units)):
            act(u, 0)
        running = len(envs.units)
        while running:
            u, _, r, term, trunc, final, infos = envs.recv_any()
            collect(u, steps[u], r, term, trunc, final, infos)
            steps[u] += 1
            if steps[u] < T:
                act(u, steps[u])
            else:
                running -= 1
        b.last_val[:] = _forward(critic, np.clip((envs.obs - mean) * inv_std, -10, 10).astype(np.float32))[:, 0]
        self.norm.update(b.raw_obs.reshape(-1, b.raw_obs.shape[-1]))
        for _, _, ret, length, cycles in sorted(ended_log):
            episodes["return"].append(ret)
            episodes["length_s"].append(length)
            episodes["cycles"].append(cycles)

    # the loop ------------------------------------------------------------------------------------
    def train(self, *, resume: bool = False) -> NumpyPolicy:
        torch, cfg = self.torch, self.cfg
        if resume and self.checkpoint_path.is_file():
            self.load_checkpoint()
        else:
            if cfg.init_from:
                from gaitpredict.policy.mlp import SHIPPED

                self.load_networks(SHIPPED if cfg.init_from == "shipped" else Path(cfg.init_from))
            self.write_run_info()
        seed_seq = np.random.SeedSequence([cfg.seed, self.iteration])
        envs = VecEnv(cfg, seed_seq)
        metrics_path = self.run_dir / "metrics.csv"
        new_file = not metrics_path.is_file() or not resume
        mfile = open(metrics_path, "w" if new_file else "a", newline="")
        writer = csv.writer(mfile)
        if new_file:
            writer.writerow(["steps", "iteration", "wall_s", "steps_per_s", "charts/episode_return",
                             "charts/episode_length_s", "charts/episode_cycles", "losses/policy", "losses/value",
                             "losses/approx_kl", "losses/clipfrac", "log_std", "collect_s", "update_s"])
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
        ep_return = np.zeros(n)
        episodes = {"return": [], "length_s": [], "cycles": []}  # of every ended episode
        last_ckpt = time.perf_counter()
        try:
            while self.steps < cfg.total_steps:
                t_iter = time.perf_counter()
                frac = min(self.steps / (cfg.anneal_steps or cfg.total_steps), 1.0)
                self.log_std.data.fill_(cfg.log_std_init + frac * (cfg.log_std_final - cfg.log_std_init))
                std = float(np.exp(self.log_std.item() if self.log_std.numel() == 1 else self.log_std[0].item()))
                batch = _Batch(T, n, envs.obs.shape[1], self.n_act)
                self._collect(envs, batch, std, ep_return, episodes)
                t_collect = time.perf_counter() - t_iter
                # GAE
                adv = np.zeros((T, n))
                gae = np.zeros(n)
                for t in reversed(range(T)):
                    nv = batch.last_val if t == T - 1 else batch.val[t + 1]
                    nonterm = 1.0 - batch.done[t]
                    delta = batch.rew[t] + cfg.gamma * nv * nonterm - batch.val[t]
                    gae = delta + cfg.gamma * cfg.gae_lambda * nonterm * gae
                    adv[t] = gae
                ret = adv + batch.val
                # PPO update
                t_up = time.perf_counter()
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
                        self.opt.zero_grad()
                        loss.backward()
                        torch.nn.utils.clip_grad_norm_([*self.actor.parameters(), *self.critic.parameters()],
                                                       cfg.max_grad_norm)
                        self.opt.step()
                        with torch.no_grad():
                            lr_ = newlp - LP[idx]
                            kls.append(float(((torch.exp(lr_) - 1) - lr_).mean()))
                            clipfracs.append(float(((ratio - 1).abs() > cfg.clip).float().mean()))
                            pls.append(float(pl))
                            vls.append(float(vl))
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
                                 round(float(np.log(std)), 4), round(t_collect, 3), round(t_update, 3)])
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
                if time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
                    self.save_checkpoint()
                    last_ckpt = time.perf_counter()
        finally:
            envs.close()
            mfile.close()
            if tb is not None:
                tb.close()
            if bar is not None:
                bar.close()
        self.save_checkpoint()
        return self.export()
