"""The policy's networks and the arithmetic of training them, as plain functions: the tanh MLP
(torch layers for training, ``forward`` in numpy for collection and inference, one architecture),
running observation statistics, generalised advantage estimation and the PPO update."""

from __future__ import annotations

import numpy as np


def forward(layers, x: np.ndarray) -> np.ndarray:
    """The tanh MLP (the network ``ppo`` trains) on float32 rows ``x``: ``layers`` are (W (in x
    out), b) pairs; tanh after every layer but the last."""
    for k, (W, b) in enumerate(layers):
        x = x @ W + b
        if k < len(layers) - 1:
            np.tanh(x, out=x)
    return x


def torch_mlp(torch, sizes, out_scale):
    """The tanh MLP of ``sizes`` (n_in, hidden..., n_out) as torch layers: orthogonal weights (gain
    sqrt 2, the last layer ``out_scale``), zero biases; ``forward`` runs the same network in numpy."""
    layers = []
    for i in range(len(sizes) - 1):
        lin = torch.nn.Linear(sizes[i], sizes[i + 1])
        torch.nn.init.orthogonal_(lin.weight, gain=np.sqrt(2) if i < len(sizes) - 2 else out_scale)
        torch.nn.init.zeros_(lin.bias)
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


def linear_layers(net) -> list:
    """The Linear layers of a ``torch_mlp``, first to last."""
    return [m for m in net if m.__class__.__name__ == "Linear"]


def numpy_layers(net) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W (in x out), b) of every Linear layer of a tanh MLP, as float32 arrays."""
    return [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in linear_layers(net)]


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


def ppo_update(torch, actor, critic, opt, batch, adv: np.ndarray, ret: np.ndarray, std: float, cfg,
               rng: np.random.Generator) -> dict[str, float]:
    """The clipped-surrogate PPO update of ``actor`` and ``critic`` by ``opt`` on one batch
    (``collect.Rollouts``; advantages ``adv`` and returns ``ret``, T x n): ``cfg.epochs`` passes
    over minibatches in ``rng``'s order; the action noise ``std`` is annealed on a schedule, not
    learned, so it enters as a constant. Returns the mean policy and value losses, approximate KL
    and clip fraction; a FloatingPointError on a non-finite loss or weights."""
    B = adv.size
    X = torch.as_tensor(batch.obs.reshape(B, -1), dtype=torch.float32)
    A = torch.as_tensor(batch.act.reshape(B, -1), dtype=torch.float32)
    LP = torch.as_tensor(batch.logp.reshape(B), dtype=torch.float32)
    ADV = torch.as_tensor(adv.reshape(B), dtype=torch.float32)
    RET = torch.as_tensor(ret.reshape(B), dtype=torch.float32)
    params = [*actor.parameters(), *critic.parameters()]
    kls, clipfracs, pls, vls = [], [], [], []
    for _ in range(cfg.epochs):
        perm = torch.as_tensor(rng.permutation(B))
        for s in range(0, B, cfg.minibatch):
            idx = perm[s:s + cfg.minibatch]
            mu = actor(X[idx])
            newlp = -0.5 * (((A[idx] - mu) / std) ** 2).sum(1)
            ratio = torch.exp(newlp - LP[idx])
            adv_mb = ADV[idx]
            adv_mb = (adv_mb - adv_mb.mean()) / (adv_mb.std() + 1e-8)
            pl = -torch.min(ratio * adv_mb, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv_mb).mean()
            vl = 0.5 * ((critic(X[idx])[:, 0] - RET[idx]) ** 2).mean()
            loss = pl + cfg.value_coef * vl
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite loss (policy {pl.item():.4g}, value {vl.item():.4g})")
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            opt.step()
            with torch.no_grad():
                lr_ = newlp - LP[idx]
                kls.append(float(((torch.exp(lr_) - 1) - lr_).mean()))
                clipfracs.append(float(((ratio - 1).abs() > cfg.clip).float().mean()))
                pls.append(float(pl))
                vls.append(float(vl))
    with torch.no_grad():
        if not all(bool(torch.isfinite(p).all()) for p in params):
            raise FloatingPointError("non-finite network weights after the update")
    return {"policy": float(np.mean(pls)), "value": float(np.mean(vls)), "approx_kl": float(np.mean(kls)),
            "clipfrac": float(np.mean(clipfracs))}
