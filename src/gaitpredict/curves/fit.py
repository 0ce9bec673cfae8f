"""Fitting a periodic NURBS to a sampled cycle: least squares, then optimal control-point placement.

Placement (Bonis et al.): CMA-ES over the control points' phase positions and weights minimising
a weighted cost of (a) the sum of normalised squared residuals at every frame, (b) the minimum
distance between consecutive control points, (c) the mean weight, (d) the minimum weight. For a
given placement the curve is linear in the control values, so the values are solved exactly by
least squares inside each evaluation (variable projection): CMA-ES searches 2K + 1 dimensions, not 3K.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cma
import numpy as np

from gaitpredict.config import FRACTION, NON_NEGATIVE, POSITIVE, at_least, between, checked
from gaitpredict.curves import nurbs
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.data.artefacts import GaitCycle


@checked(n_control=at_least(4), w_residual=POSITIVE, w_spacing=NON_NEGATIVE, min_gap_fraction=FRACTION,
         w_mean_weight=NON_NEGATIVE, w_min_weight=NON_NEGATIVE, min_weight=between(0.0, 1.0, low_open=True),
         sigma0=POSITIVE, max_evaluations=at_least(1), seed=at_least(0))
@dataclass(frozen=True)
class FitConfig:
    """Weights and budget of the placement search."""

    n_control: int = 8
    #: (a) residual term: sum over frames of ((data - curve) / coordinate range)^2.
    w_residual: float = 1.0
    #: (b) penalty when the smallest gap between consecutive control points falls below
    #: ``min_gap_fraction`` of the uniform gap 1/K (keeps points apart, so offsets stay local).
    w_spacing: float = 1e-4
    min_gap_fraction: float = 0.3
    #: (c) (mean weight - 1)^2: NURBS are invariant to scaling all weights; this pins the scale.
    w_mean_weight: float = 1e-4
    #: (d) penalty when the smallest weight falls below ``min_weight`` (near-zero weights make the
    #: curve ignore a control point, and its offset would do nothing).
    w_min_weight: float = 1e-4
    min_weight: float = 0.3
    sigma0: float = 0.1
    max_evaluations: int = 1500
    seed: int = 1


@dataclass(frozen=True)
class CurveFit:
    positions: np.ndarray
    values: np.ndarray
    weights: np.ndarray
    cost: float
    evaluations: int
    seconds: float


def least_squares_uniform(phase: np.ndarray, y: np.ndarray, k: int) -> np.ndarray:
    """Control values of the uniform periodic cubic B-spline with K points fitting y(phase)."""
    return np.linalg.lstsq(nurbs.uniform_design(k, phase), y, rcond=None)[0]


def _unpack(z: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    offset = z[0] / k
    gaps = np.exp(z[1:k + 1] - np.max(z[1:k + 1]))
    gaps = gaps / gaps.sum()
    positions = offset + np.concatenate([[0.0], np.cumsum(gaps[:-1])])
    weights = np.exp(z[k + 1:])
    return positions, weights


def placement_cost(positions, weights, phase, y, cfg: FitConfig) -> tuple[float, np.ndarray, dict[str, float]]:
    """Cost of a placement, with the values solved by least squares; returns (cost, values, terms)."""
    k = positions.shape[0]
    with np.errstate(all="ignore"):
        B = nurbs.rational_design(positions, weights, phase)
    if not np.all(np.isfinite(B)):  # a degenerate placement (e.g. coincident points): reject it
        return float("inf"), np.zeros(k), {"residual": float("inf")}
    values = np.linalg.lstsq(B, y, rcond=None)[0]
    scale = max(float(np.ptp(y)), 1e-9)
    residual = float(np.sum(((B @ values - y) / scale) ** 2))
    gaps = np.diff(np.concatenate([positions, [positions[0] + 1.0]]))
    min_gap_target = cfg.min_gap_fraction / k
    terms = {
        "residual": residual,
        "spacing": max(0.0, (min_gap_target - float(gaps.min())) / min_gap_target),
        "mean_weight": (float(np.mean(weights)) - 1.0) ** 2,
        "min_weight": max(0.0, (cfg.min_weight - float(weights.min())) / cfg.min_weight),
    }
    cost = (cfg.w_residual * terms["residual"] + cfg.w_spacing * terms["spacing"]
            + cfg.w_mean_weight * terms["mean_weight"] + cfg.w_min_weight * terms["min_weight"])
    return cost, values, terms


def fit_curve(phase: np.ndarray, y: np.ndarray, cfg: FitConfig = FitConfig()) -> CurveFit:
    """Optimal placement of K control points for one sampled periodic coordinate.

    Starts from the least-squares uniform fit (uniform positions, unit weights); deterministic
    for ``cfg.seed``. pycma writes no files.
    """
    k = cfg.n_control
    t0 = time.perf_counter()
    z0 = np.zeros(2 * k + 1)
    best = (placement_cost(*_unpack(z0, k), phase, y, cfg)[0], z0)
    es = cma.CMAEvolutionStrategy(z0, cfg.sigma0, {
        "seed": cfg.seed, "maxfevals": cfg.max_evaluations, "verbose": -9, "verb_disp": 0,
        "verb_log": 0, "verb_filenameprefix": "", "tolfun": 1e-14, "tolx": 1e-10,
    })
    evals = 1
    while not es.stop():
        zs = es.ask()
        costs = [placement_cost(*_unpack(np.asarray(z), k), phase, y, cfg)[0] for z in zs]
        evals += len(zs)
        es.tell(zs, costs)
        i = int(np.argmin(costs))
        if costs[i] < best[0]:
            best = (costs[i], np.asarray(zs[i]))
    positions, weights = _unpack(best[1], k)
    cost, values, _ = placement_cost(positions, weights, phase, y, cfg)
    return CurveFit(positions, values, weights, cost, evals, time.perf_counter() - t0)


def fit_cycle(cycle: GaitCycle, cfg: FitConfig = FitConfig(), *, optimise: bool = True) -> CurveSet:
    """A ``CurveSet`` for every coordinate of a cycle (``optimise=False``: plain uniform LSQ)."""
    k = cfg.n_control
    n = len(cycle.info.coordinate_names)
    P, V, W = np.zeros((n, k)), np.zeros((n, k)), np.ones((n, k))
    phase = cycle.phase
    for j in range(n):
        y = cycle.values[:, j]
        if optimise:
            f = fit_curve(phase, y, cfg)
            P[j], V[j], W[j] = f.positions, f.values, f.weights
        else:
            P[j] = np.arange(k) / k
            V[j] = least_squares_uniform(phase, y, k)
    return CurveSet(cycle.info.trial, cycle.info.coordinate_names, P, V, W, cycle.stride_time_s,
                    cycle.stride_length_m)


def max_abs_error(curves: CurveSet, cycle: GaitCycle) -> np.ndarray:
    """Worst absolute error per coordinate (rad or m) of the curves at the cycle's samples."""
    q, _ = curves.evaluate(cycle.phase)
    data = cycle.values.copy()
    j = cycle.info.coordinate_names.index("pelvis_tx")
    data[:, j] += cycle.stride_length_m * cycle.phase
    return np.max(np.abs(q - data), axis=0)


def build_library(cycles: list[GaitCycle], out_dir, cfg: FitConfig = FitConfig(), *, progress=None) -> list[CurveSet]:
    """Ground-align every cycle to the skeleton, fit it (optimal placement) and save
    ``<trial>.npz`` files into ``out_dir``."""
    from pathlib import Path

    from gaitpredict.model.calibrate import ground_aligned

    cycles = [ground_aligned(c) for c in cycles]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if all(c.grf_vertical_bw.size for c in cycles):
        # Measured right-foot vertical GRF (body weights) per cycle, for the report's GRF plot.
        np.savez_compressed(out / "grf_vertical_bw.npz", grf=np.array([c.grf_vertical_bw for c in cycles]),
                            trials=np.array([c.info.trial for c in cycles]))
    import multiprocessing as mp
    import os

    sets = []
    with mp.get_context("spawn").Pool(os.cpu_count() or 1) as pool:
        for c, s in zip(cycles, pool.imap(_fit_one, [(c, cfg) for c in cycles])):
            s.save(out / f"{c.info.trial}.npz")
            sets.append(s)
            if progress:
                progress(c, s)
    return sets


def _fit_one(args) -> CurveSet:
    cycle, cfg = args
    return fit_cycle(cycle, cfg)
