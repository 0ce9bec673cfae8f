"""The scenario file: what a prediction asks, as data (docs/scenarios.md documents every key).

A scenario names the reference gait, the subject and the policy; its ``[condition]`` is what is
applied to the body in the simulation (``sim.condition.ConditionConfig``); its ``[objective]`` the
named terms the search minimises; its ``[search]`` the modification space and the search's
budget. ``compile`` turns it into the ``PredictConfig`` a run executes.

One source of truth: every stop or lock of the condition sets a constraint of the objective (a
knee stop at -20 deg: ``knee_angle_r`` minimum at least -20 over the scored cycles), unless the
file gives its own constraint for that coordinate and measure, or ``device_constraints = false``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from gaitpredict import coordinates as C
from gaitpredict.config import NON_NEGATIVE, POSITIVE, Rule, at_least, between, checked, name_in, one_of
from gaitpredict.curves.modification import CoordinateBounds, ModificationSpace
from gaitpredict.errors import ConfigError
from gaitpredict.model import skeleton
from gaitpredict.predict import objective as O
from gaitpredict.predict.evaluate import ScenarioConfig, policy_digest, resolve_policy
from gaitpredict.predict.run import PredictConfig
from gaitpredict.sim.condition import ConditionConfig
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.realism import body_weight_n

_COORDINATE = name_in(C.COORDINATES, "a coordinate of the model")
_TEXT = Rule("a non-empty text", lambda s: s.strip() != "")
#: A scenario's name names its run directories: letters, digits, "_" and "-" only.
NAME = Rule("a name of letters, digits, '_' and '-'", lambda s: s != "" and s.replace("_", "").replace("-", "").isalnum()
            and s.isascii())


@checked(coordinate=_COORDINATE, measure=one_of(*O.MEASURES), tolerance=NON_NEGATIVE, weight=NON_NEGATIVE)
@dataclass(frozen=True)
class Constraint:
    """``measure`` of ``coordinate`` in every scored cycle is ``at_most`` or ``at_least`` a limit
    (deg for angles, m for translations; exactly one of the two), within ``tolerance``."""

    coordinate: str
    measure: str
    at_most: float | None = None
    at_least: float | None = None
    tolerance: float = 0.0
    weight: float = 1.0

    def __post_init__(self):
        if (self.at_most is None) == (self.at_least is None):
            raise ConfigError(f"constraint on {self.coordinate}: expected exactly one of at_most and at_least")

    def term(self) -> O.Term:
        bound, limit = ("at_most", self.at_most) if self.at_most is not None else ("at_least", self.at_least)
        params = [("coordinate", self.coordinate), ("measure", self.measure), ("bound", bound), ("limit", float(limit))]
        if self.tolerance:
            params.append(("tolerance", float(self.tolerance)))
        return O.Term("constraint", self.weight, tuple(params))


@checked(weight=NON_NEGATIVE, tolerance_deg_per_cycle=NON_NEGATIVE)
@dataclass(frozen=True)
class Heading:
    """Keep walking straight: turning beyond a tolerance (deg per cycle)."""

    weight: float = 0.5
    tolerance_deg_per_cycle: float = 1.0


@checked(weight=NON_NEGATIVE)
@dataclass(frozen=True)
class Speed:
    """Walk at ``condition.speed_m_s``: |mean speed - target| (m/s); scored only with a target."""

    weight: float = 10.0


@checked(weight=NON_NEGATIVE, tolerance_pct=NON_NEGATIVE)
@dataclass(frozen=True)
class GrfSymmetry:
    """Equal peak vertical GRF under both feet: their difference (% of their mean) beyond a tolerance."""

    weight: float = 0.0
    tolerance_pct: float = 5.0


@checked(preserve=NON_NEGATIVE, preserve_sd=NON_NEGATIVE, effort=NON_NEGATIVE, change=NON_NEGATIVE)
@dataclass(frozen=True)
class Secondary:
    """Which feasible gait is the prediction (objective 0: it walks and meets every constraint): the
    weights of the secondary criterion's terms (all 0: the first feasible candidate, as in the paper).
    ``preserve``: RMS (deg) of the mean scored cycle against the reference cycle over the angles no
    constraint holds; ``preserve_sd``: the same deviations in units of the person's stride-to-stride
    standard deviation of each angle (at least 0.5 deg); ``effort``: squared joint torques
    integrated over time per metre walked (thousands of N^2 m^2 s / m); ``change``: RMS of the
    search's parameters' moves from its start (deg; cm for translations)."""

    preserve: float = 0.0
    preserve_sd: float = 0.0
    effort: float = 0.0
    change: float = 0.0


@checked(weight=NON_NEGATIVE, tolerance_pct=NON_NEGATIVE, threshold_n=POSITIVE)
@dataclass(frozen=True)
class Flight:
    """No flight phase: the share of the scored cycles with both feet off the ground (%) beyond a tolerance."""

    weight: float = 0.0
    tolerance_pct: float = 0.5
    threshold_n: float = 20.0


@checked(weight=NON_NEGATIVE, limit_bw=POSITIVE)
@dataclass(frozen=True)
class GrfPeak:
    """Landings not too hard: 95th percentile of the vertical GRF beyond ``limit_bw`` body weights."""

    weight: float = 0.0
    limit_bw: float = 1.6


@checked(weight=NON_NEGATIVE, tolerance=NON_NEGATIVE, threshold_n=POSITIVE)
@dataclass(frozen=True)
class Onsets:
    """One contact per foot per stride: contact onsets beyond one per foot and cycle (a foot that
    scuffs in swing or bounces), mean over the scored cycles and feet, beyond a tolerance."""

    weight: float = 0.0
    tolerance: float = 0.0
    threshold_n: float = 20.0


@checked(failure_weight=POSITIVE, device_tolerance_deg=NON_NEGATIVE, device_constraint_weight=NON_NEGATIVE)
@dataclass(frozen=True)
class Objective:
    """What the search minimises: failure first (always), then the constraints and the other terms."""

    #: Weight of the failure term: 1 - the share of the walk done before falling (0 once it walks).
    failure_weight: float = 1000.0
    constraints: tuple[Constraint, ...] = ()
    #: Every stop and lock of the condition sets a constraint (module docstring).
    device_constraints: bool = True
    device_constraint_weight: float = 1.0
    #: A device's constraint allows this much beyond the stop's stated angle or either side of the
    #: lock (deg): the device is stiff, not rigid (a servo pressing on it moves it by a fraction of a
    #: degree; a stop engages ``margin_deg`` inside its stated angle to keep that give within it).
    device_tolerance_deg: float = 1.0
    heading: Heading = field(default_factory=Heading)
    speed: Speed = field(default_factory=Speed)
    grf_symmetry: GrfSymmetry = field(default_factory=GrfSymmetry)
    secondary: Secondary = field(default_factory=Secondary)
    flight: Flight = field(default_factory=Flight)
    grf_peak: GrfPeak = field(default_factory=GrfPeak)
    onsets: Onsets = field(default_factory=Onsets)


@checked(name=_COORDINATE, points=at_least(0))
@dataclass(frozen=True)
class SearchCoordinate:
    """A coordinate whose control values the search moves, by offsets within [low, high] (deg or m);
    ``points``: that many offsets evenly spaced over the cycle, interpolated onto the curve's control
    points (0: one offset per control point)."""

    name: str
    low: float
    high: float
    points: int = 0

    def __post_init__(self):
        if not self.low < self.high:
            raise ConfigError(f"search coordinate {self.name}: expected low < high, found {self.low} and {self.high}")


_P = {f.name: f.default for f in dataclasses.fields(PredictConfig)}
#: The search fields that ``PredictConfig`` holds (and validates) as they are.
SEARCH_FIELDS = ("seed", "sigma0", "popsize", "max_generations", "max_minutes", "target_objective", "restarts",
                 "max_restarts", "robust_phases", "robust_jitter", "patience", "min_improvement")


@checked(start=one_of("within_stops", "reference"), max_phase_shift=between(0.0, 0.5, low_open=True),
         **{k: v for k, v in PredictConfig.__rules__.items() if k in SEARCH_FIELDS})
@dataclass(frozen=True)
class Search:
    """The modification space and the search (CMA-ES)."""

    coordinates: tuple[SearchCoordinate, ...] = ()
    #: One phase shift per coordinate (fraction of the cycle, within +-max_phase_shift).
    phase_shift: bool = False
    max_phase_shift: float = 0.05
    #: "within_stops": start from the reference with every stopped or locked coordinate of the
    #: space clipped into its stops; "reference": from the reference itself.
    start: str = "within_stops"
    seed: int = _P["seed"]
    #: Initial step size in the normalised space (each coordinate's bounds map to [0, 1]).
    sigma0: float = _P["sigma0"]
    #: Population size; 0: pycma's default 4 + 3 ln(n).
    popsize: int = _P["popsize"]
    max_generations: int = _P["max_generations"]
    #: Wall-clock budget (minutes; 0: none).
    max_minutes: float = _P["max_minutes"]
    #: Stop once the best objective is at or below this (0: walks and meets every constraint).
    target_objective: float = _P["target_objective"]
    #: "none", "ipop" or "bipop" restarts.
    restarts: str = _P["restarts"]
    max_restarts: int = _P["max_restarts"]
    #: Score each candidate over this many start phases within +-robust_jitter (fraction of a cycle).
    robust_phases: int = _P["robust_phases"]
    robust_jitter: float = _P["robust_jitter"]
    #: With a secondary criterion: converged once it has not improved by min_improvement (relative)
    #: in this many generations.
    patience: int = _P["patience"]
    min_improvement: float = _P["min_improvement"]

    def __post_init__(self):
        if not self.coordinates:
            raise ConfigError("search.coordinates: expected at least one coordinate (an empty modification space "
                              "has nothing to search)")
        names = [c.name for c in self.coordinates]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ConfigError(f"search.coordinates: {', '.join(twice)} listed twice")


@checked(name=NAME, title=_TEXT, reference=_TEXT, policy=_TEXT, subject=skeleton.ModelConfig.__rules__["subject"],
         cycles=between(1, 100),
         scored_cycles=at_least(1), start_phase=between(0.0, 1.0, high_open=True),
         steer_gain=SimConfig.__rules__["steer_gain"])
@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A prediction scenario (module docstring)."""

    name: str
    title: str
    description: str = ""
    #: A built-in library cycle ("C0-1" .. "C0-11") or a CurveSet .npz.
    reference: str = "C0-1"
    #: Whose body is simulated and whose cycles ``reference`` names: "built-in" (the C0 subject of
    #: Falisse et al. 2019) or a subject added with ``gaitpredict subject add``.
    subject: str = "built-in"
    #: "subject": the subject's own policy (``gaitpredict train --subject`` stores it) if it has one,
    #: else the shipped one; "shipped": always the shipped policy; or a policy .npz.
    policy: str = "subject"
    #: Gait cycles to walk, and how many of the last of them the constraints and realism score (all
    #: of them when the walk is shorter).
    cycles: int = 15
    scored_cycles: int = 10
    #: Where in the reference cycle the walk starts (fraction of the cycle).
    start_phase: float = 0.0
    #: The controller's heading feedback (``SimConfig.steer_gain``; 0: none).
    steer_gain: float = 0.0
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    objective: Objective = field(default_factory=Objective)
    search: Search


def check_against_model(condition: ConditionConfig, subject: str = "built-in") -> None:
    """A one-line ConfigError for a stop or lock that leaves a joint no room within the model's
    range of motion."""
    model = skeleton.load_model(skeleton.ModelConfig(subject=subject))
    for name, (lo, hi) in condition.limits_deg().items():
        mlo, mhi = (math.degrees(v) for v in model.joint(name).range)
        kind = "lock" if lo == hi else "stop"
        if lo > mhi or hi < mlo or (kind == "stop" and max(lo, mlo) >= min(hi, mhi)):
            raise ConfigError(f"condition: the {kind} of {name} [{lo:g}, {hi:g}] deg lies outside the model's range "
                              f"of motion [{mlo:.0f}, {mhi:.0f}] deg (degrees in the model's sign convention, "
                              "docs/scenarios.md)")


def device_constraints(scenario: Scenario) -> list[Constraint]:
    """The constraints the condition's stops and locks set (module docstring)."""
    obj, out = scenario.objective, []
    if not obj.device_constraints:
        return out
    w = obj.device_constraint_weight
    tol = obj.device_tolerance_deg
    for name, (lo, hi) in scenario.condition.limits_deg().items():
        if lo > float("-inf"):
            out.append(Constraint(name, "minimum", at_least=lo, tolerance=tol, weight=w))
        if hi < float("inf"):
            out.append(Constraint(name, "peak", at_most=hi, tolerance=tol, weight=w))
    return out


def objective_config(scenario: Scenario) -> O.ObjectiveConfig:
    """The objective's terms: failure, the constraints (the file's, then the devices' not overridden),
    heading, and the optional terms with a weight."""
    obj = scenario.objective
    given = {(c.coordinate, c.measure) for c in obj.constraints}
    constraints = list(obj.constraints) + [c for c in device_constraints(scenario) if (c.coordinate, c.measure) not in given]
    terms = [O.Term("failure", obj.failure_weight), *(c.term() for c in constraints)]
    terms.append(O.Term("heading", obj.heading.weight, (("tolerance_deg_per_cycle", obj.heading.tolerance_deg_per_cycle),)))
    if scenario.condition.speed_m_s is not None:
        terms.append(O.Term("speed", obj.speed.weight, (("target_m_s", scenario.condition.speed_m_s),)))
    if obj.grf_symmetry.weight:
        terms.append(O.Term("grf_symmetry", obj.grf_symmetry.weight, (("tolerance_pct", obj.grf_symmetry.tolerance_pct),)))
    if obj.flight.weight:
        terms.append(O.Term("flight", obj.flight.weight, (("threshold_n", obj.flight.threshold_n),
                                                           ("tolerance_pct", obj.flight.tolerance_pct))))
    if obj.grf_peak.weight:
        bw = body_weight_n(skeleton.load_model(skeleton.ModelConfig(subject=scenario.subject), scenario.condition.body()))
        terms.append(O.Term("grf_peak", obj.grf_peak.weight, (("body_weight_n", bw), ("limit_bw", obj.grf_peak.limit_bw))))
    if obj.onsets.weight:
        terms.append(O.Term("onsets", obj.onsets.weight, (("threshold_n", obj.onsets.threshold_n),
                                                           ("tolerance", obj.onsets.tolerance))))
    secondary = tuple(O.Term(name, getattr(obj.secondary, name)) for name in O.SECONDARY if getattr(obj.secondary, name))
    return O.ObjectiveConfig(terms=tuple(terms), cycles=scenario.cycles, secondary=secondary,
                             scored_cycles=min(scenario.scored_cycles, scenario.cycles))


def compile_scenario(scenario: Scenario) -> PredictConfig:
    """The prediction run's config."""
    check_against_model(scenario.condition, scenario.subject)
    s = scenario.search
    space = ModificationSpace(tuple(CoordinateBounds(c.name, float(c.low), float(c.high), c.points)
                                    for c in s.coordinates),
                              phase_shift=s.phase_shift, max_phase_shift=s.max_phase_shift)
    sim = SimConfig(model=skeleton.ModelConfig(subject=scenario.subject), condition=scenario.condition,
                    steer_gain=scenario.steer_gain)
    policy = resolve_policy(scenario.policy, scenario.subject)[0]  # the file the run records, and its digest
    scen = ScenarioConfig(name=scenario.name, title=scenario.title, sim=sim,
                          objective=objective_config(scenario), reference=scenario.reference, policy=policy,
                          policy_sha256=policy_digest(policy), space=space, start=s.start, start_phase=scenario.start_phase)
    return PredictConfig(scenario=scen, **{k: getattr(s, k) for k in SEARCH_FIELDS})  # Search checked them
