"""Objective terms: pure functions of a ``Rollout``, named and weighted in the config.

The paper's objective is ``failure`` (a heavy penalty when the simulation falls or the legs
collide before N gait cycles, graded by how early, so CMA-ES can climb out of failing regions)
plus a pathology term, here ``knee_peak`` (right-knee peak flexion above the brace's limit,
averaged over the last 10 cycles). Beyond the paper, ``heading`` keeps the walk straight, and
``flight`` and ``grf_peak`` (optional) ask for the realism of human walking.
New terms register in ``TERMS`` without touching the optimiser.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.config import NON_NEGATIVE, Rule, at_least, checked
from gaitpredict.errors import ConfigError
from gaitpredict.sim.simulator import Rollout, heading_yaw


@checked(name=Rule("a known term (objective.TERMS: failure, knee_peak, heading, joint_range, speed)",
                   lambda n: n in TERMS), weight=NON_NEGATIVE)
@dataclass(frozen=True)
class Term:
    """One weighted objective term; ``params`` are the term function's keyword arguments
    (weight 0: the term is reported, not counted)."""

    name: str
    weight: float
    params: tuple[tuple[str, float], ...] = ()


def failure(r: Rollout, *, cycles: float = 15.0) -> float:
    """1 - (fraction of the target walk done before failing): 0 on success, 1 for a fall at t=0."""
    if r.success and r.cycles_completed >= cycles:
        return 0.0
    done = r.failure_time_s if r.failure else r.steps * r.dt_s
    return float(1.0 - min(done / (cycles * r.period_s), 1.0)) + (1e-3 if not r.success else 0.0)


def knee_peak(r: Rollout, *, target_deg: float = 20.0, last: float = 10.0, side_r: float = 1.0) -> float:
    """Mean over the last ``last`` completed cycles of max(0, peak knee flexion - target), deg.

    With fewer completed cycles the available ones are used; with none, the peak flexion of the
    whole simulated time stands in, so failing candidates are still ranked by their knee."""
    side = "r" if side_r else "l"
    peaks = r.peak_knee_flexion_deg(side)
    if peaks.size == 0:
        j = 7 + C.ACTUATED.index(f"knee_angle_{side}")
        peaks = np.array([np.degrees(-r.qpos[:, j].min())]) if r.steps else np.array([90.0])
    tail = peaks[-int(last):]
    return float(np.mean(np.maximum(tail - target_deg, 0.0)))


def joint_range(r: Rollout, *, coordinate_index: float, low_deg: float, high_deg: float) -> float:
    """Mean excursion (deg) of a coordinate outside [low, high] over the simulated time."""
    j = 7 + int(coordinate_index) - 6
    q = np.degrees(r.qpos[:, j])
    return float(np.mean(np.maximum(q - high_deg, 0) + np.maximum(low_deg - q, 0))) if r.steps else 0.0


def speed(r: Rollout, *, target_m_s: float = 1.3) -> float:
    """|mean forward pelvis speed - target| (m/s) over the simulated time."""
    if r.steps < 2:
        return target_m_s
    v = (r.qpos[-1, 0] - r.qpos[0, 0]) / (r.steps * r.dt_s)
    return float(abs(v - target_m_s))


def heading(r: Rollout, *, tolerance_deg_per_cycle: float = 1.0, last: float = 10.0) -> float:
    """Turning beyond a tolerance: mean change of walking direction per cycle (deg) over the last
    ``last`` completed cycles, minus ``tolerance_deg_per_cycle``, at least 0. Keeps predictions
    walking straight, as in the gait lab (a 15-cycle walk otherwise may curve away)."""
    bounds = r.cycle_bounds()[-int(last):]
    if not bounds:
        return 0.0
    yaw = np.degrees(np.unwrap(heading_yaw(r.qpos[[bounds[0][0]] + [b for _, b in bounds]])))
    return float(max(abs(yaw[-1] - yaw[0]) / len(bounds) - tolerance_deg_per_cycle, 0.0))


def _last_cycles_grf(r: Rollout, last: float) -> np.ndarray:
    """Vertical GRF (N, right and left) over the last ``last`` completed cycles (all steps when none)."""
    bounds = r.cycle_bounds()[-int(last):]
    return r.grf_vertical_n[bounds[0][0]:bounds[-1][1]] if bounds else r.grf_vertical_n


def flight(r: Rollout, *, threshold_n: float = 20.0, last: float = 10.0, tolerance_pct: float = 0.5) -> float:
    """Share of the last ``last`` cycles with both feet off the ground (%), beyond a tolerance, at
    least 0 (human walking has no flight phase; ``sim.realism`` measures it per cycle)."""
    g = _last_cycles_grf(r, last)
    if g.shape[0] == 0:
        return 0.0
    return float(max(100.0 * np.mean(np.all(g <= threshold_n, axis=1)) - tolerance_pct, 0.0))


def grf_peak(r: Rollout, *, body_weight_n: float = 608.2, limit_bw: float = 1.6, last: float = 10.0) -> float:
    """95th percentile of either foot's vertical GRF over the last ``last`` cycles beyond
    ``limit_bw`` body weights, at least 0 (landings that hit the ground too hard). The default
    ``body_weight_n`` is the built-in subject's (62 kg); another subject's scenario sets its own."""
    g = _last_cycles_grf(r, last)
    if g.shape[0] == 0:
        return 0.0
    return float(max(np.percentile(g.max(axis=1), 95) / body_weight_n - limit_bw, 0.0))


TERMS = {"failure": failure, "knee_peak": knee_peak, "heading": heading, "joint_range": joint_range, "speed": speed,
         "flight": flight, "grf_peak": grf_peak}


#: Term parameters that count gait cycles: at least one.
_CYCLE_COUNTS = ("cycles", "last")


@checked(cycles=at_least(1))
@dataclass(frozen=True)
class ObjectiveConfig:
    """The weighted terms (defaults: the paper's stiff-knee objective)."""

    terms: tuple[Term, ...] = field(default_factory=lambda: (
        Term("failure", 1000.0, (("cycles", 15.0),)),
        Term("knee_peak", 1.0, (("target_deg", 20.0), ("last", 10.0))),
        Term("heading", 0.5, (("tolerance_deg_per_cycle", 1.0), ("last", 10.0))),
    ))
    cycles: int = 15

    def __post_init__(self):
        for t in self.terms:
            if t.name not in TERMS:
                raise ConfigError(f"objective: unknown term {t.name!r}; terms: {', '.join(TERMS)}")
            known = [p for p in inspect.signature(TERMS[t.name]).parameters if p != "r"]
            for key, value in t.params:
                if key not in known:
                    raise ConfigError(f"objective term {t.name}: unknown parameter {key!r}; parameters: {', '.join(known)}")
                if key in _CYCLE_COUNTS and value < 1:
                    raise ConfigError(f"objective term {t.name}: {key} expected at least 1, found {value!r}")


def score(r: Rollout, cfg: ObjectiveConfig) -> tuple[float, dict[str, float]]:
    """Total objective and each term's unweighted value."""
    values = {t.name: TERMS[t.name](r, **dict(t.params)) for t in cfg.terms}
    total = float(sum(t.weight * values[t.name] for t in cfg.terms))
    return total, values


def knee_target_deg(cfg: ObjectiveConfig) -> float:
    for t in cfg.terms:
        if t.name == "knee_peak":
            return float(dict(t.params).get("target_deg", 20.0))
    return 20.0
