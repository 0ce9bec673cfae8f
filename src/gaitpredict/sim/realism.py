"""Realism of a simulated walk: the measures a gait lab would read off the GRF and kinematics.

Per completed gait cycle (right heel strike to the next), a foot is in contact while its vertical
ground force exceeds ``SimConfig.contact_threshold_n``:

- ``flight_pct``: share of the cycle with both feet off the ground (human walking: 0);
- ``double_support_pct``: share with both feet on the ground (human: about 20 %, two periods of ~10 %);
- ``stance_r_pct`` / ``stance_l_pct``: share of the cycle each foot is on the ground (human: ~60 %);
- ``grf_peak_bw`` / ``grf_p95_bw``: peak and 95th percentile of either foot's vertical force, in
  body weights (human: 1.0-1.3 BW, a double hump);
- ``grf_corr_r`` / ``grf_rmse_r_bw`` (and ``_l``): correlation and RMS difference of each foot's vertical
  GRF over the cycle (101 samples, time-normalised) to the measured curve (the right foot's measured
  curve, the left compared half a cycle later);
- ``onsets_r`` / ``onsets_l``: contact onsets of each foot in the cycle (human: 1; more is a bouncing foot);
- ``breaks_r`` / ``breaks_l``: of those extra onsets, the ones that end a contact loss of at most
  ``BREAK_S`` (a loaded foot that loses all contact for one or two physics steps and carries again,
  too brief for a force plate to record, against a foot that leaves the ground);
- ``step_time_asym_pct`` / ``step_length_asym_pct``: 100 |right - left| / mean of the step times and
  lengths (a step ends at a heel strike);
- ``speed_m_s``: pelvis progression over the cycle's duration.

Over the whole walk, ``turn_deg``: the largest change of walking direction (the pelvis heading at
each right heel strike) from the start of the first cycle (a gait-lab walk goes straight; reported
in ``worst``, no limit).

Joint RMS at matched phase compares the mean simulated cycle with the reference curves at the same
phase (per coordinate, deg). ``summary`` aggregates the cycles (worst and mean) and checks the limits
of a human-like walk (``LIMITS``).
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.model import skeleton

SAMPLES = 101
#: Longest contact loss counted as a break rather than a bounce (s).
BREAK_S = 0.005
#: Limits of a human-like walk (worst cycle), as the controller's acceptance test states them.
LIMITS = {"flight_pct": ("max", 0.5), "double_support_pct": ("range", (15.0, 30.0)), "grf_p95_bw": ("max", 1.6),
          "grf_corr_r": ("min", 0.9), "onsets_r": ("max", 1), "onsets_l": ("max", 1),
          "joint_rms_mean_deg": ("max", 3.0), "joint_rms_max_deg": ("max", 6.0)}


@lru_cache(maxsize=8)
def measured_grf_bw(subject: str = "built-in") -> np.ndarray | None:
    """Mean measured right-foot vertical GRF over the subject's cycles (SAMPLES,), body weights;
    None when the subject has none (``data.subjects``)."""
    from gaitpredict.data import subjects

    g = subjects.measured_grf_bw(subject)
    if g is None:
        return None
    out = _resample(g.mean(axis=0))
    out.flags.writeable = False  # cached: shared by every caller
    return out


def _resample(y: np.ndarray) -> np.ndarray:
    x = np.linspace(0.0, 1.0, y.shape[0])
    return np.interp(np.linspace(0.0, 1.0, SAMPLES), x, y)


def body_weight_n(model: mujoco.MjModel) -> float:
    return float(np.sum(model.body_mass) * -model.opt.gravity[1])


def _onsets(contact: np.ndarray, before: bool) -> int:
    """Rising edges of a boolean contact series whose preceding sample was ``before``."""
    prev = np.concatenate([[before], contact[:-1]])
    return int(np.sum(contact & ~prev))


def _breaks(contact: np.ndarray, a: int, b: int, longest: int) -> int:
    """Onsets in steps [a, b) of a boolean contact series that end a loss of at most ``longest`` steps."""
    a = max(a, 1)
    on = np.flatnonzero(contact[a:b] & ~contact[a - 1:b - 1]) + a
    return sum(int(contact[max(k - longest - 1, 0):k].any()) for k in on)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if np.std(a) < 1e-12 or np.std(b) < 1e-12:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def _foot_x(model: mujoco.MjModel, qpos: np.ndarray, steps: list[int]) -> np.ndarray:
    """Heel (calcaneus) positions of both feet in the horizontal plane at the given steps (k x 2 x 2)."""
    data = mujoco.MjData(model)
    ids = [model.body("calcn_r").id, model.body("calcn_l").id]
    out = np.empty((len(steps), 2, 2))
    for k, s in enumerate(steps):
        data.qpos[:] = qpos[s]
        mujoco.mj_kinematics(model, data)
        out[k] = data.xpos[ids][:, [0, 2]]
    return out


def cycle_measures(rollout, *, threshold_n: float = 20.0, model: mujoco.MjModel | None = None,
                   subject: str = "built-in") -> list[dict]:
    """The realism measures of every completed gait cycle of ``rollout`` (module docstring), the
    GRF against ``subject``'s measured one."""
    model = model or skeleton.load_model(skeleton.ModelConfig(subject=subject))
    bw = body_weight_n(model)
    grf = rollout.grf_vertical_n / bw
    contact = rollout.grf_vertical_n > threshold_n
    measured = measured_grf_bw(subject)
    dt = rollout.dt_s
    strikes_l = np.array(rollout.heel_strikes_s["l"])
    rows = []
    for a, b in rollout.cycle_bounds():
        c, g = contact[a:b], grf[a:b]
        both, none = c[:, 0] & c[:, 1], ~c[:, 0] & ~c[:, 1]
        row = {"flight_pct": 100.0 * float(none.mean()), "double_support_pct": 100.0 * float(both.mean()),
               "stance_r_pct": 100.0 * float(c[:, 0].mean()), "stance_l_pct": 100.0 * float(c[:, 1].mean()),
               "grf_peak_bw": float(g.max()), "grf_p95_bw": float(np.percentile(g, 95))}
        prev = contact[a - 1] if a > 0 else np.array([False, True])
        row["onsets_r"], row["onsets_l"] = _onsets(c[:, 0], bool(prev[0])), _onsets(c[:, 1], bool(prev[1]))
        longest = max(int(round(BREAK_S / dt)), 1)
        row["breaks_r"], row["breaks_l"] = (_breaks(contact[:, k], a, b, longest) for k in (0, 1))
        if measured is not None:
            for k, side in enumerate("rl"):
                sim = _resample(g[:, k])
                ref = measured if side == "r" else np.roll(measured, SAMPLES // 2)
                row[f"grf_corr_{side}"] = _corr(sim, ref)
                row[f"grf_rmse_{side}_bw"] = float(np.sqrt(np.mean((sim - ref) ** 2)))
        t0, t1 = (a + 1) * dt, (b + 1) * dt
        left = strikes_l[(strikes_l > t0) & (strikes_l < t1)]
        if left.size:
            tl = float(left[0])
            step_l, step_r = tl - t0, t1 - tl  # step ending at the left / right heel strike
            row["step_time_asym_pct"] = 200.0 * abs(step_r - step_l) / (step_r + step_l)
            kl = int(round(tl / dt)) - 1
            feet = _foot_x(model, rollout.qpos, [a, kl, b])
            heading = feet[2, 0] - feet[0, 0]
            heading = heading / max(np.linalg.norm(heading), 1e-9)
            len_l = float(np.dot(feet[1, 1] - feet[1, 0], heading))  # left ahead of right at left strike
            len_r = float(np.dot(feet[2, 0] - feet[2, 1], heading))
            row["step_length_asym_pct"] = 200.0 * abs(len_r - len_l) / max(abs(len_r + len_l), 1e-9)
        span = rollout.qpos[b, [0, 2]] - rollout.qpos[a, [0, 2]]
        row["speed_m_s"] = float(np.linalg.norm(span) / ((b - a) * dt))
        rows.append(row)
    return rows


def mean_cycle(rollout, skip: int = 0) -> np.ndarray | None:
    """Mean simulated cycle of the actuated joints, (SAMPLES x 23) rad, time-normalised per cycle,
    over the completed cycles after the first ``skip``; None without any."""
    bounds = rollout.cycle_bounds()[skip:]
    if not bounds:
        return None
    grid = np.linspace(0.0, 1.0, SAMPLES)
    out = []
    for a, b in bounds:
        q = rollout.qpos[a:b + 1, 7:]
        x = np.linspace(0.0, 1.0, q.shape[0])
        out.append(np.stack([np.interp(grid, x, q[:, j]) for j in range(q.shape[1])], axis=1))
    return np.mean(out, axis=0)


def joint_rms_deg(rollout, curves, skip: int = 0) -> dict[str, float] | None:
    """Per actuated coordinate, RMS (deg) of the mean simulated cycle against the reference curve at
    matched phase (phase 0 = right heel strike in both)."""
    sim = mean_cycle(rollout, skip)
    if sim is None:
        return None
    ref = curves.targets(np.linspace(0.0, 1.0, SAMPLES))[:, 6:]
    err = np.degrees(np.sqrt(np.mean((sim - ref) ** 2, axis=0)))
    return {name: float(e) for name, e in zip(C.ACTUATED, err)}


def turn_deg(rollout) -> float | None:
    """Largest change of walking direction (deg) at any right heel strike of the walk from the
    start of its first cycle; None without a completed cycle."""
    yaw = rollout.cycle_headings_deg()
    return None if yaw.size == 0 else float(np.abs(yaw - yaw[0]).max())


def summary(rollout, curves=None, *, threshold_n: float = 20.0, skip: int = 2, model=None,
            subject: str = "built-in") -> dict:
    """Per-cycle measures (after the first ``skip`` cycles, the start's transient), their worst
    and mean, the joint RMS at matched phase and whether every limit of ``LIMITS`` holds."""
    rows = cycle_measures(rollout, threshold_n=threshold_n, model=model, subject=subject)[skip:]
    out: dict = {"cycles": [{k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()} for r in rows]}
    if not rows:
        out["human_like"] = False
        return out
    keys = rows[0].keys()
    out["mean"] = {k: round(float(np.mean([r[k] for r in rows if k in r])), 4) for k in keys}
    worst = {}
    for k in keys:
        vals = [r[k] for r in rows if k in r]
        kind = LIMITS.get(k, ("max",))[0]
        if kind == "min":
            worst[k] = float(np.min(vals))
        elif kind == "range":
            worst[k] = [float(np.min(vals)), float(np.max(vals))]
        else:
            worst[k] = float(np.max(vals))
    if curves is not None:
        rms = joint_rms_deg(rollout, curves, skip)
        out["joint_rms_deg"] = {k: round(v, 3) for k, v in rms.items()}
        worst["joint_rms_mean_deg"] = float(np.mean(list(rms.values())))
        worst["joint_rms_max_deg"] = float(np.max(list(rms.values())))
    turn = turn_deg(rollout)
    if turn is not None:
        worst["turn_deg"] = turn
    out["worst"] = {k: ([round(x, 4) for x in v] if isinstance(v, list) else round(v, 4)) for k, v in worst.items()}
    checks = {}
    for k, (kind, lim) in LIMITS.items():
        if k not in worst:
            continue
        v = worst[k]
        checks[k] = bool(v[0] >= lim[0] and v[1] <= lim[1]) if kind == "range" else (
            bool(v >= lim) if kind == "min" else bool(v <= lim))
    out["checks"] = checks
    out["human_like"] = all(checks.values())
    return out
