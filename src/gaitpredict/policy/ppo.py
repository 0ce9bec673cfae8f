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

(About 400 lines: the training loop, its checkpoints and the resume that replays them are one
mechanism and are kept together; the networks and the update's arithmetic are in ``networks``,
sample collection in ``collect``, the run-directory plumbing in ``rundir``.)
"""

from __future__ import annotations

import json
import os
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
from gaitpredict.policy.collect import Rollouts, VecEnv, make_envs
from gaitpredict.policy.env import EnvConfig
from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.policy.networks import RunningNorm, gae, linear_layers, numpy_layers, ppo_update, torch_mlp
from gaitpredict.provenance import git_hash
from gaitpredict.rundir import CsvLog, progress_bar, write_run_info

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
    #: to continue with the variation of a later stage; "" trains from scratch.
    init_from: str = ""


#: The columns of ``metrics.csv``, one row per iteration.
METRICS = ["steps", "iteration", "wall_s", "steps_per_s", "charts/episode_return", "charts/episode_length_s",
           "charts/episode_cycles", "losses/policy", "losses/value", "losses/approx_kl", "losses/clipfrac", "log_std",
           "collect_s", "update_s", "checkpoint_s"]
#: What ``train --resume RUN --set`` may change: when to stop and how fast to run, never the problem.
RESUMABLE = ("total_steps", "checkpoint_every_s", "torch_threads")


def problem_hash(cfg: PPOConfig) -> str:
    """The hash of what a training run learns (its config without ``RESUMABLE``)."""
    from gaitpredict import config as config_util
    from gaitpredict.rundir import problem_hash as digest

    return digest(config_util.to_dict(cfg), free=RESUMABLE)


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
        self.actor = torch_mlp(torch, (n_obs, *cfg.hidden, self.n_act), 0.01)
        self.critic = torch_mlp(torch, (n_obs, *cfg.hidden, 1), 1.0)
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
            lins = linear_layers(self.actor)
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
        lins = linear_layers(self.actor)
        meta = {"trained_on": self.cfg.clips, "seed": self.cfg.seed, "samples": self.steps, "init_from": self.cfg.init_from,
                "wall_s": round(self.wall_s, 1), "iteration": self.iteration, "hidden": list(self.cfg.hidden),
                "git": git_hash(), "max_correction_rad": self.cfg.env.sim.max_correction_rad}
        return NumpyPolicy(self.norm.mean.copy(), self.norm.std.copy(),
                           tuple(m.weight.detach().numpy().T.astype(np.float64) for m in lins),
                           tuple(m.bias.detach().numpy().astype(np.float64) for m in lins), meta)

    def write_run_info(self) -> None:
        from gaitpredict import config as config_util

        write_run_info(self.run_dir, config=config_util.to_dict(self.cfg), problem_sha256=problem_hash(self.cfg),
                       versions={"torch": self.torch.__version__})

    def _collect(self, envs: VecEnv, std: float) -> Rollouts:
        """One iteration's samples: the workers run the current networks on observations normalised
        by the statistics so far (updated after, with every observation of the iteration), with
        noise from seeds drawn here (so the samples do not depend on the workers' timing)."""
        mean, inv_std = self.norm.mean.copy(), 1.0 / self.norm.std
        seeds = self.rng.integers(2**63, size=len(envs.remotes))
        out = envs.collect(self.cfg.rollout_steps, mean, inv_std, std, numpy_layers(self.actor), seeds, snapshot=True)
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
        # rows of iterations after the checkpoint are done again
        metrics = CsvLog(self.run_dir / "metrics.csv", METRICS, keep_rows=self.iteration if resumed else None)
        seed_seq = np.random.SeedSequence([cfg.seed, 0])  # the first episodes' seeds (a resumed run replays its own)
        envs = VecEnv(cfg, seed_seq, snapshots)
        bar = progress_bar(self.progress, total=cfg.total_steps, initial=self.steps, unit="step")
        try:  # TensorBoard when installed; the CSV is always written
            from torch.utils.tensorboard import SummaryWriter

            tb = SummaryWriter(str(self.run_dir / "tensorboard"))
        except ImportError:
            tb = None
        B = envs.n * cfg.rollout_steps  # samples per iteration
        last_ckpt, ckpt_s = time.perf_counter(), 0.0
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
                try:
                    losses = ppo_update(torch, self.actor, self.critic, self.opt, batch, adv, adv + val, std, cfg, self.rng)
                except FloatingPointError as exc:
                    self._diverged(str(exc))
                t_update = time.perf_counter() - t_up
                dt_iter = time.perf_counter() - t_iter
                self.wall_s += dt_iter
                self.steps += B
                self.iteration += 1
                mean_ret, mean_len, mean_cyc = (float(np.mean(episodes[k][-100:])) if episodes[k] else float("nan")
                                                for k in ("return", "length_s", "cycles"))
                metrics.append([self.steps, self.iteration, round(self.wall_s, 2), round(B / dt_iter, 1),
                                 round(mean_ret, 4), round(mean_len, 3), round(mean_cyc, 3), round(losses['policy'], 5),
                                 round(losses['value'], 5), round(losses['approx_kl'], 6), round(losses['clipfrac'], 4),
                                 round(float(np.log(std)), 4), round(t_collect, 3), round(t_update, 3),
                                 round(ckpt_s, 4)])
                if tb is not None:
                    for key, val in (("charts/episode_return", mean_ret), ("charts/episode_length_s", mean_len),
                                     ("losses/approx_kl", losses["approx_kl"]), ("losses/clipfrac", losses["clipfrac"]),
                                     ("losses/value", losses["value"])):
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
            metrics.close()
            if tb is not None:
                tb.close()
            if bar is not None:
                bar.close()
        return self.export()
