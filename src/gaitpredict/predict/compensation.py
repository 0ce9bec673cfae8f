"""What emerged: per coordinate, how the predicted gait differs from the C0 reference cycle."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gaitpredict import coordinates as C
from gaitpredict.model import skeleton

#: Samples of a resampled gait cycle (0..100 % inclusive).
CYCLE_SAMPLES = 101


def walking_frame(qpos: np.ndarray) -> np.ndarray:
    """qpos rows (n x 30) turned about the vertical through the first row's pelvis so that they
    progress along +x, as a gait lab reports a walk in its direction of progression: pelvis
    angles and lateral position then mean the same whichever way the simulated walk heads."""
    d = qpos[-1, [0, 2]] - qpos[0, [0, 2]]
    yaw = float(np.arctan2(-d[1], d[0]))  # as ``rollout.heading_yaw``: about y, 0 along +x
    if yaw == 0.0:
        return qpos
    turn = Rotation.from_euler("y", -yaw)
    out = qpos.copy()
    out[:, 0:3] = qpos[0, 0:3] + turn.apply(qpos[:, 0:3] - qpos[0, 0:3])
    quat = (turn * Rotation.from_quat(qpos[:, [4, 5, 6, 3]])).as_quat()  # scipy: x, y, z, w
    out[:, 3], out[:, 4:7] = quat[:, 3], quat[:, 0:3]
    return out


def cycle_coordinates(rollout, index: int) -> np.ndarray | None:
    """Coordinates (101 x 29, rad / m) of completed gait cycle ``index`` (0-based) of a Rollout in
    its direction of progression (``walking_frame``), resampled over 0..100 %; pelvis_tx relative
    to the cycle's start. None if not completed."""
    bounds = rollout.cycle_bounds()
    if index >= len(bounds):
        return None
    a, b = bounds[index]
    q = skeleton.coordinates_from_qpos(walking_frame(rollout.qpos[a:b + 1]))
    q[:, 2] = np.unwrap(q[:, 2])
    s = np.linspace(0.0, 1.0, q.shape[0])
    grid = np.linspace(0.0, 1.0, CYCLE_SAMPLES)
    out = np.stack([np.interp(grid, s, q[:, j]) for j in range(q.shape[1])], axis=1)
    out[:, [3, 5]] -= out[0, [3, 5]]
    return out


def gait_cycle_samples(cycle) -> np.ndarray:
    """A ``GaitCycle`` as (101 x 29) over 0..100 % (periodic wrap), pelvis_tx and pelvis_tz from 0."""
    n = cycle.values.shape[0]
    ext = np.concatenate([cycle.values, cycle.values[:1]])
    s = np.arange(n + 1) / n
    grid = np.linspace(0.0, 1.0, CYCLE_SAMPLES)
    out = np.stack([np.interp(grid, s, ext[:, j]) for j in range(ext.shape[1])], axis=1)
    out[:, 3] = cycle.stride_length_m * grid + out[:, 3] - out[0, 3]
    out[:, 5] -= out[0, 5]
    return out


def reference_cycle(curves) -> np.ndarray:
    """The reference CurveSet as (101 x 29) over one cycle, pelvis_tx and pelvis_tz from 0."""
    q = curves.targets(np.linspace(0.0, 1.0, CYCLE_SAMPLES))
    q[:, [3, 5]] -= q[0, [3, 5]]
    return q


def cycle_variation(cycles) -> np.ndarray:
    """The person's stride-to-stride variation (29, rad / m): per coordinate, the standard deviation
    across their cycles (CurveSets) at each % of the cycle, averaged over the cycle; zeros for one cycle."""
    return np.stack([reference_cycle(c) for c in cycles]).std(axis=0).mean(axis=0)


def compensations(predicted: np.ndarray, reference: np.ndarray) -> list[dict]:
    """Rows per coordinate: range, peak (max) and mean of reference and prediction (deg, or m)."""
    rows = []
    for j, name in enumerate(C.COORDINATES):
        if name == "pelvis_tx":
            continue
        scale = 1.0 if name in C.TRANSLATIONS else 180.0 / np.pi
        p, r = predicted[:, j] * scale, reference[:, j] * scale
        rows.append({"coordinate": name, "unit": "m" if name in C.TRANSLATIONS else "deg",
                     "range_ref": float(np.ptp(r)), "range_pred": float(np.ptp(p)),
                     "peak_ref": float(r.max()), "peak_pred": float(p.max()),
                     "min_ref": float(r.min()), "min_pred": float(p.min()),
                     "mean_ref": float(r.mean()), "mean_pred": float(p.mean()),
                     "range_change": float(np.ptp(p) - np.ptp(r)), "mean_change": float(p.mean() - r.mean())})
    return rows
