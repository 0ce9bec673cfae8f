"""Objective terms: pure functions of a ``Rollout``, named and weighted in the config.

The paper's objective is ``failure`` (a heavy penalty when the simulation falls or the legs
collide before N gait cycles, graded by how early, so CMA-ES can climb out of failing regions)
plus a pathology term; here that is a ``constraint`` on any coordinate (its peak, minimum or range
in each scored cycle kept at most or at least a limit: the stiff knee's "right-knee flexion at most
20 deg" is ``knee_angle_r`` minimum at least -20). Beyond the paper: ``heading`` keeps the walk
straight, ``speed`` asks for a walking speed, ``grf_symmetry`` for equal loading of both feet,
``effort`` for cheap gaits, and ``flight``, ``grf_peak`` and ``onsets`` for the realism of human walking.

Every term sees the scenario's cycle counts: ``cycles`` (the walk) and ``last`` (the scored cycles,
the last ones of the walk). New terms register in ``TERMS`` without touching the optimiser.

The secondary criterion (``ObjectiveConfig.secondary``) ranks the feasible gaits (objective 0: they
walk and meet every constraint) among themselves: ``preserve`` (how far the walk strays from the
person's own reference on the coordinates nothing constrains; ``preserve_sd`` the same in units of
the person's stride-to-stride variation), ``effort`` and ``change``. The search ranks every
feasible candidate before every infeasible one (``fitness``), so feasibility always comes first.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.config import NON_NEGATIVE, at_least, checked, name_in
from gaitpredict.errors import ConfigError
from gaitpredict.sim import layout
from gaitpredict.sim.rollout import Rollout

#: What a constraint measures in each scored cycle.
MEASURES = ("peak", "minimum", "range")


def failure(r: Rollout, *, cycles: int = 15) -> float:
    """1 - (fraction of the target walk done before failing): 0 on success, 1 for a fall at t=0."""
    if r.success and r.cycles_completed >= cycles:
        return 0.0
    done = r.failure_time_s if r.failure else r.steps * r.dt_s
    return float(1.0 - min(done / (cycles * r.period_s), 1.0)) + (1e-3 if not r.success else 0.0)


def coordinate_series(r: Rollout, coordinate: str) -> np.ndarray:
    """One coordinate over the simulation, deg for angles and m for translations."""
    if coordinate in C.ACTUATED:
        q = r.qpos[:, layout.qpos_index(coordinate)]
    else:
        q = r.coordinates()[:, C.index(coordinate)]
    return q if coordinate in C.TRANSLATIONS else np.degrees(q)


def cycle_measure(r: Rollout, coordinate: str, measure: str) -> np.ndarray:
    """``measure`` (peak, minimum or range) of ``coordinate`` in each completed cycle; with none
    completed, of the whole simulated time (one value; none for an empty run)."""
    q = coordinate_series(r, coordinate)
    parts = [q[a:b + 1] for a, b in r.cycle_bounds()] or ([q] if r.steps else [])
    stat = {"peak": np.max, "minimum": np.min, "range": np.ptp}[measure]
    return np.array([float(stat(p)) for p in parts])


def constraint(r: Rollout, *, coordinate: str, measure: str, bound: str, limit: float, tolerance: float = 0.0,
               last: int = 10) -> float:
    """Mean over the scored cycles of how far ``measure`` of ``coordinate`` lies beyond ``limit``
    (``bound`` "at_most" or "at_least"; deg or m), less ``tolerance``, at least 0. With fewer
    completed cycles the available ones count; with none, the whole simulated time, so failing
    candidates are still ranked by the constraint."""
    values = cycle_measure(r, coordinate, measure)[-int(last):]
    if values.size == 0:
        return 90.0
    beyond = values - limit if bound == "at_most" else limit - values
    return float(np.mean(np.maximum(beyond - tolerance, 0.0)))


def speed(r: Rollout, *, target_m_s: float = 1.3) -> float:
    """|mean forward pelvis speed - target| (m/s) over the simulated time."""
    if r.steps < 2:
        return target_m_s
    v = (r.qpos[-1, 0] - r.qpos[0, 0]) / (r.steps * r.dt_s)
    return float(abs(v - target_m_s))


def heading(r: Rollout, *, tolerance_deg_per_cycle: float = 1.0, last: int = 10) -> float:
    """Turning beyond a tolerance: mean change of walking direction per cycle (deg) over the scored
    cycles, minus ``tolerance_deg_per_cycle``, at least 0. Keeps predictions walking straight, as
    in the gait lab (a 15-cycle walk otherwise may curve away)."""
    yaw = r.cycle_headings_deg(last)
    if yaw.size == 0:
        return 0.0
    return float(max(abs(yaw[-1] - yaw[0]) / (yaw.size - 1) - tolerance_deg_per_cycle, 0.0))


def _scored_grf(r: Rollout, last: int) -> np.ndarray:
    """Vertical GRF (N, right and left) over the scored cycles (all steps when none)."""
    bounds = r.cycle_bounds()[-int(last):]
    return r.grf_vertical_n[bounds[0][0]:bounds[-1][1]] if bounds else r.grf_vertical_n


def flight(r: Rollout, *, threshold_n: float = 20.0, last: int = 10, tolerance_pct: float = 0.5) -> float:
    """Share of the scored cycles with both feet off the ground (%), beyond a tolerance, at least 0
    (human walking has no flight phase; ``sim.realism`` measures it per cycle)."""
    g = _scored_grf(r, last)
    if g.shape[0] == 0:
        return 0.0
    return float(max(100.0 * np.mean(np.all(g <= threshold_n, axis=1)) - tolerance_pct, 0.0))


def grf_peak(r: Rollout, *, body_weight_n: float = 608.2, limit_bw: float = 1.6, last: int = 10) -> float:
    """95th percentile of either foot's vertical GRF over the scored cycles beyond ``limit_bw``
    body weights, at least 0 (landings that hit the ground too hard). The default ``body_weight_n``
    is the built-in subject's (62 kg); another subject's scenario sets its own."""
    g = _scored_grf(r, last)
    if g.shape[0] == 0:
        return 0.0
    return float(max(np.percentile(g.max(axis=1), 95) / body_weight_n - limit_bw, 0.0))


def onsets(r: Rollout, *, threshold_n: float = 20.0, last: int = 10, tolerance: float = 0.0) -> float:
    """Contact onsets beyond one per foot and cycle, mean over the scored cycles and both feet,
    beyond ``tolerance``, at least 0 (a foot that scuffs in swing or bounces makes more than one;
    ``sim.realism`` counts them the same way). 0 with no completed cycle."""
    bounds = r.cycle_bounds()[-int(last):]
    if not bounds:
        return 0.0
    on = r.grf_vertical_n > threshold_n
    extra = [np.sum(on[a:b] & ~on[a - 1:b - 1], axis=0) - 1 for a, b in bounds if a > 0]
    return float(max(np.mean(np.maximum(extra, 0)) - tolerance, 0.0)) if extra else 0.0


def grf_symmetry(r: Rollout, *, tolerance_pct: float = 5.0, last: int = 10) -> float:
    """Mean over the scored cycles of the difference between the feet's peak vertical GRF, in %
    of their mean, beyond a tolerance, at least 0 (0 with no completed cycle)."""
    bounds = r.cycle_bounds()[-int(last):]
    if not bounds:
        return 0.0
    peaks = np.array([r.grf_vertical_n[a:b + 1].max(axis=0) for a, b in bounds])
    asym = 100.0 * np.abs(peaks[:, 0] - peaks[:, 1]) / np.maximum(peaks.mean(axis=1), 1.0)
    return float(max(np.mean(asym) - tolerance_pct, 0.0))


def _deviation(r: Rollout, reference: np.ndarray, exclude: tuple[str, ...], last: int) -> tuple[np.ndarray, list[int]] | None:
    """The mean scored cycle (in its direction of progression, time-normalised) less ``reference``
    (101 x 29) on the joint and pelvis angles not in ``exclude`` (rad), and their columns; None
    without a completed cycle."""
    from gaitpredict.predict.compensation import cycle_coordinates

    n = len(r.cycle_bounds())
    if not n:
        return None
    mean = np.mean([cycle_coordinates(r, i) for i in range(max(n - last, 0), n)], axis=0)
    cols = [j for j, name in enumerate(C.COORDINATES) if name in C.ANGLES and name not in exclude]
    return mean[:, cols] - reference[:, cols], cols


def preserve(r: Rollout, *, reference: np.ndarray, exclude: tuple[str, ...] = (), last: int = 10) -> float:
    """RMS (deg), over the joint and pelvis angles not in ``exclude``, of the mean scored cycle
    against ``reference`` (101 x 29, the person's reference cycle): the paper's "preserve the
    walking pattern". Infinite without a completed cycle."""
    dev = _deviation(r, reference, exclude, last)
    return float("inf") if dev is None else float(np.degrees(np.sqrt(np.mean(dev[0] ** 2))))


#: The smallest stride-to-stride standard deviation (deg) ``preserve_sd`` divides by: an angle the
#: person holds almost still must not make every candidate's tiny deviation there decisive.
VARIATION_FLOOR_DEG = 0.5


def preserve_sd(r: Rollout, *, reference: np.ndarray, variation: np.ndarray, exclude: tuple[str, ...] = (),
                last: int = 10) -> float:
    """``preserve`` in the person's own units: the RMS, over the same angles, of each deviation
    divided by the person's stride-to-stride standard deviation of that angle (``variation``, 29,
    rad: ``compensation.cycle_variation``; at least ``VARIATION_FLOOR_DEG``). A deviation the
    person's own strides never show (a trunk lean of 2 deg against their 0.4) weighs more than one
    within their variation (2 deg of hip rotation against their 5). Infinite without a completed cycle."""
    dev = _deviation(r, reference, exclude, last)
    if dev is None:
        return float("inf")
    sd = np.maximum(np.asarray(variation, dtype=float)[dev[1]], np.radians(VARIATION_FLOOR_DEG))
    return float(np.sqrt(np.mean((dev[0] / sd) ** 2)))


def effort(r: Rollout) -> float:
    """Sum over the joints of the squared joint torque, integrated over time, per metre walked
    forward (N^2 m^2 s / m, in thousands): the usual criterion of predictive simulation."""
    distance = abs(float(r.qpos[-1, 0] - r.qpos[0, 0])) if r.steps else 0.0
    return float(r.torque_sq_sum_nm2_s / max(distance, 0.1) / 1000.0)


def change(r: Rollout, *, moved: np.ndarray | None = None) -> float:
    """RMS over the search's parameters of how far the candidate moved each from where the search
    started (deg for angles, cm for translations, % of the cycle for phase shifts): the smallest
    change to the person's curves that does it. Parameters the walk does not feel cost here, so
    searches with different seeds stop drifting apart along them. 0 without parameters."""
    if moved is None or not len(moved):
        return 0.0
    return float(np.sqrt(np.mean(np.square(moved))))


TERMS = {"failure": failure, "constraint": constraint, "heading": heading, "speed": speed, "flight": flight,
         "grf_peak": grf_peak, "onsets": onsets, "grf_symmetry": grf_symmetry, "effort": effort, "preserve": preserve,
         "preserve_sd": preserve_sd, "change": change}
#: The terms of the secondary criterion (``ObjectiveConfig.secondary``); ``preserve`` is only one.
SECONDARY = ("preserve", "preserve_sd", "effort", "change")
#: The secondary terms that only rank feasible gaits (``effort`` and ``change`` may also be objective terms).
RANKING_ONLY = ("preserve", "preserve_sd")
#: Parameters every term gets from the objective (the walk's and the scored cycles; the reference
#: cycle, the person's stride-to-stride variation and the constrained coordinates, which ``preserve``
#: leaves out; how far the candidate moved each parameter, for ``change``), not from its own.
FROM_OBJECTIVE = ("cycles", "last", "reference", "variation", "exclude", "moved")
#: Parameters that hold names, not numbers.
_TEXT = {"coordinate": C.COORDINATES, "measure": MEASURES, "bound": ("at_most", "at_least")}


@checked(name=name_in(tuple(TERMS), f"a known term ({', '.join(TERMS)})"), weight=NON_NEGATIVE)
@dataclass(frozen=True)
class Term:
    """One weighted objective term; ``params`` are the term function's keyword arguments
    (weight 0: the term is reported, not counted)."""

    name: str
    weight: float
    params: tuple[tuple[str, float | str], ...] = ()

    def __post_init__(self):
        known = [p for p in inspect.signature(TERMS[self.name]).parameters if p != "r" and p not in FROM_OBJECTIVE]
        given = dict(self.params)
        for key, value in self.params:
            if key in FROM_OBJECTIVE:
                raise ConfigError(f"objective term {self.name}: {key} is the objective's (ObjectiveConfig.cycles, "
                                  "scored_cycles), not a term's")
            if key not in known:
                raise ConfigError(f"objective term {self.name}: unknown parameter {key!r}; parameters: "
                                  f"{', '.join(known) or 'none'}")
            if key in _TEXT and value not in _TEXT[key]:
                raise ConfigError(f"objective term {self.name}: {key} expected one of {', '.join(_TEXT[key])}, "
                                  f"found {value!r}")
            if key not in _TEXT and (isinstance(value, str) or not np.isfinite(value)):
                raise ConfigError(f"objective term {self.name}: {key} expected a finite number, found {value!r}")
        missing = [p for p, v in inspect.signature(TERMS[self.name]).parameters.items()
                   if v.default is inspect.Parameter.empty and p != "r" and p not in given and p not in FROM_OBJECTIVE]
        if missing:
            raise ConfigError(f"objective term {self.name}: missing parameter(s) {', '.join(missing)}")

    @property
    def key(self) -> str:
        """The term's name in results: its name, or for a constraint "COORDINATE MEASURE"."""
        p = dict(self.params)
        return f"{p['coordinate']} {p['measure']}" if self.name == "constraint" else self.name


@checked(cycles=at_least(1), scored_cycles=at_least(1))
@dataclass(frozen=True)
class ObjectiveConfig:
    """The weighted terms (defaults: the paper's stiff-knee objective), the cycles to walk and how
    many of the last ones are scored (all of them when fewer are walked)."""

    terms: tuple[Term, ...] = field(default_factory=lambda: (
        Term("failure", 1000.0),
        Term("constraint", 1.0, (("coordinate", "knee_angle_r"), ("measure", "minimum"), ("bound", "at_least"),
                                 ("limit", -20.0), ("tolerance", 1.0))),
        Term("heading", 0.5, (("tolerance_deg_per_cycle", 1.0),)),
    ))
    cycles: int = 15
    scored_cycles: int = 10
    #: The secondary criterion: terms among ``SECONDARY`` (none: the search stops at the first
    #: feasible candidate, as in the paper).
    secondary: tuple[Term, ...] = ()

    def __post_init__(self):
        keys = [t.key for t in self.terms]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ConfigError(f"objective: term(s) {', '.join(twice)} given twice")
        if "failure" not in keys:
            raise ConfigError("objective: the failure term is required (a prediction must walk)")
        ranking = [k for k in keys if k in RANKING_ONLY]
        if ranking:
            raise ConfigError(f"objective: {ranking[0]} ranks feasible gaits; it is a secondary term (objective.secondary)")
        second = [t.name for t in self.secondary]
        if any(n not in SECONDARY for n in second) or len(set(second)) < len(second):
            raise ConfigError(f"objective.secondary: expected each of {', '.join(SECONDARY)} at most once, "
                              f"found {', '.join(second)}")

    @property
    def ranks_feasible(self) -> bool:
        """Whether a secondary criterion ranks the feasible candidates (a weight above 0)."""
        return any(t.weight > 0 for t in self.secondary)

    @property
    def constrained(self) -> tuple[str, ...]:
        """The coordinates a constraint holds (``preserve`` leaves them out)."""
        return tuple(dict.fromkeys(dict(t.params)["coordinate"] for t in self.constraints))

    @property
    def constraints(self) -> tuple[Term, ...]:
        return tuple(t for t in self.terms if t.name == "constraint")


def evaluate_term(r: Rollout, term: Term, cfg: ObjectiveConfig, reference: np.ndarray | None = None,
                  moved: np.ndarray | None = None, variation: np.ndarray | None = None) -> float:
    fn = TERMS[term.name]
    accepted = inspect.signature(fn).parameters
    given = {"cycles": cfg.cycles, "last": cfg.scored_cycles, "reference": reference, "exclude": cfg.constrained,
             "moved": moved, "variation": variation}
    return fn(r, **{k: v for k, v in given.items() if k in accepted}, **dict(term.params))


def score(r: Rollout, cfg: ObjectiveConfig) -> tuple[float, dict[str, float]]:
    """Total objective and each term's unweighted value (by ``Term.key``)."""
    values = {t.key: evaluate_term(r, t, cfg) for t in cfg.terms}
    total = float(sum(t.weight * values[t.key] for t in cfg.terms))
    return total, values


def secondary(r: Rollout, cfg: ObjectiveConfig, reference: np.ndarray, moved: np.ndarray | None = None,
              variation: np.ndarray | None = None) -> tuple[float, dict[str, float]]:
    """The secondary criterion and each of its terms' unweighted values; ``reference``: the
    person's reference cycle (101 x 29, ``compensation.reference_cycle``); ``moved``: how far the
    candidate moved each search parameter from the start (``change``'s units); ``variation``: the
    person's stride-to-stride standard deviations (``compensation.cycle_variation``)."""
    values = {t.key: evaluate_term(r, t, cfg, reference, moved, variation) for t in cfg.secondary}
    return float(sum(t.weight * values[t.key] for t in cfg.secondary if t.weight)), values


def fitness(objective: float, secondary_value: float, ranks_feasible: bool) -> float:
    """What CMA-ES ranks: the objective; with a secondary criterion, a feasible candidate
    (objective 0) scores s / (1 + s) - 1 in [-1, 0) for its secondary value s, so every feasible
    candidate ranks before every infeasible one and the feasible ones by s (CMA-ES uses ranks only)."""
    if not ranks_feasible or objective > 0.0:
        return objective
    s = secondary_value
    return -1.0 if s <= 0.0 else (0.0 if not np.isfinite(s) else s / (1.0 + s) - 1.0)


def secondary_of(fit: float) -> float | None:
    """The secondary value of a feasible candidate's fitness (None for an infeasible one)."""
    return None if fit >= 0.0 else (fit + 1.0) / -fit


def constraint_measures(r: Rollout, cfg: ObjectiveConfig) -> dict[str, float | None]:
    """Each constraint's measure, mean over the scored cycles (deg or m; none without a cycle)."""
    out = {}
    for t in cfg.constraints:
        p = dict(t.params)
        v = cycle_measure(r, p["coordinate"], p["measure"])[-cfg.scored_cycles:] if r.cycle_bounds() else np.zeros(0)
        out[t.key] = float(np.mean(v)) if v.size else None
    return out


def describe(term: Term) -> str:
    """A constraint in words, e.g. "knee_angle_r minimum at least -20 deg"."""
    p = dict(term.params)
    unit = "m" if p["coordinate"] in C.TRANSLATIONS else "deg"
    tol = f" (tolerance {p['tolerance']:g} {unit})" if p.get("tolerance") else ""
    return f"{p['coordinate']} {p['measure']} {p['bound'].replace('_', ' ')} {p['limit']:g} {unit}{tol}"
