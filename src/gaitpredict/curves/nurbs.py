"""Periodic, C2-continuous cubic NURBS over gait phase [0, 1).

A curve is a planar rational cubic B-spline in the (phase, value) plane on uniform periodic
knots in its own parameter u. Control point j = (phase position p_j, value v_j, weight w_j);
positions increase within [0, 1) and repeat with period 1, so x(u + 1) = x(u) + 1. With positive
weights and increasing positions the curve's phase is monotone in u (variation diminishing), so
value is a C2 function of phase. Uniform positions p_j = j / K with unit weights give x(u) = u
and reduce the curve to a uniform periodic cubic B-spline of phase.
"""

from __future__ import annotations

import numpy as np

NEWTON_ITERATIONS = 30
NEWTON_TOL = 1e-13


def _basis(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uniform cubic B-spline segment basis (4 x n) and its first and second t-derivatives."""
    t2, t3 = t * t, t * t * t
    b = np.stack([(1 - t) ** 3, 3 * t3 - 6 * t2 + 4, -3 * t3 + 3 * t2 + 3 * t + 1, t3]) / 6
    db = np.stack([-((1 - t) ** 2), 3 * t2 - 4 * t, -3 * t2 + 2 * t + 1, t2]) / 2
    ddb = np.stack([1 - t, 3 * t - 2, -3 * t + 1, t])
    return b, db, ddb


def eval_u(positions: np.ndarray, values: np.ndarray, weights: np.ndarray, u: np.ndarray):
    """Curve point and u-derivatives at parameters ``u`` (n,), any real.

    Returns ``(x, y, dx, dy, ddx, ddy)``, each (n,): phase and value and their first and second
    derivatives with respect to u.
    """
    k = positions.shape[0]
    u = np.asarray(u, dtype=float)
    s = u * k
    seg = np.floor(s)
    t = s - seg
    idx = seg.astype(np.int64)[None, :] - 1 + np.arange(4)[:, None]  # 4 x n unwrapped indices
    wrap, local = np.divmod(idx, k)
    X = positions[local] + wrap
    V = values[local]
    W = weights[local]
    b, db, ddb = _basis(t)
    db, ddb = db * k, ddb * (k * k)
    D, dD, ddD = (W * b).sum(0), (W * db).sum(0), (W * ddb).sum(0)
    out = []
    for P in (X, V):
        A, dA, ddA = (W * b * P).sum(0), (W * db * P).sum(0), (W * ddb * P).sum(0)
        c = A / D
        dc = (dA - dD * c) / D
        ddc = (ddA - 2 * dD * dc - ddD * c) / D
        out.append((c, dc, ddc))
    (x, dx, ddx), (y, dy, ddy) = out
    return x, y, dx, dy, ddx, ddy


def invert_phase(positions: np.ndarray, weights: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Curve parameters u with x(u) = phase (Newton, bracketed by monotonicity)."""
    phase = np.asarray(phase, dtype=float)
    zeros = np.zeros_like(positions)
    # Initial guess: piecewise-linear inverse through the control polygon's Greville-like points.
    k = positions.shape[0]
    grid = np.arange(-k, 2 * k + 1) / k
    xs = eval_u(positions, zeros, weights, grid)[0]
    u = np.interp(phase, xs, grid)
    for _ in range(NEWTON_ITERATIONS):
        x, _, dx, _, _, _ = eval_u(positions, zeros, weights, u)
        step = (x - phase) / dx
        u = u - step
        if np.max(np.abs(step)) < NEWTON_TOL:
            break
    return u


def evaluate(positions: np.ndarray, values: np.ndarray, weights: np.ndarray, phase: np.ndarray):
    """Value and its first and second derivatives with respect to phase, at ``phase`` (n,).

    ``positions``, ``values``, ``weights``: (K,). Returns three (n,) arrays.
    """
    u = invert_phase(positions, weights, phase)
    _, y, dx, dy, ddx, ddy = eval_u(positions, values, weights, u)
    dyp = dy / dx
    ddyp = (ddy * dx - dy * ddx) / dx**3
    return y, dyp, ddyp


def uniform_design(k: int, phase: np.ndarray) -> np.ndarray:
    """Design matrix (n x K) of the uniform periodic cubic B-spline: value = B @ v."""
    return rational_design(np.arange(k) / k, np.ones(k), phase)


def rational_design(positions: np.ndarray, weights: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Design matrix (n x K): values of the curve at ``phase`` are linear in the control values."""
    return design_matrices(positions, weights, phase)[0]


def design_matrices(positions: np.ndarray, weights: np.ndarray, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Design matrices (n x K each) of the value and of its phase derivative at ``phase``: with
    positions and weights fixed, both are linear in the control values (y = B v, dy/dphase = D v)."""
    k = positions.shape[0]
    u = invert_phase(positions, weights, phase)
    s = u * k
    seg = np.floor(s)
    t = s - seg
    idx = seg.astype(np.int64)[None, :] - 1 + np.arange(4)[:, None]
    wrap, local = np.divmod(idx, k)
    b, db, _ = _basis(t)
    W = weights[local]
    wb, wdb = W * b, W * db * k
    den, dden = wb.sum(0), wdb.sum(0)
    value = wb / den
    slope_u = wdb / den - value * (dden / den)
    dx_du = ((positions[local] + wrap) * slope_u).sum(0)
    slope = slope_u / dx_du
    out_v = np.zeros((phase.shape[0], k))
    out_d = np.zeros_like(out_v)
    rows = np.arange(phase.shape[0])
    for r in range(4):
        np.add.at(out_v, (rows, local[r]), value[r])
        np.add.at(out_d, (rows, local[r]), slope[r])
    return out_v, out_d
