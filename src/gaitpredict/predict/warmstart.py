"""Warm start: a search that begins where a finished one ended.

A finished search leaves ``search_final.npz`` (``save_final``): its best vector, its step size and
each parameter's standard deviation, in the normalised space of its modification space. A new run
of the same modification space (same parameter labels; the bounds may differ) starts pycma from
that best vector, with that step size (within a floor and the new run's ``sigma0``) and those
per-parameter scales (pycma's ``CMA_stds``); the best vector itself is the first candidate of the
first generation, so the new search is never worse than its source under the new condition.
Correlations are not carried over: pycma has no public way to start from a full covariance.

The warm start is saved in the new run's directory (``warm_start.npz``), so a killed warm-started
run resumes to the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cma
import numpy as np

from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason
from gaitpredict.rundir import save_npz

FINAL_FILE, WARM_FILE = "search_final.npz", "warm_start.npz"
#: The smallest step size a warm start begins with (normalised space): a converged source's step
#: size would leave the new search no room to move.
SIGMA_FLOOR = 0.03


@dataclass(frozen=True)
class WarmStart:
    """Where a search starts: ``x0`` (n, normalised to [0, 1]), ``sigma0`` and ``stds`` (n, multipliers
    of ``sigma0`` per parameter); ``source`` names the run it came from."""

    x0: np.ndarray
    sigma0: float
    stds: np.ndarray
    source: str = ""

    def strategy(self, opts: dict) -> cma.CMAEvolutionStrategy:
        """A pycma search from here; its first candidate is ``x0`` itself."""
        es = cma.CMAEvolutionStrategy(np.clip(self.x0, 0.0, 1.0), self.sigma0, dict(opts, CMA_stds=self.stds))
        es.inject([np.clip(self.x0, 0.0, 1.0)], force=True)
        return es

    def save(self, run_dir: Path) -> WarmStart:
        save_npz(Path(run_dir) / WARM_FILE, compressed=False, x0=self.x0, sigma0=np.array(self.sigma0),
                 stds=self.stds, source=np.array(self.source))
        return self


def load(run_dir: Path) -> WarmStart | None:
    """The warm start saved in ``run_dir`` (None when the run started cold)."""
    path = Path(run_dir) / WARM_FILE
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            ws = WarmStart(z["x0"].astype(float), float(z["sigma0"]), z["stds"].astype(float), str(z["source"]))
    except NPZ_ERRORS as exc:
        raise GaitError(f"{path}: damaged or not a warm start ({npz_reason(exc)})") from None
    if ws.x0.ndim != 1 or ws.stds.shape != ws.x0.shape or not (np.isfinite(ws.x0).all() and np.isfinite(ws.stds).all()):
        raise GaitError(f"{path}: x0 and stds of one length expected")
    return ws


def save_final(run_dir: Path, es: cma.CMAEvolutionStrategy, best_x: np.ndarray, labels: list[str],
               lo: np.ndarray, hi: np.ndarray) -> Path:
    """Record where a search ended (normalised space; ``lo``/``hi``: its physical bounds)."""
    return save_npz(Path(run_dir) / FINAL_FILE, compressed=False, best_x=np.asarray(best_x, float),
                    sigma=np.array(float(es.sigma)), stds=np.asarray(es.stds, float) / float(es.sigma),
                    labels=np.array(labels), lo=np.asarray(lo, float), hi=np.asarray(hi, float))


def from_run(source_dir: Path, labels: list[str], lo: np.ndarray, hi: np.ndarray, *, sigma_max: float) -> WarmStart:
    """A warm start for a space (``labels``, physical bounds ``lo``/``hi``) from a finished run's
    ``search_final.npz``; a one-line GaitError when the spaces differ."""
    path = Path(source_dir) / FINAL_FILE
    if not path.is_file():
        raise GaitError(f"{source_dir}: no {FINAL_FILE} (the run has not finished a search)")
    try:
        with np.load(path, allow_pickle=False) as z:
            best, sigma, stds = z["best_x"].astype(float), float(z["sigma"]), z["stds"].astype(float)
            old_labels, old_lo, old_hi = [str(s) for s in z["labels"]], z["lo"].astype(float), z["hi"].astype(float)
    except NPZ_ERRORS as exc:
        raise GaitError(f"{path}: damaged ({npz_reason(exc)})") from None
    if old_labels != list(labels):
        raise GaitError(f"{source_dir}: searched another modification space ({len(old_labels)} parameters, "
                        f"this run {len(labels)}); cannot warm-start from it")
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    physical = old_lo + best * (old_hi - old_lo)
    scale = (old_hi - old_lo) / (hi - lo)  # a normalised step of the old space in the new one
    return WarmStart(np.clip((physical - lo) / (hi - lo), 0.0, 1.0), float(np.clip(sigma, SIGMA_FLOOR, sigma_max)),
                     stds * scale, str(Path(source_dir).name))
