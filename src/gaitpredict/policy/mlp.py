"""The trained policy as plain arrays: observation normalisation + MLP, run with numpy.

Prediction needs no torch: ``NumpyPolicy`` is what the simulator calls.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitpredict.errors import GaitError


@dataclass(frozen=True)
class NumpyPolicy:
    """Deterministic policy: action = tanh-free linear head of a tanh MLP on normalised obs."""

    obs_mean: np.ndarray
    obs_std: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    meta: dict

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Action(s) for obs (obs_size,) or (n x obs_size); unclipped. Float32 layers (as trained)."""
        x = np.clip((obs - self.obs_mean) / self.obs_std, -10.0, 10.0).astype(np.float32)
        n = len(self.weights)
        for i in range(n):
            x = x @ self.weights[i] + self.biases[i]
            if i < n - 1:
                x = np.tanh(x)
        return x.astype(np.float64)

    def save(self, path: str | Path) -> None:
        arrays = {"obs_mean": self.obs_mean, "obs_std": self.obs_std}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"] = w.astype(np.float32)
            arrays[f"b{i}"] = b.astype(np.float32)
        np.savez_compressed(Path(path), __kind__=np.array("Policy"), __meta__=np.array(json.dumps(self.meta)),
                            **arrays)

    @staticmethod
    def load(path: str | Path) -> NumpyPolicy:
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                if str(z["__kind__"]) != "Policy":
                    raise GaitError(f"{path}: expected a Policy .npz, found {z['__kind__']}")
                n = sum(1 for k in z.files if k.startswith("w"))
                return NumpyPolicy(z["obs_mean"], z["obs_std"],
                                   tuple(z[f"w{i}"].astype(np.float32) for i in range(n)),
                                   tuple(z[f"b{i}"].astype(np.float32) for i in range(n)),
                                   json.loads(str(z["__meta__"])))
        except (OSError, ValueError, KeyError) as exc:
            raise GaitError(f"{path}: cannot read policy .npz ({exc})") from None


SHIPPED = Path(__file__).with_name("shipped") / "policy.npz"


def shipped_policy() -> NumpyPolicy:
    """The policy shipped with the package (trained on C0 cycles 1-8)."""
    if not SHIPPED.is_file():
        raise GaitError(f"no shipped policy at {SHIPPED}; train one with: gaitpredict train")
    return NumpyPolicy.load(SHIPPED)
