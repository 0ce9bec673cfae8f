"""The trained policy as plain arrays: observation normalisation + MLP, run without torch (one
observation by the control-interval kernel, ``kernels.mlp``; a batch by numpy's matrix products).

Prediction needs no torch: ``NumpyPolicy`` is what the simulator calls.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitpredict import kernels
from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason
from gaitpredict.policy.networks import forward


@dataclass(frozen=True)
class NumpyPolicy:
    """Deterministic policy: action = tanh-free linear head of a tanh MLP on normalised obs."""

    obs_mean: np.ndarray
    obs_std: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    meta: dict

    def __post_init__(self):
        # The single-observation path (the simulator's, every control interval) runs ``kernels.mlp``
        # (compiled where built), on the layers packed as W0 (row-major), b0, W1, b1, ... in float32.
        packed = [a for w, b in zip(self.weights, self.biases) for a in (np.ravel(w, order="C"), np.ravel(b))]
        object.__setattr__(self, "_packed", np.concatenate(packed).astype(np.float32))
        sizes = (self.obs_mean.shape[0], *(b.shape[0] for b in self.biases))
        object.__setattr__(self, "_sizes", tuple(int(n) for n in sizes))
        object.__setattr__(self, "_mean", np.ascontiguousarray(self.obs_mean, dtype=np.float64))
        object.__setattr__(self, "_std", np.ascontiguousarray(self.obs_std, dtype=np.float64))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Action(s) for obs (obs_size,) or (n x obs_size); unclipped. Float32 layers (as trained).
        One observation goes through ``kernels.mlp`` (the same layers, with float32 sums in another
        order and a rational tanh: within 2e-5 of the batch's, tested), a batch through numpy."""
        if obs.ndim == 1:
            out = np.empty(self._sizes[-1])
            kernels.mlp(np.ascontiguousarray(obs, dtype=np.float64), self._mean, self._std, self._packed, self._sizes,
                        out)
            return out
        x = np.clip((obs - self.obs_mean) / self.obs_std, -10.0, 10.0).astype(np.float32)
        return forward(list(zip(self.weights, self.biases)), x).astype(np.float64)

    def arrays(self) -> dict[str, np.ndarray]:
        """The policy as the arrays of its .npz (weights and biases as float32)."""
        arrays = {"__kind__": np.array("Policy"), "__meta__": np.array(json.dumps(self.meta)),
                  "obs_mean": self.obs_mean, "obs_std": self.obs_std}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"] = w.astype(np.float32)
            arrays[f"b{i}"] = b.astype(np.float32)
        return arrays

    def save(self, path: str | Path) -> None:
        from gaitpredict.rundir import save_npz

        save_npz(path, **self.arrays())

    @staticmethod
    def check_arrays(path, obs_mean, obs_std, weights, biases) -> None:
        """Raise a one-line GaitError unless the layers chain (observation -> hidden ... -> action)
        and every number is finite (``obs_std`` positive)."""
        shapes = [np.shape(w) for w in weights]
        chain = (np.ndim(obs_mean) == 1 and np.shape(obs_std) == np.shape(obs_mean) and len(weights) > 0
                 and len(weights) == len(biases) and all(len(s) == 2 for s in shapes)
                 and all(np.shape(b) == (s[1],) for s, b in zip(shapes, biases))
                 and shapes[0][0] == np.shape(obs_mean)[0]
                 and all(shapes[i + 1][0] == shapes[i][1] for i in range(len(shapes) - 1)))
        if not chain:
            raise GaitError(f"{path}: policy layers do not chain (observation {np.shape(obs_mean)}, layers {shapes}, "
                            f"biases {[np.shape(b) for b in biases]})")
        if not all(np.isfinite(a).all() for a in (obs_mean, obs_std, *weights, *biases)):
            raise GaitError(f"{path}: policy holds NaN or infinite numbers")
        if not (np.asarray(obs_std) > 0).all():
            raise GaitError(f"{path}: policy observation std must be positive")

    @staticmethod
    def load(path: str | Path) -> NumpyPolicy:
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                if str(z["__kind__"]) != "Policy":
                    raise GaitError(f"{path}: expected a Policy .npz, found {z['__kind__']}")
                n = sum(1 for k in z.files if k.startswith("w"))
                parts = (z["obs_mean"], z["obs_std"], tuple(z[f"w{i}"].astype(np.float32) for i in range(n)),
                         tuple(z[f"b{i}"].astype(np.float32) for i in range(n)))
                meta = json.loads(str(z["__meta__"]))
        except NPZ_ERRORS as exc:
            raise GaitError(f"{path}: cannot read policy .npz ({npz_reason(exc)})") from None
        if not isinstance(meta, dict):
            raise GaitError(f"{path}: policy metadata is not a JSON object")
        NumpyPolicy.check_arrays(path, *parts)
        return NumpyPolicy(*parts, meta)


SHIPPED = Path(__file__).with_name("shipped") / "policy.npz"


def shipped_policy() -> NumpyPolicy:
    """The policy shipped with the package (trained on C0 cycles 1-8)."""
    if not SHIPPED.is_file():
        raise GaitError(f"no shipped policy at {SHIPPED}; train one with: gaitpredict train")
    return NumpyPolicy.load(SHIPPED)
